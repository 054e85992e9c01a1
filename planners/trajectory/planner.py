"""MissionPlanner: one request's receding-horizon planner, built once
(docs/formulation.md, planner §2–4a).

Pure: no clock. Solve time is CasADi's ``t_wall_total``; the budget is IPOPT's
``max_wall_time`` / ``max_cpu_time`` (``planner.solve_budget_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from planners.ahp import resolve_weights
from planners.escape import AreaEscape, check_start_escape, lateral_params
from planners.geofence import Geofence
from planners.guidance import Guidance, GuidanceInfeasible
from planners.heading_lattice import ground_track
from planners.trajectory.base import BUDGET, Array, HorizonSolution
from planners.trajectory.capture import Capture
from planners.trajectory.fallback import (
    away_turn_sign,
    inside_area,
    rollout,
    safe_turn,
    zones_clear,
)
from planners.trajectory.options import (
    CheckOptions,
    GuidanceOptions,
    PaperOptions,
    SkytetherOptions,
    default_options,
    guidance_for,
)
from planners.trajectory.route_guess import pursue
from schemas.messages import HorizonState, SolveStats
from schemas.mission import MissionRequest, ObjectiveWeights
from simulator.lateral import LateralState, start_state

NO_WAY_OUT = "ends without a way out"
"""The plan check's reason for a horizon whose end has no certified continuation."""

if TYPE_CHECKING:
    from planners.heading_lattice import HeadingField

USABLE: frozenset[str] = frozenset()
"""Non-success statuses whose last iterate would still be used when its rollout clears every
zone. Empty: an iteration limit is a failure (mid-iterates of the interior point flew worse)."""


class HorizonProblem(Protocol):
    """What MissionPlanner needs of a preset's receding-horizon NLP."""

    dt: float
    M: int

    def solve(self, x0: Array, t_s: float, u_prev: float) -> HorizonSolution: ...

    def seed(self, states: Array, roll: Array, t0: float, cold: bool = True) -> None: ...


@dataclass
class PlanOutcome:
    """A horizon starting at mission time ``t0_s``: node states and the commands between them."""

    t0_s: float
    dt_s: float
    states: Array
    roll_cmd: Array
    stats: SolveStats
    beyond_cmd_rad: float
    horizon: list[HorizonState] = field(default_factory=list)
    spliced: bool = False
    """Flown one replan period, then along the previous plan (``MissionPlanner._splice``)."""
    tail_cmd: Array | None = None
    """`skytether`: the certified continuation beyond the horizon's end (node grid) that made
    its way out, kept so that a shifted plan can still show one (``MissionPlanner._check``)."""

    def __post_init__(self) -> None:
        if not self.horizon:
            n = self.states.shape[0]
            cmds = np.append(self.roll_cmd, self.beyond_cmd_rad)
            self.horizon = [
                HorizonState(
                    t_s=self.t0_s + k * self.dt_s,
                    x_m=float(self.states[k, 0]),
                    y_m=float(self.states[k, 1]),
                    heading_deg=math.degrees(float(self.states[k, 2])),
                    roll_deg=math.degrees(float(self.states[k, 3])),
                    roll_cmd_deg=math.degrees(float(cmds[min(k, cmds.size - 1)])),
                )
                for k in range(n)
            ]

    @property
    def end_s(self) -> float:
        return self.t0_s + self.dt_s * self.roll_cmd.size

    def roll_cmd_rad(self, t_s: float) -> float:
        """Zero-order hold over the intervals; before t0 the first, after the end a bank-limit
        turn away from the zone nearest the horizon's last state (a defined safe value)."""
        k = math.floor((t_s - self.t0_s) / self.dt_s + 1e-9)
        if k < 0:
            return float(self.roll_cmd[0])
        if k >= self.roll_cmd.size:
            return self.beyond_cmd_rad
        return float(self.roll_cmd[k])


def _state_array(s: LateralState) -> Array:
    return np.array([s.x_m, s.y_m, s.psi_rad, s.phi_rad], dtype=float)


def _lateral(row: Array) -> LateralState:
    return LateralState(float(row[0]), float(row[1]), float(row[2]), float(row[3]))


def flyable_field(request: MissionRequest, weights: ObjectiveWeights,
                  options: GuidanceOptions | None = None, keep_route: bool = False
                  ) -> HeadingField:
    """The flyable heading field (V(x, y, θ), planners/heading_lattice.py) the ``skytether``
    preset prices the terminal heading with."""
    from planners.heading_lattice import HeadingField

    g = options or GuidanceOptions()
    return HeadingField(request, weights, margin_m=g.heading_margin_m, keep_route=keep_route,
                        bank_fraction=g.bank_fraction, excess_smooth_nodes=g.excess_smooth_nodes)


class MissionPlanner:
    """Receding-horizon planner of one mission request (preset ``skytether`` or ``paper``)."""

    def __init__(self, request: MissionRequest,
                 options: SkytetherOptions | PaperOptions | None = None) -> None:
        self.request = request
        self.preset = request.planner.preset
        opts = options if options is not None else default_options(self.preset)
        if (self.preset == "skytether") != isinstance(opts, SkytetherOptions):
            raise ValueError(f"options: {type(opts).__name__} is not for preset {self.preset!r}")
        self.options = opts
        unflyable = check_start_escape(request)
        if unflyable is not None and request.planner.preset == "paper":
            raise GuidanceInfeasible(unflyable)
        w = resolve_weights(request)
        self.weights = (w.w_target, w.w_connectivity)
        self.guidance: Guidance | None = None
        self.field: HeadingField | None = None
        self.horizon: HorizonProblem
        if isinstance(opts, PaperOptions):
            from planners.trajectory.paper_nlp import PaperHorizon

            self.horizon = PaperHorizon(request, self.weights, max_iter=opts.max_iter)
        else:
            from planners.trajectory.horizon import SkytetherHorizon

            self.guidance = guidance_for(request, w, opts.guidance)
            self.field = flyable_field(request, self.guidance.field_weights, opts.guidance)
            self.horizon = SkytetherHorizon(request, self.guidance, self.weights, self.field,
                                            opts)
        self.dt_s = self.horizon.dt
        self.fence = Geofence(request) if self.preset == "paper" else None
        self.area = AreaEscape(request) if self.preset == "skytether" else None
        self.field_lateral = lateral_params(request)
        self.capture = (Capture(request, w, self.dt_s, opts.capture)
                        if isinstance(opts, SkytetherOptions) else None)
        self.check = opts.check if isinstance(opts, SkytetherOptions) else CheckOptions()
        self.commit: tuple[float, Array] | None = None
        """The capture the aircraft flies near the target: (mission time it starts, commands
        on the node grid until arrival)."""
        self.captures_nlp = 0
        self.captures_flown = 0
        self._capture_calls = 0
        """Replans near the target that flew the NLP's plan, and that flew a capture."""
        self.fallbacks_total = 0
        self.deadline_misses_total = 0
        self.solves = 0
        self.spliced = 0
        """Solved plans flown for one replan period, then along the plan in force
        (``_splice``)."""
        self.skipped = 0
        """Replan instants whose solve was skipped (``on_plan``)."""
        self._skips = 0
        self.last: PlanOutcome | None = None
        self._first: PlanOutcome | None = None
        if unflyable is not None:
            # no constant-turn escape from the start pose: admitted only if the NLP itself
            # finds a first horizon that passes every check (out of the zones, inside the area,
            # a way out at its end), which then is the mission's first plan
            st = request.start
            first = self.plan(LateralState(st.x_m, st.y_m, math.radians(st.heading_deg)), 0.0)
            if first.stats.fallback:
                raise GuidanceInfeasible(unflyable)
            self._first = first

    def on_plan(self, state: LateralState, t_s: float) -> bool:
        """Whether the solve due at ``t_s`` may be skipped (``ReplanOptions``): the plan in force
        is a solved one (not a fallback, not spliced), has ``min_horizon_s`` left, the aircraft
        is on it within the tolerances, it is not near the target (captures are re-judged every
        replan), and fewer than ``max_skips`` solves were skipped in a row. A skip is counted."""
        o = self.options.replan if isinstance(self.options, SkytetherOptions) else None
        last = self.last
        if (o is None or not o.skip_on_plan or last is None or last.stats.fallback
                or last.spliced or self._skips >= o.max_skips or last.end_s - t_s < o.min_horizon_s
                or (self.capture is not None and self.capture.near(state))):
            self._skips = 0
            return False
        k = (t_s - last.t0_s) / last.dt_s
        i = min(int(k), last.states.shape[0] - 2)
        f = k - i
        ref = (1 - f) * last.states[i] + f * last.states[i + 1]
        dpsi = (state.psi_rad - ref[2] + math.pi) % (2 * math.pi) - math.pi
        on = (math.hypot(state.x_m - ref[0], state.y_m - ref[1]) <= o.position_tol_m
              and abs(dpsi) <= math.radians(o.heading_tol_deg)
              and abs(state.phi_rad - ref[3]) <= math.radians(o.roll_tol_deg))
        self._skips = self._skips + 1 if on else 0
        self.skipped += int(on)
        return on

    def arrived(self, state: LateralState) -> bool:
        t = self.request.target
        r = self.request.planner.arrival_radius_m
        return math.hypot(state.x_m - t.x_m, state.y_m - t.y_m) <= r

    def _arrives(self, fine: list[tuple[float, float]]) -> bool:
        t = self.request.target
        r = self.request.planner.arrival_radius_m
        return any(math.hypot(x - t.x_m, y - t.y_m) <= r for x, y in fine)

    def _beyond(self, states: Array) -> float:
        lim = math.radians(self.request.vehicle.bank_limit_deg)
        return away_turn_sign(_lateral(states[-1]), self.request) * lim


    def plan(self, state: LateralState, t_s: float) -> PlanOutcome:
        """Solve from the measured state at mission time t_s; never an undefined command."""
        first, self._first = self._first, None
        if first is not None and t_s == 0.0 and state == start_state(
                self.request.start):
            return first  # solved at admission
        x0 = _state_array(state)
        u_prev = self.last.roll_cmd_rad(t_s) if self.last is not None else 0.0
        if self.last is None and self.area is not None:
            # the first solve starts from straight ahead, or from the best escape when straight
            # ahead may not be flown (a start near the edge or a zone)
            ahead = np.zeros(self.horizon.M)
            if self._check(state, ahead, self.dt_s, 0.0, 0.0)[1] is not None:
                states, cmds = safe_turn(state, self.request, self.horizon.M, self.dt_s)
                self.horizon.seed(states, cmds, t_s)
        try:
            res: HorizonSolution | None = self.horizon.solve(x0, t_s, u_prev)
        except RuntimeError:  # a CasADi evaluation error counts as a failed solve
            res = None
        self.solves += 1
        if res is not None and res.status in BUDGET:
            self.deadline_misses_total += 1
        why = "no solution" if res is None else (
            f"not converged ({res.status})" if not (res.success or res.status in USABLE)
            else "non-finite commands" if not np.all(np.isfinite(res.roll_cmd)) else None)
        near = self.capture is not None and self.capture.near(state)
        if res is not None and why is None:
            # what the vehicle will fly: the commands rolled out through the simulator's RK4;
            # near the target the way out is a capture, judged below
            flown, why, tail = self._check(state, res.roll_cmd, res.dt_s,
                                           self.check.zone_margin_m, self.check.area_margin_m,
                                           way_out=not near)
            if why == NO_WAY_OUT and self.area is not None:
                spliced = self._splice(state, t_s, res.roll_cmd, flown)
                if spliced is not None:
                    self.spliced += 1
                    states, cmds, tail = spliced
                    self.last = self._solved(t_s, res, states, tail, cmds=cmds, spliced=True)
                    return self.last
            if why is not None and self.area is not None:
                # a plan that may not be flown: once more from a guess along the flyable route
                # (another local solution) before a fallback
                retry = getattr(self.horizon, "retry_along_route", lambda: None)()
                if retry is not None and np.all(np.isfinite(retry.roll_cmd)):
                    flown2, why2, tail2 = self._check(state, retry.roll_cmd, retry.dt_s,
                                               self.check.zone_margin_m,
                                               self.check.area_margin_m, way_out=not near)
                    retry.solve_ms += res.solve_ms
                    if why2 is None:
                        res, flown, why, tail = retry, flown2, None, tail2
        if near:
            out = self._capture_plan(state, t_s, res, why)
            if out is not None:
                self.last = out
                return out
            if res is not None and why is None:  # no capture from here: the far-field rule
                flown, why, tail = self._check(state, res.roll_cmd, res.dt_s,
                                               self.check.zone_margin_m, self.check.area_margin_m)
        if res is not None and why is None:
            out = self._solved(t_s, res, flown, tail)
        else:
            self.fallbacks_total += 1
            out = self._fallback(state, x0, t_s, res, why or "rejected")
            self.horizon.seed(out.states, out.roll_cmd, t_s)
        self.last = out
        return out

    def _solved(self, t_s: float, res: HorizonSolution, flown: Array, tail: Array | None,
                cmds: Array | None = None, spliced: bool = False) -> PlanOutcome:
        """A solved plan: the NLP's commands (or ``cmds``, a splice of them) and the
        continuation that made its way out (None near the target, where a capture is it)."""
        return PlanOutcome(
            t0_s=t_s, dt_s=res.dt_s, states=flown,
            roll_cmd=(res.roll_cmd if cmds is None else cmds).copy(),
            stats=SolveStats(status=res.status, solve_ms=res.solve_ms,
                             iterations=res.iterations, fallback=False,
                             fallbacks_total=self.fallbacks_total,
                             deadline_misses_total=self.deadline_misses_total,
                             objective=res.objective),
            beyond_cmd_rad=self._beyond(flown),
            spliced=spliced, tail_cmd=tail,
        )

    def _capture_plan(self, state: LateralState, t_s: float, res: HorizonSolution | None,
                      why: str | None) -> PlanOutcome | None:
        """Near the target (planners/trajectory/capture.py): the NLP's plan if it captures (its
        horizon, then pursuit of the target or of the flyable route) at no more than the best
        capture's cost plus ``CaptureOptions.commit_tol_s``, else the best capture (the
        committed one among the candidates); None when nothing captures safely from here (the
        far-field rules apply)."""
        assert self.capture is not None
        if res is not None and why is None:
            fine: list[tuple[float, float]] = []
            flown = rollout(state, res.roll_cmd, res.dt_s, self.request, fine)
            if self._arrives(fine):  # it enters the disc itself: nothing to compare
                self.commit = (t_s, res.roll_cmd.copy())
                self.captures_nlp += 1
                return self._solved(t_s, res, flown, None)
        extra = []
        if self.commit is not None:
            t0, cmds = self.commit
            k = round((t_s - t0) / self.dt_s)
            if 0 <= k < cmds.size:
                extra.append(("committed", cmds[k:]))
        if res is not None and why is None:
            extra.append(("nlp", res.roll_cmd))
        # the standard candidates every CAPTURE_EVERY-th replan (and with nothing committed);
        # in between the committed capture is the bound the NLP's plan must meet
        full = (not extra or extra[0][0] != "committed"
                or self._capture_calls % self.capture.options.every == 0)
        self._capture_calls += 1
        start_route = getattr(self.horizon, "start_route", None)
        route = start_route(state, t_s) if start_route is not None else None
        if route is None and self.field is not None:
            wx, wy = self.request.wind.components_m_s
            track = math.atan2(self.capture.params.airspeed_m_s * math.sin(state.psi_rad) + wy,
                               self.capture.params.airspeed_m_s * math.cos(state.psi_rad) + wx)
            route = self.field.route_from(state.x_m, state.y_m, track)
        best, named = self.capture.best(state, extra, standard=full, route=route)
        nlp = named.get("nlp")
        if res is not None and nlp is not None and (
                best is None or nlp.cost_s <= best.cost_s + self.capture.options.commit_tol_s):
            self.commit = (t_s, nlp.cmds)
            self.captures_nlp += 1
            return self._solved(t_s, res, flown, None)
        if best is None:
            return None
        n = self.horizon.M
        cmds = best.cmds[:n]
        if cmds.size < n:
            cmds = np.concatenate([cmds, np.full(n - cmds.size, cmds[-1])])
        states, bad, _ = self._check(state, cmds, self.dt_s, 0.0, 0.0, way_out=False)
        if bad is not None:
            return None
        self.commit = (t_s, best.cmds)
        self.captures_flown += 1
        status = res.status if res is not None else "evaluation_error"
        note = (why or f"the NLP's plan costs more than the {best.kind} capture")
        fallback = res is None or why is not None
        if fallback:
            self.fallbacks_total += 1
        out = PlanOutcome(
            t0_s=t_s, dt_s=self.dt_s, states=states, roll_cmd=cmds,
            stats=SolveStats(status=f"{status}; {note}; capture: {best.kind}",
                             solve_ms=res.solve_ms if res is not None else 0.0,
                             iterations=res.iterations if res is not None else 0,
                             fallback=fallback, fallbacks_total=self.fallbacks_total,
                             deadline_misses_total=self.deadline_misses_total,
                             objective=None),
            beyond_cmd_rad=self._beyond(states),
        )
        self.horizon.seed(states, cmds, t_s, cold=fallback)
        return out

    def _check(self, state: LateralState, cmds: Array, dt: float, zone_margin_m: float,
               area_margin_m: float, way_out: bool = True, known: Array | None = None,
               reserve: int = 1) -> tuple[Array, str | None, Array | None]:
        """The node states of ``cmds`` flown from ``state`` (the simulator's RK4, 0.05 s
        sub-steps) and why they may not be flown (None: they may).

        Recursive safety: the horizon must also end where some constant turn still keeps out of
        every zone (`paper` preset, planners/geofence.py) or inside the area (`skytether`,
        planners/escape.py), unless it arrives on the way; not the zones for `skytether`, whose
        horizons often end in corridors between zones that no constant turn clears (the
        guidance route does: with that test the sweep had 415 fallbacks against 16)."""
        fine: list[tuple[float, float]] = []
        flown = rollout(state, cmds, dt, self.request, fine)
        if not zones_clear(np.array(fine), self.request, tol_m=-zone_margin_m):
            return flown, "enters a no-fly zone", None
        if not self._inside(fine, area_margin_m):
            return flown, "leaves the area", None
        if not way_out:
            return flown, None, None
        ok, tail = self._way_out(fine, flown, known, reserve)
        return flown, None if ok else NO_WAY_OUT, tail

    def _fallback(self, state: LateralState, x0: Array, t_s: float,
                  res: HorizonSolution | None, why: str) -> PlanOutcome:
        n = self.horizon.M
        prev = self.last
        status = res.status if res is not None else "evaluation_error"
        status = f"{status}; {why}" if why not in status else status
        solve_ms = res.solve_ms if res is not None else 0.0
        iters = res.iterations if res is not None else 0
        if prev is None and self.area is not None:
            entry = self._entry_pursuit(state)
            if entry is not None:
                states, cmds, tail = entry
                return self._fb_outcome(t_s, states, cmds, status, solve_ms, iters,
                                        "pursuit of the route from the start", tail)
        shifted = self._shifted(prev, state, t_s, n)
        if shifted is not None:
            # flown from the measured state, the shifted commands must still clear every
            # zone (the aircraft may have drifted, or the tail may be an earlier fallback's)
            cmds, known = shifted
            states, bad, tail = self._check(state, cmds, self.dt_s, 0.0, 0.0, known=known)
            if bad is None:
                kind = "shifted previous solution"
                return self._fb_outcome(t_s, states, cmds, status, solve_ms, iters, kind, tail)
        if self.area is not None:
            cont = self._continuation(state, n)
            if cont is not None:  # a certified continuation from here
                states, bad, tail = self._check(state, cont[:n], self.dt_s, 0.0, 0.0,
                                                known=cont[n:])
                if bad is None:
                    return self._fb_outcome(t_s, states, cont[:n], status, solve_ms, iters,
                                            "certified continuation", tail)
        states, cmds = safe_turn(state, self.request, n, self.dt_s, self._escape(state))
        return self._fb_outcome(t_s, states, cmds, status, solve_ms, iters, "safe turn", None)

    def _entry_pursuit(self, state: LateralState) -> tuple[Array, Array, Array | None] | None:
        """The first plan's fallback when the first solve fails: pure pursuit of the route from
        the start pose via its cheapest flown entry (``SkytetherHorizon.entry_route``), if it
        passes the plan check (its own pursuit beyond the horizon is the known way out). The
        certified continuation from the nearest lattice state picks the turn-round side without
        the start pose, and the warm starts that follow keep the side the fallback flew."""
        routes = [getattr(self.horizon, "entry_route", None)]
        n = self.horizon.M
        wind = self.request.wind.components_m_s
        if self.field is not None:
            track = ground_track(state.psi_rad, self.request.vehicle.airspeed_m_s, *wind)
            routes.append(self.field.route_from(state.x_m, state.y_m, track))
        steps = max(n, math.ceil(self.check.continuation_s / self.dt_s))
        for route in routes:
            if route is None:
                continue
            for look in self.check.pursuit_lookaheads_m:
                cmds = pursue(state, route[0], route[1], steps, self.dt_s, self.field_lateral,
                              wind, lookahead_m=look)
                states, bad, tail = self._check(state, cmds[:n], self.dt_s, 0.0, 0.0,
                                                known=cmds[n:])
                if bad is None:
                    return states, cmds[:n], tail
        return None

    def _shifted(self, prev: PlanOutcome | None, start: LateralState, t_from: float, n: int
                 ) -> tuple[Array, Array | None] | None:
        """n commands on the node grid from mission time ``t_from``: the plan in force's, then
        its certified continuation (``PlanOutcome.tail_cmd``), or beyond both a certified
        continuation or the best escape from where they end, flown from ``start``; with the
        rest of the kept continuation beyond the n (the ``known`` way out of ``_check``, None
        when nothing is left of it). None without a plan in force that lasts past
        ``t_from``."""
        if prev is None or prev.dt_s != self.dt_s:
            return None
        j = round((t_from - prev.t0_s) / self.dt_s)
        if j < 0 or j >= prev.roll_cmd.size:
            return None
        seq = prev.roll_cmd[j:]
        if prev.tail_cmd is not None:
            seq = np.concatenate([seq, prev.tail_cmd])
        cmds, rest = seq[:n], seq[n:]
        missing = n - cmds.size
        if missing > 0:
            end = _lateral(rollout(start, cmds, self.dt_s, self.request)[-1])
            cont = self._continuation(end, missing) if self.area is not None else None
            if cont is None:
                _s, ext = safe_turn(end, self.request, missing, self.dt_s, self._escape(end))
            else:
                ext, rest = cont[:missing], cont[missing:]
            cmds = np.concatenate([cmds, ext])
        return cmds, (rest if rest.size else None)

    def _splice(self, state: LateralState, t_s: float, cmds: Array, flown: Array
                ) -> tuple[Array, Array, Array | None] | None:
        """A solved horizon without a way out at its end (``NO_WAY_OUT``, often one that ends
        in a corridor the route threads): flown for one replan period, then the plan in
        force's remainder from where that leaves the aircraft. The spliced commands must pass
        the whole plan check (way out included, at least half a horizon of a kept
        continuation), so the plan in force stays certified while the NLP keeps its own
        solution as the warm start; None when they do not. Returns the node states, the
        commands and the continuation that made the way out."""
        n = cmds.size
        k = min(n - 1, max(1, math.ceil(self.request.planner.replan_period_s / self.dt_s
                                        - 1e-9)))
        shifted = self._shifted(self.last, _lateral(flown[k]), t_s + k * self.dt_s, n - k)
        if shifted is None:
            return None
        tail, known = shifted
        spliced = np.concatenate([cmds[:k], tail])
        # a splice must leave half a horizon of kept continuation: when the next one fails,
        # the fallback (the spliced plan shifted, accepting any of it that is left) still has
        # a way out, and flies it for up to that long
        states, bad, kept = self._check(state, spliced, self.dt_s, self.check.zone_margin_m,
                                        self.check.area_margin_m, known=known,
                                        reserve=self.horizon.M // 2)
        return None if bad is not None else (states, spliced, kept)

    def _inside(self, fine: list[tuple[float, float]], margin_m: float) -> bool:
        """`skytether` preset: the rollout keeps ``margin_m`` inside the area until it arrives
        (eq. 49); always true for `paper`."""
        if self.area is None:
            return True
        pts = np.array(fine)
        t = self.request.target
        hit = np.flatnonzero(np.hypot(pts[:, 0] - t.x_m, pts[:, 1] - t.y_m)
                             <= self.request.planner.arrival_radius_m)
        if hit.size:
            pts = pts[: hit[0] + 1]
        return inside_area(pts, self.request, margin_m)

    def _way_out(self, fine: list[tuple[float, float]], states: Array,
                 known: Array | None = None, reserve: int = 1
                 ) -> tuple[bool, Array | None]:
        """The horizon ends with a way out (or the aircraft arrives on the way): of every zone
        for `paper` (some constant turn keeps out), a certified continuation for `skytether`
        (``_continuation``), or failing one, ``known``: what is left of the continuation a
        previous check certified, if at least ``reserve`` commands of it are left and it still
        keeps out of the zones and inside the area (a shifted plan's end moves along that
        continuation, and a fresh test from there can fail where the kept one still holds).
        Returns whether there is one, and the continuation that makes it (None when the way out
        is the arrival or the fence's, or none is needed)."""
        if self._arrives(fine):
            return True, None
        end = _lateral(states[-1])
        if self.fence is not None:
            return self.fence.has_way_out(end), None
        if self.area is None:
            return True, None
        cont = self._continuation(end, self.horizon.M)
        if cont is None and known is not None and known.size >= max(1, reserve):
            # the rest of a continuation certified earlier, if it is still clear from here
            cont = known if self._clear_from(end, known) else None
        return cont is not None, cont

    def _continuation(self, end: LateralState, n: int) -> Array | None:
        """`skytether`: at least n (and a horizon's) commands on the node grid that keep a
        horizon ending at ``end`` safe beyond it, None if none is known: the area's way out, if
        it also keeps out of the zones over its turn and 4 s of wings level (planners/escape.py,
        ``AreaEscape.certified``), else the pursuit of the flyable lattice's route from ``end``
        if its rollout keeps out of the zones and inside the area for ``CONTINUATION_S`` (the
        route threads the corridors between zones that no constant turn clears)."""
        assert self.area is not None
        cmds = self.area.certified(end, self.dt_s, max(n, self.horizon.M))
        if cmds is not None or self.field is None:
            return cmds
        wx, wy = self.request.wind.components_m_s
        v = self.request.vehicle.airspeed_m_s
        track = math.atan2(v * math.sin(end.psi_rad) + wy, v * math.cos(end.psi_rad) + wx)
        route = self.field.route_from(end.x_m, end.y_m, track)
        if route is None:
            return None
        steps = max(n, math.ceil(self.check.continuation_s / self.dt_s))
        for look in self.check.pursuit_lookaheads_m:  # a shorter look-ahead cuts fewer corners
            cmds = pursue(end, route[0], route[1], steps, self.dt_s, self.field_lateral,
                          (wx, wy), lookahead_m=look)
            if self._clear_from(end, cmds):
                return cmds
        return None

    def _clear_from(self, start: LateralState, cmds: Array) -> bool:
        """``cmds`` flown from ``start`` (0.05 s sub-steps) keep out of every inflated zone and
        inside the area."""
        fine: list[tuple[float, float]] = []
        rollout(start, cmds, self.dt_s, self.request, fine)
        pts = np.array(fine)
        return zones_clear(pts, self.request, tol_m=0.0) and inside_area(pts, self.request)

    def _escape(self, state: LateralState) -> float | None:
        """`paper` preset: the geofence's constant command with the most clearance from here
        (roll lag included); None for `skytether` or without zones (the fallback module's
        choice)."""
        return None if self.fence is None else self.fence.escape(state)

    def _fb_outcome(self, t0: float, states: Array, cmds: Array, status: str, solve_ms: float,
                    iters: int, kind: str, tail: Array | None) -> PlanOutcome:
        """A fallback's outcome, with the continuation of the check it passed (``tail``)."""
        return PlanOutcome(
            t0_s=t0, dt_s=self.dt_s, states=states, roll_cmd=cmds,
            stats=SolveStats(status=f"{status}; fallback: {kind}", solve_ms=solve_ms,
                             iterations=iters, fallback=True,
                             fallbacks_total=self.fallbacks_total,
                             deadline_misses_total=self.deadline_misses_total, objective=None),
            beyond_cmd_rad=self._beyond(states),
            tail_cmd=tail,
        )

