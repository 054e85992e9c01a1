"""Receding-horizon use of the `skytether` horizon NLP (planners/trajectory/horizon_nlp.py).

Each solve fills the parameters from the measured state (the zone and station slots the horizon
can reach, the V and H patches around the aircraft, the area and the turn figures), warm-starts
from the previous solution shifted by the elapsed nodes and re-simulated from the measured state
through the NLP's own RK4 (with its shifted multipliers; a slot's new zone starts without one),
and, every ``RouteOptions.every`` solves far from the target, solves once more from a guess that
pursues the flyable lattice's route (a warm start otherwise stays in the corridor it chose).
"""

from __future__ import annotations

import math

import numpy as np

from planners.escape import ground_turn_radius_max, lateral_params
from planners.guidance import Guidance
from planners.heading_lattice import HeadingField, ground_track
from planners.metrics import covered
from planners.start_fan import arc_entries, start_entries
from planners.trajectory.base import Array, HorizonSolution
from planners.trajectory.horizon_nlp import FAR, shared_nlp
from planners.trajectory.options import SkytetherOptions
from planners.trajectory.route_guess import pursue
from schemas.mission import MissionRequest
from simulator.lateral import LateralState


class SkytetherHorizon:
    """Receding-horizon use of :class:`HorizonNlp`: parameters, slots, warm starts, the route
    candidate."""

    def __init__(self, request: MissionRequest, guidance: Guidance, weights: tuple[float, float],
                 field: HeadingField, options: SkytetherOptions) -> None:
        self.options = options
        self.nlp = shared_nlp(request, options.nlp)
        self.layout = self.nlp.layout
        self.request = request
        self.guidance = guidance
        self.field = field
        self.weights = weights
        self.dt = self.nlp.dt
        self.M = self.nlp.M
        self.stride = max(1, round(options.nlp.patch_spacing_m / guidance.lattice.h))
        self.hstride = max(1, round(options.nlp.heading_patch_spacing_m / field.lattice.h))
        self._t0: float | None = None
        self._z: Array | None = None
        self._lam_g: Array | None = None
        self._lam_x: Array | None = None
        self.failures = 0
        """Consecutive failed or rejected solves (the next solve is then a cold one)."""
        self._slot_zone = [-1] * options.nlp.zone_slots
        """The map zone index held by each zone slot (−1: empty)."""
        self.lateral = lateral_params(request)
        """The lateral model's parameters the route candidate's pursuit rolls out (eq. 24, 48)."""
        r_uav = request.vehicle.safety_radius_m
        zs = request.map.no_fly_zones
        self._zones = (np.array([z.x_m for z in zs], dtype=float),
                       np.array([z.y_m for z in zs], dtype=float),
                       np.array([z.radius_m + r_uav + options.nlp.discretisation_margin_m
                                 for z in zs],
                                dtype=float))
        """Zone centres and radii inflated by r_uav and the discretisation margin."""
        st = request.map.base_stations
        self._stations = np.array([[s.x_m for s in st], [s.y_m for s in st],
                                   [s.coverage_radius_m for s in st]], dtype=float).reshape(3, -1)
        b = request.map.bounds
        self.area = (b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m)
        veh = request.vehicle
        self.turn = (ground_turn_radius_max(request),
                     2.0 * veh.roll_time_constant_s * (veh.airspeed_m_s + request.wind.speed_m_s))
        """The largest ground turn radius and the roll-in distance of the horizon's terminal
        room-to-turn rows."""
        self.solves = 0
        self._t_first: float | None = None
        """Mission time of the first solve (the start phase, ``RouteOptions.start_phase_s``)."""
        self._turned_round = False
        """The cheapest entry from the pose has turned less than ``RouteOptions.aligned_deg``
        at a start-phase solve: the phase is over (it ends for good)."""
        self._last: tuple[Array, Array, float, float] | None = None
        """The last solve's (x0, parameters, u⁻, time), for ``retry_along_route``."""
        self.route_tried = 0
        self.route_taken = 0
        self.pursuits = 0
        """Start-phase replans that flew the entry route's pursuit (``_start_pursuit``)."""
        """Route candidates solved, and kept (``RouteOptions``)."""
        self.entry_route: tuple[Array, Array] | None = None
        """The route from the start pose via its cheapest flown entry (the first route
        candidate's), also the first plan's fallback when the first solves fail."""

    def station_slots(self, x: float, y: float) -> Array:
        """The station slots' stations, those whose coverage comes nearest (x, y): rows x, y,
        radius (the others lie beyond the horizon's reach, where their coverage term
        vanishes)."""
        st = self._stations
        n = self.options.nlp.station_slots
        if st.shape[1] <= n:
            return st
        gap = np.hypot(st[0] - x, st[1] - y) - st[2]
        return st[:, np.argsort(gap)[:n]]

    def zone_slots(self, x: float, y: float) -> tuple[Array, list[int]]:
        """The K zones the horizon can reach, nearest first, in *stable* slots: rows x, y,
        inflated radius (empty slots far away), and the slots whose zone changed since the
        last call. A zone keeps its slot while it stays among the K nearest reachable ones,
        so the shifted multipliers of the warm start stay with their zone (a swap of two
        slots' order sent a warm solve of the seed-18 Step 3 mission to another route)."""
        zx, zy, zr = self._zones
        gap = np.hypot(zx - x, zy - y) - zr
        near = np.flatnonzero(gap <= self.nlp.reach_m)
        K = self.options.nlp.zone_slots
        near = near[np.lexsort((near, gap[near]))][:K]  # by gap, then index
        rows = [(float(gap[i]), int(i), float(zx[i]), float(zy[i]), float(zr[i])) for i in near]
        wanted = {r[1]: r for r in rows}
        old = self._slot_zone
        slots = [i if i in wanted else -1 for i in old]
        free = [j for j, i in enumerate(slots) if i < 0]
        for r in rows:
            if r[1] not in slots:
                slots[free.pop(0)] = r[1]
        self._slot_zone = slots
        out = np.zeros((3, K))
        out[0, :], out[1, :] = FAR, FAR
        for j, i in enumerate(slots):
            if i >= 0:
                out[:, j] = wanted[i][2:]
        return out, [j for j in range(K) if slots[j] != old[j]]

    def _position_value(self, x: float, y: float) -> tuple[float, float, Array]:
        """The V patch around (x, y): the heading-free guidance's within
        ``GuidanceOptions.flyable_from_turns`` turn radii of the target, blending into the
        flyable best direction's further out."""
        g = self.options.guidance
        half = self.nlp.half
        ox, oy, vals = self.guidance.patch(x, y, half, self.stride)
        _fx, _fy, fvals = self.field.best_patch(x, y, half, self.stride)
        knots = np.arange(2 * half + 1) * self.options.nlp.patch_spacing_m  # rows y, columns x
        t = self.request.target
        d = np.hypot(ox + knots[None, :] - t.x_m, oy + knots[:, None] - t.y_m)
        R = self.request.vehicle.turn_radius_m
        wf = np.clip((d - g.flyable_from_turns * R) / (g.flyable_blend_turns * R), 0.0, 1.0)
        return ox, oy, wf * fvals + (1 - wf) * vals

    def seed(self, states: Array, roll: Array, t0: float, cold: bool = True) -> None:
        """Use a given horizon (a fallback, ``cold``: the next solve is a cold one; or a
        capture) as the next warm start; multipliers are dropped."""
        self.failures += int(cold)
        self._z = self.layout.pack(states, roll, float(roll[0]) if roll.size else 0.0)
        self._t0 = t0
        self._lam_g = None
        self._lam_x = None

    def solve(self, x0: Array, t_s: float, u_prev: float) -> HorizonSolution:
        nlp = self.nlp
        guess = None
        lam_g = lam_x = None
        if self._z is not None and self._t0 is not None:
            k = round((t_s - self._t0) / self.dt)
            states, _roll = nlp.unpack(self._z)
            k = min(max(k, 0), self.M)
            # unwrap ψ of the new state next to the guess's heading at that time
            ref = states[k, 2]
            x0 = x0.copy()
            x0[2] = ref + (x0[2] - ref + math.pi) % (2 * math.pi) - math.pi
            guess = self.layout.shift(self._z, k, self.layout.BLOCK)
            _st, roll = nlp.unpack(guess)
            guess = nlp.pack(nlp.simulate(x0, roll, self.request.wind.components_m_s), roll,
                             u_prev)
            if self._lam_g is not None and self._lam_x is not None:
                lam_g = self.layout.shift(self._lam_g, k, self.layout.rows_per_stage)
                lam_x = self.layout.shift(self._lam_x, k, self.layout.BLOCK)
        else:
            # cold: straight-ahead guess
            ts = np.arange(self.M + 1) * self.dt
            wx, wy = self.request.wind.components_m_s
            v = nlp.v
            sx = x0[0] + ts * (v * math.cos(x0[2]) + wx)
            sy = x0[1] + ts * (v * math.sin(x0[2]) + wy)
            st = np.stack([sx, sy, np.full_like(ts, x0[2]), np.zeros_like(ts)], axis=1)
            guess = nlp.pack(st, np.zeros(self.M), u_prev)
        zones, changed = self.zone_slots(float(x0[0]), float(x0[1]))
        if lam_g is not None and changed:  # a slot's new zone starts without a multiplier
            rows = np.stack([self.layout.zone_rows(k) for k in range(self.M + 1)])
            lam_g = lam_g.copy()
            lam_g[rows[:, changed].ravel()] = 0.0
        ox, oy, vals = self._position_value(float(x0[0]), float(x0[1]))
        hox, hoy, hvals = self.field.excess_patch(float(x0[0]), float(x0[1]), nlp.hhalf,
                                                  self.hstride)
        p = nlp.parameters(
            x0, self.request.wind.components_m_s, self.weights,
            (self.request.target.x_m, self.request.target.y_m),
            zones, (ox, oy), vals, hvals, (hox, hoy),
            self.station_slots(float(x0[0]), float(x0[1])), self.area, self.turn,
        )
        cold = self.failures > 0
        res, z, lg, lx = nlp.solve(p, u_prev, guess, None if cold else lam_g,
                                   None if cold else lam_x, cold=cold)
        self.solves += 1
        self._last = (x0, p, u_prev, t_s)
        # in real time only while the warm solve left half the budget (the two within 1.5 ×)
        if self._t_first is None:
            self._t_first = t_s
        if self._route_due(x0, t_s) and (not self.options.nlp.realtime
                                    or res.solve_ms < 500.0 * self.request.planner.solve_budget_s):
            res, z, lg, lx = self._route_candidate(x0, p, u_prev, (res, z, lg, lx))
        if res.success:
            self.failures = 0
            self._z, self._lam_g, self._lam_x, self._t0 = z, lg, lx, t_s
        return res

    def retry_along_route(self) -> HorizonSolution | None:
        """The last solve again, from a guess along the flyable route (same parameters), for a
        plan the planner would not fly; None when there is no route or it does not converge.
        On success it becomes the warm start."""
        if self._last is None:
            return None
        x0, p, u_prev, t_s = self._last
        nlp = self.nlp
        wind = self.request.wind.components_m_s
        route = self.field.route_from(float(x0[0]), float(x0[1]),
                                      ground_track(float(x0[2]), nlp.v, *wind))
        if route is None:
            return None
        roll = pursue(LateralState(*map(float, x0)), route[0], route[1], self.M, self.dt,
                      self.lateral, wind)
        res, z, lg, lx = nlp.solve(p, u_prev, nlp.pack(nlp.simulate(x0, roll, wind), roll,
                                                       u_prev))
        self.route_tried += 1
        if not res.success:
            return None
        self.failures = 0
        self._z, self._lam_g, self._lam_x, self._t0 = z, lg, lx, t_s
        return res

    def _entry_route(self, x0: Array) -> tuple[Array, Array] | None:
        """The route from the pose ``x0`` via the cheapest flown entry into the lattice."""
        return self.field.route_via(start_entries(
            self.request, self.field.lattice, self.options.guidance.heading_margin_m,
            pose=LateralState(*map(float, x0)), ahead_s=(0.0,)))

    def _in_start_phase(self, t_s: float) -> bool:
        """Within ``RouteOptions.start_phase_s`` of the first solve, until the turn round is
        done (``_turned_round``)."""
        return (not self._turned_round and self._t_first is not None
                and t_s - self._t_first < self.options.route.start_phase_s)

    def start_route(self, state: LateralState, t_s: float) -> tuple[Array, Array] | None:
        """In the start phase, the route from the pose via its cheapest entry into the lattice
        (the first solve's flown entries, then the closed-form arcs): the turn round a capture
        pursues; None after it (the route from the nearest node then serves)."""
        if not self._in_start_phase(t_s):
            return None
        if self.solves <= 1 and self.entry_route is not None:
            return self.entry_route
        return self.field.route_via(arc_entries(
            self.request, self.field.lattice, self.options.guidance.heading_margin_m, state))

    def _pose_price(self, res: HorizonSolution) -> float:
        """A solved horizon flown on from its end pose: W_o1·Δ + W_o2·Δ·(outside coverage) over
        its nodes until the arrival disc, plus the cheapest flown entry from the end pose into
        the flyable lattice and V on from there (planners/start_fan.py)."""
        w = self.field.weights
        st = res.states
        t = self.request.target
        inside = np.hypot(st[:, 0] - t.x_m, st[:, 1] - t.y_m) <= \
            self.request.planner.arrival_radius_m
        if inside.any():
            k = int(np.argmax(inside))
            cov = covered(st[:k, 0], st[:k, 1], self.request)
            return float(res.dt_s * (w.w_target * k + w.w_connectivity * (~cov).sum()))
        cov = covered(st[1:, 0], st[1:, 1], self.request)
        run = res.dt_s * (w.w_target * cov.size + w.w_connectivity * (~cov).sum())
        end = LateralState(*map(float, st[-1]))
        return float(run) + self.field.price_via(arc_entries(
            self.request, self.field.lattice, self.options.guidance.heading_margin_m, end))

    def _route_due(self, x0: Array, t_s: float) -> bool:
        r = self.options.route
        if not r.enabled:
            return False
        if self._in_start_phase(t_s):
            return True
        if (self.solves - 1) % r.every:
            return False
        t = self.request.target
        far = r.from_turns * self.request.vehicle.turn_radius_m
        return math.hypot(float(x0[0]) - t.x_m, float(x0[1]) - t.y_m) >= far

    def _route_candidate(self, x0: Array, p: Array, u_prev: float,
                         warm: tuple[HorizonSolution, Array, Array, Array]
                         ) -> tuple[HorizonSolution, Array, Array, Array]:
        """The better of the warm solve and a solve from a guess along the flyable route from
        the current state (same parameters, so the objectives compare); solve times add up."""
        nlp = self.nlp
        wind = self.request.wind.components_m_s
        start = self._in_start_phase(self._last[3] if self._last is not None else 0.0)
        posed = self.options.route.pose_priced
        if self.solves == 1:
            # the first: from the pose itself, over the flown entries into the lattice
            route = self.entry_route = self._entry_route(x0)
        elif start or posed:
            entries = arc_entries(self.request, self.field.lattice,
                                  self.options.guidance.heading_margin_m,
                                  LateralState(*map(float, x0)))
            route = self.field.route_via(entries)
            if start:
                best = self.field.cheapest(entries)
                self._turned_round = best is None or best.turn_rad < math.radians(
                    self.options.route.aligned_deg)
        else:
            route = self.field.route_from(float(x0[0]), float(x0[1]),
                                          ground_track(float(x0[2]), nlp.v, *wind))
        if route is None:
            return warm
        roll = pursue(LateralState(*map(float, x0)), route[0], route[1], self.M, self.dt,
                      self.lateral, wind)
        guess = nlp.pack(nlp.simulate(x0, roll, wind), roll, u_prev)
        self.route_tried += 1
        cand = nlp.solve(p, u_prev, guess)
        res, alt = warm[0], cand[0]
        if (start or posed) and alt.success and res.success:
            # the turn-round side: the horizons flown on into the lattice from their end poses
            gain = self.options.route.gain if start else self.options.route.pose_gain
            better = self._pose_price(alt) < self._pose_price(res) - gain
        else:
            better = alt.success and (not res.success or (
                alt.objective is not None and res.objective is not None
                and alt.objective < res.objective - self.options.route.gain))
        kept, other = (cand, res) if better else (warm, alt)
        kept[0].solve_ms += other.solve_ms
        self.route_taken += int(better)
        if start and kept[0].success and self.options.route.start_pursuit:
            pursuit = self._start_pursuit(x0, roll, guess, kept)
            if pursuit is not None:
                self.pursuits += 1
                return pursuit
        return kept

    def _start_pursuit(self, x0: Array, roll: Array, guess: Array,
                       kept: tuple[HorizonSolution, Array, Array, Array]
                       ) -> tuple[HorizonSolution, Array, Array, Array] | None:
        """In the start phase, the pursuit of the entry route itself, when its horizon flown on
        into the lattice costs less than the solved one's by ``RouteOptions.gain`` and its nodes
        keep out of the inflated zones (eq. 50) and inside the area's box (eq. 49): the NLP's
        terminal cost, priced mid-turn, can put the turn off by one node at every solve, and
        a turn put off at every replan is never flown. The warm start is then the pursuit (the
        multipliers start at zero)."""
        res = kept[0]
        states = self.nlp.simulate(x0, roll, self.request.wind.components_m_s)
        if not np.all(np.isfinite(states)):
            return None
        zx, zy, zr = self._zones
        if zx.size and np.any(np.hypot(states[:, None, 0] - zx[None, :],
                                       states[:, None, 1] - zy[None, :]) < zr[None, :]):
            return None
        m = self.options.nlp.box_margin_m
        x_min, x_max, y_min, y_max = self.area
        if (states[:, 0].min() < x_min + m or states[:, 0].max() > x_max - m
                or states[:, 1].min() < y_min + m or states[:, 1].max() > y_max - m):
            return None
        plan = HorizonSolution(states, roll.copy(), self.dt, res.status, True, 0, res.solve_ms,
                               None)
        if self._pose_price(plan) >= self._pose_price(res) - self.options.route.gain:
            return None
        return plan, guess, np.zeros_like(kept[2]), np.zeros_like(kept[3])
