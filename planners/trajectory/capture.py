"""Target capture with a guarantee: flights that provably enter the arrival disc.

Near the target the receding-horizon NLP is not left to find the arrival disc by itself: a
6 s horizon that passes beside the target, ending with it behind, has no gradient left towards
it, and the next horizons circle it. Instead, within ``capture_from_m`` of the target every
replan knows a *capture*: roll commands on the planner's node grid, flown by the lateral model
(eq. 24, 28–29 with the steady wind, RK4), that enter the arrival disc (shrunk by
``CaptureOptions.disc_margin_m``) while keeping out of every inflated zone (eq. 50) and inside the
area (eq. 49), and its cost J = Σ (W_o1 + W_o2 · o(p)) Δt up to the arrival (eq. 37 in seconds,
o the outage indicator of eq. 31–33).

The candidates, simulated together (vectorised over candidates):

- *pursuit*: the ground track steered at the target, φ_cmd = sat(K_η · η), η the angle from
  the ground track to the target's bearing (a turn at the bank limit, then straight);
- *route*: pure pursuit of the flyable lattice's route from the current state (the guidance's
  own way to the target, round zones and through coverage; 50 m look-ahead, eq. 26);
- *go-arounds*: a constant command (wings level, or either bank limit) held for a while, then
  pursuit: what a pilot flies when the target lies inside the turning circle;
- *committed*: the rest of the capture flown since the last replan, then pursuit. Its cost falls
  by the cost of the time flown at every replan, so the committed cost is a decreasing
  measure and the flight cannot circle (docs/formulation.md, planner §4a);
- *given prefixes*: e.g. the NLP's horizon, continued by pursuit of the target or of the route:
  the planner flies the NLP's plan only if it captures too and costs no more than the best
  capture.

Pure: numpy and the lateral model; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planners.escape import AREA_MARGIN_M, ground_turn_radius_max, lateral_params
from planners.trajectory.options import CaptureOptions
from planners.trajectory.route_guess import LOOKAHEAD_M, SEARCH_M
from schemas.mission import MissionRequest, ObjectiveWeights
from simulator.lateral import G, LateralState

Array = NDArray[np.float64]

SUB_STEPS = 1
"""RK4 steps per node interval (at the 0.25 s node step RK4 is within 1 cm of the simulator's
0.05 s steps over a 30 s capture; the chosen capture is re-checked at 0.05 s anyway)."""


@dataclass(frozen=True)
class CapturePlan:
    """A capture from a state: commands on the node grid until arrival, its cost and arrival
    time (s from the state), and which candidate it was."""

    cmds: Array
    cost_s: float
    arrive_s: float
    kind: str


def capture_from_m(request: MissionRequest) -> float:
    """Captures are planned within this distance of the target: four still-air turn radii plus
    the wind's drift over the horizon."""
    ps = request.planner
    horizon_s = ps.horizon_steps * ps.step_s
    return 4.0 * request.vehicle.turn_radius_m + horizon_s * request.wind.speed_m_s


class Capture:
    """The capture candidates of one mission (its map, vehicle, wind and weights)."""

    def __init__(self, request: MissionRequest, weights: ObjectiveWeights, dt: float,
                 options: CaptureOptions | None = None) -> None:
        self.options = o = options or CaptureOptions()
        self.request = request
        self.w1, self.w2 = weights.w_target, weights.w_connectivity
        self.dt = dt
        self.params = lateral_params(request)
        self.wx, self.wy = request.wind.components_m_s
        t = request.target
        self.tx, self.ty = t.x_m, t.y_m
        self.r_disc = max(1.0, request.planner.arrival_radius_m - o.disc_margin_m)
        self.reach_m = capture_from_m(request)
        self.roam_m = ground_turn_radius_max(request)
        r_uav = request.vehicle.safety_radius_m
        zones = [z for z in request.map.no_fly_zones
                 if math.hypot(z.x_m - t.x_m, z.y_m - t.y_m) - z.radius_m
                 < 2.5 * self.reach_m + 200.0]
        self.zx = np.array([z.x_m for z in zones])
        self.zy = np.array([z.y_m for z in zones])
        self.zr = np.array([z.radius_m + r_uav + o.zone_margin_m for z in zones])
        st = request.map.base_stations
        self.sx = np.array([s.x_m for s in st])
        self.sy = np.array([s.y_m for s in st])
        self.sr2 = np.array([s.coverage_radius_m**2 for s in st])
        b = request.map.bounds
        m = AREA_MARGIN_M / 2
        self.box = (b.x_min_m + m, b.x_max_m - m, b.y_min_m + m, b.y_max_m - m)
        lim = self.params.bank_limit_rad
        self.prefixes: list[tuple[str, Array]] = [("pursuit", np.zeros(0))]
        for u, name in ((0.0, "straight"), (lim, "left"), (-lim, "right")):
            for h in o.holds_s:
                n = round(h / dt)
                self.prefixes.append((f"{name} {h:g} s, then pursuit", np.full(n, u)))

    def near(self, state: LateralState) -> bool:
        return math.hypot(state.x_m - self.tx, state.y_m - self.ty) <= self.reach_m

    def best(self, state: LateralState, extra: list[tuple[str, Array]] | None = None,
             standard: bool = True, route: tuple[Array, Array] | None = None
             ) -> tuple[CapturePlan | None, dict[str, CapturePlan | None]]:
        """The cheapest capture from ``state`` among the standard candidates (``standard``),
        the pursuit of ``route`` (a polyline from the state to the target), and ``extra``
        prefixes, each continued by pursuit of the target and, with a route, of the route
        (``name`` and ``name + route``); and what became of each ``extra`` one: the cheaper of
        its continuations (None: neither captures safely, or both cost more than the cheapest
        plus ``CaptureOptions.commit_tol_s``)."""
        cands: list[tuple[str, Array, bool]] = []
        if standard:
            cands += [(n, c, False) for n, c in self.prefixes]
            if route is not None:
                cands.append(("route", np.zeros(0), True))
        for n, c in extra or []:
            cands.append((n, c, False))
            if route is not None:
                cands.append((n + " + route", c, True))
        if not cands:
            return None, {}
        plans = self._simulate(state, cands, route)
        ok = [p for p in plans if p is not None]
        wanted = {n for n, _c in extra or []}
        named: dict[str, CapturePlan | None] = dict.fromkeys(wanted)
        for (n, _c, _r), plan in zip(cands, plans, strict=True):
            key = n.removesuffix(" + route")
            old = named.get(key)
            if key in wanted and plan is not None and (old is None or plan.cost_s < old.cost_s):
                named[key] = plan
        return (min(ok, key=lambda p: p.cost_s) if ok else None), named

    # -- the vectorised simulation ---------------------------------------------------------
    def _simulate(self, s: LateralState, cands: list[tuple[str, Array, bool]],
                  route: tuple[Array, Array] | None = None) -> list[CapturePlan | None]:
        K = len(cands)
        p = self.params
        v, tau, lim = p.airspeed_m_s, p.roll_time_constant_s, p.bank_limit_rad
        wx, wy = self.wx, self.wy
        L = max(c.size for _n, c, _r in cands)
        pre = np.full((K, max(L, 1)), np.nan)
        for i, (_n, c, _r) in enumerate(cands):
            pre[i, : c.size] = c
        follow = np.array([r for _n, _c, r in cands], dtype=bool) & (route is not None)
        if route is not None:
            rx, ry = route
            s_cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rx), np.diff(ry)))])
        along = np.zeros(K)
        probe = np.linspace(0.0, SEARCH_M, 21)
        x = np.full(K, s.x_m)
        y = np.full(K, s.y_m)
        psi = np.full(K, s.psi_rad)
        phi = np.full(K, s.phi_rad)
        alive = np.ones(K, dtype=bool)
        arrive = np.full(K, np.nan)
        cost = np.zeros(K)
        best_cost = math.inf
        n_max = math.ceil(self.options.max_s / self.dt)
        cmds = np.zeros((K, n_max))
        h = self.dt / SUB_STEPS
        x0b, x1b, y0b, y1b = self.box

        def f(psi_: Array, phi_: Array, u_: Array) -> tuple[Array, Array, Array, Array]:
            return (v * np.cos(psi_) + wx, v * np.sin(psi_) + wy, G * np.tan(phi_) / v,
                    (u_ - phi_) / tau)

        # a capture stays within this of the target (farther, it wanders: dropped), and only
        # the zones that reach into that disc are checked
        roam = math.hypot(s.x_m - self.tx, s.y_m - self.ty) + 3.0 * self.roam_m
        zk = np.hypot(self.zx - self.tx, self.zy - self.ty) - self.zr < roam
        zx, zy, zr = self.zx[zk], self.zy[zk], self.zr[zk]
        sk = np.hypot(self.sx - self.tx, self.sy - self.ty) - np.sqrt(self.sr2) < roam
        sx, sy, sr2 = self.sx[sk], self.sy[sk], self.sr2[sk]
        for k in range(n_max):
            if not alive.any():
                break
            # the command over this interval: the prefix, else pursuit of the target or of the
            # route (pure pursuit of the point LOOKAHEAD_M ahead of the nearest route point)
            u = pre[:, k] if k < pre.shape[1] else np.full(K, np.nan)
            free = np.isnan(u)
            if free.any():
                track = np.arctan2(v * np.sin(psi) + wy, v * np.cos(psi) + wx)
                eta = np.arctan2(self.ty - y, self.tx - x) - track
                eta = (eta + math.pi) % (2 * math.pi) - math.pi
                cmd = np.clip(self.options.gain * eta, -lim, lim)
                on = free & follow
                if on.any():
                    ss = along[on, None] + probe[None, :]
                    d2 = ((np.interp(ss, s_cum, rx) - x[on, None]) ** 2
                          + (np.interp(ss, s_cum, ry) - y[on, None]) ** 2)
                    along[on] = ss[np.arange(ss.shape[0]), np.argmin(d2, axis=1)]
                    look = along[on] + LOOKAHEAD_M
                    lx, ly = np.interp(look, s_cum, rx), np.interp(look, s_cum, ry)
                    vg = np.hypot(v * np.cos(psi[on]) + wx, v * np.sin(psi[on]) + wy)
                    e2 = np.arctan2(ly - y[on], lx - x[on]) - track[on]
                    e2 = (e2 + math.pi) % (2 * math.pi) - math.pi
                    dist = np.maximum(np.hypot(lx - x[on], ly - y[on]), 1.0)
                    cmd[on] = np.clip(np.arctan(v * 2.0 * vg * np.sin(e2) / dist / G),
                                      -lim, lim)
                u = np.where(free, cmd, u)
            u = np.clip(u, -lim, lim)
            cmds[:, k] = u
            for j in range(SUB_STEPS):
                k1 = f(psi, phi, u)
                k2 = f(psi + h / 2 * k1[2], phi + h / 2 * k1[3], u)
                k3 = f(psi + h / 2 * k2[2], phi + h / 2 * k2[3], u)
                k4 = f(psi + h * k3[2], phi + h * k3[3], u)
                nx = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                ny = y + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                psi = psi + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
                phi = phi + h / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
                # arrival: the segment passes within the shrunk disc (cannot be overflown);
                # tt is where it first enters, |p + tt·d − T| = r
                dx, dy = nx - x, ny - y
                l2 = np.maximum(dx * dx + dy * dy, 1e-12)
                fx, fy = x - self.tx, y - self.ty
                bq = fx * dx + fy * dy
                cq = fx * fx + fy * fy - self.r_disc**2
                disc = bq * bq - l2 * cq
                s1 = (-bq - np.sqrt(np.maximum(disc, 0.0))) / l2
                hit = alive & ((cq <= 0.0) | ((disc >= 0.0) & (s1 >= 0.0) & (s1 <= 1.0)))
                tt = np.clip(s1, 0.0, 1.0)
                mx, my = 0.5 * (x + nx), 0.5 * (y + ny)
                if sx.size:
                    cov = ((mx[:, None] - sx) ** 2 + (my[:, None] - sy) ** 2 <= sr2).any(axis=1)
                    rate = self.w1 + self.w2 * (~cov)
                else:
                    rate = np.full(K, self.w1 + self.w2)
                cost = cost + np.where(alive, rate * h * np.where(hit, tt, 1.0), 0.0)
                t_now = k * self.dt + (j + 1) * h
                arrive = np.where(hit, t_now - h * (1 - tt), arrive)
                alive &= ~hit
                if hit.any():
                    best_cost = min(best_cost, float(cost[hit].min()))
                # a candidate already dearer than an arrived one plus the tolerance cannot win
                alive &= cost <= best_cost + self.options.commit_tol_s
                x, y = nx, ny
                bad = ((x < x0b) | (x > x1b) | (y < y0b) | (y > y1b)
                       | (np.hypot(x - self.tx, y - self.ty) > roam))
                if zx.size:
                    bad |= (np.hypot(x[:, None] - zx, y[:, None] - zy) < zr).any(axis=1)
                alive &= ~bad
        out: list[CapturePlan | None] = []
        for i, (name, _c, _r) in enumerate(cands):
            if np.isnan(arrive[i]) or cost[i] > best_cost + self.options.commit_tol_s:
                out.append(None)
                continue
            n = max(1, math.ceil(arrive[i] / self.dt - 1e-9))
            out.append(CapturePlan(cmds[i, :n].copy(), float(cost[i]), float(arrive[i]), name))
        return out


__all__ = ["Capture", "CapturePlan", "capture_from_m"]
