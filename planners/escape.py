"""Is a pose flyable? The extreme turns from it, checked against the no-fly zones (eq. 50) and the
operating area (eq. 49).

A pose has a *way out of the zones* when some constant roll command keeps it out of every
inflated zone for ``ESCAPE_LOOKAHEAD_S``; it has a *way out of the area* when some constant
command keeps it inside the area until its ground track points into the area (within
``INWARD_RAD`` of the bearing to the area's centre), or it is already deep inside (farther from
every edge than ``deep_inside_m``): from there the straight line to the centre stays inside, the
area being convex. A submission whose start pose has no command with both is refused
(``infeasible``, field ``start``); the planner accepts a horizon only if its end state has a way
out of the area (docs/formulation.md, planner §4).

Also the constant-command tracks and zone clearances the planner's fallback uses. Kept out of
``planners.trajectory`` so that the planner service can check submissions without importing
CasADi (pure: numpy and the simulator's kinematics only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.mission import MissionRequest
from simulator.lateral import G, LateralParams, LateralState, rk4_step

Array = NDArray[np.float64]

ESCAPE_LOOKAHEAD_S = 4.0
"""A start pose is flyable when some constant roll command keeps it out of every inflated zone
for this long (about the time to roll in and turn 45°): the extreme turns bound what the
aircraft can reach that soon, so when all of them enter a zone no command avoids it."""


def lateral_params(request: MissionRequest) -> LateralParams:
    """The simulator's lateral parameters of the request's vehicle (eq. 24, 48)."""
    veh = request.vehicle
    return LateralParams(veh.airspeed_m_s, veh.roll_time_constant_s,
                         math.radians(veh.bank_limit_deg))


def constant_command_track(state: LateralState, cmd: float, duration_s: float, step_s: float,
                           request: MissionRequest) -> tuple[Array, Array]:
    """Positions (the start included) under a constant roll command, with the mission's wind."""
    params = lateral_params(request)
    wx, wy = request.wind.components_m_s
    s = state
    xs, ys = [s.x_m], [s.y_m]
    for _ in range(round(duration_s / step_s)):
        s = rk4_step(s, cmd, step_s, params, wx, wy)
        xs.append(s.x_m)
        ys.append(s.y_m)
    return np.array(xs), np.array(ys)


def zone_clearances(xs: Array, ys: Array, request: MissionRequest) -> Array:
    """Per point: the distance (m) to the nearest zone inflated by r_uav (∞ without zones)."""
    zones = request.map.no_fly_zones
    if not zones:
        return np.full(np.shape(xs), math.inf)
    r_uav = request.vehicle.safety_radius_m
    zx = np.array([z.x_m for z in zones])
    zy = np.array([z.y_m for z in zones])
    zr = np.array([z.radius_m + r_uav for z in zones])
    return np.asarray((np.hypot(xs[:, None] - zx[None, :], ys[:, None] - zy[None, :])
                       - zr[None, :]).min(axis=1))


def zone_clearance(xs: Array, ys: Array, request: MissionRequest) -> float:
    """Least distance (m) of the points to any zone inflated by r_uav (∞ without zones)."""
    return float(zone_clearances(xs, ys, request).min(initial=math.inf))


INWARD_RAD = math.radians(60.0)
"""A ground track within this of the bearing to the area's centre points into the area."""
AREA_STEP_S = 0.1
"""Sample spacing of the area way-out tracks (a 37 m/s ground chord sags < 0.01 m)."""
AREA_MARGIN_M = 2.0
"""Clearance from the area's edges a way-out track keeps (more than the horizon NLP's node
margin, so that a pose with a way out leaves the NLP a feasible horizon)."""


def turn_tracks(state: LateralState, cmds: Array, t: Array, params: LateralParams,
                wind: tuple[float, float]) -> tuple[Array, Array, Array]:
    """Positions and air headings (rows: commands, columns: the times ``t``, starting at 0)
    under each constant roll command: φ(t) = u + (φ₀ − u)e^(−t/τ) exactly (eq. 24), then
    ψ̇ = g tan φ / v and the ground velocity with wind (eq. 28) by the cumulative trapezoid
    rule."""
    k = cmds.size
    return tracks_from(np.full(k, state.x_m), np.full(k, state.y_m), np.full(k, state.psi_rad),
                       np.full(k, state.phi_rad), cmds, t, params, wind)[:3]


def tracks_from(x0: Array, y0: Array, psi0: Array, phi0: Array, cmds: Array, t: Array,
                params: LateralParams, wind: tuple[float, float]
                ) -> tuple[Array, Array, Array, Array]:
    """:func:`turn_tracks` from one state per row (and its roll φ, the fourth result)."""
    lim = params.bank_limit_rad
    u = np.clip(cmds, -lim, lim)[:, None]
    tt = t[None, :]
    phi = u + (phi0[:, None] - u) * np.exp(-tt / params.roll_time_constant_s)
    dt = np.diff(t)[None, :]

    def cum(f: Array) -> Array:
        steps = np.cumsum(dt / 2 * (f[:, 1:] + f[:, :-1]), axis=1)
        return np.concatenate([np.zeros((f.shape[0], 1)), steps], axis=1)

    psi = psi0[:, None] + cum(G * np.tan(phi) / params.airspeed_m_s)
    xs = x0[:, None] + cum(params.airspeed_m_s * np.cos(psi) + wind[0])
    ys = y0[:, None] + cum(params.airspeed_m_s * np.sin(psi) + wind[1])
    return xs, ys, psi, phi


def ground_turn_radius_max(request: MissionRequest, bank_rad: float | None = None) -> float:
    """The largest ground radius of a coordinated turn at ``bank_rad`` (the bank limit by
    default) over all headings: flown downwind, (v + W)² / (g tan φ) (eq. 26, 28)."""
    veh = request.vehicle
    bank = math.radians(veh.bank_limit_deg) if bank_rad is None else bank_rad
    return (veh.airspeed_m_s + request.wind.speed_m_s) ** 2 / (G * math.tan(bank))


def deep_inside_m(request: MissionRequest) -> float:
    """Farther than this from every edge, any heading has room to turn round: two of the
    largest ground turn radii plus the roll-in (τ at the ground speed)."""
    veh = request.vehicle
    return (2.0 * ground_turn_radius_max(request)
            + veh.roll_time_constant_s * (veh.airspeed_m_s + request.wind.speed_m_s))


def edge_clearance(xs: Array, ys: Array, request: MissionRequest) -> Array:
    """Distance of each point to the nearest edge of the area (negative outside, eq. 49)."""
    b = request.map.bounds
    return np.asarray(np.minimum(np.minimum(xs - b.x_min_m, b.x_max_m - xs),
                                 np.minimum(ys - b.y_min_m, b.y_max_m - ys)))


class AreaEscape:
    """The area way-out test of one mission (module docstring), vectorised over the commands
    ±φ_max, ±φ_max/2 and 0."""

    def __init__(self, request: MissionRequest) -> None:
        self.request = request
        self.params = lateral_params(request)
        self.wind = request.wind.components_m_s
        lim = self.params.bank_limit_rad
        self.cmds = np.array([lim, -lim, lim / 2, -lim / 2, 0.0])
        # a full circle at half the bank limit, plus the roll-in: long enough to point inward
        rate = G * math.tan(lim / 2) / self.params.airspeed_m_s
        horizon = 2 * math.pi / rate + 2 * self.params.roll_time_constant_s
        self.t: Array = AREA_STEP_S * np.arange(math.ceil(horizon / AREA_STEP_S) + 1.0)
        self.deep_m = deep_inside_m(request)
        b = request.map.bounds
        self.cx, self.cy = 0.5 * (b.x_min_m + b.x_max_m), 0.5 * (b.y_min_m + b.y_max_m)
        zones = request.map.no_fly_zones
        r_uav = request.vehicle.safety_radius_m
        self.zx = np.array([z.x_m for z in zones], dtype=float)
        self.zy = np.array([z.y_m for z in zones], dtype=float)
        self.zr = np.array([z.radius_m + r_uav for z in zones], dtype=float)

    def deep(self, state: LateralState) -> bool:
        """Whether ``state`` is deep inside (farther than ``deep_inside_m`` from every edge)."""
        return bool(edge_clearance(np.array([state.x_m]), np.array([state.y_m]),
                                   self.request)[0] >= self.deep_m)

    def _tracks(self, state: LateralState) -> tuple[Array, NDArray[np.int64]]:
        """Per command: the edge clearance along its track, and the first sample at which it
        points inward or is deep inside (−1: never within a circle)."""
        xs, ys, psi = turn_tracks(state, self.cmds, self.t, self.params, self.wind)
        gx = self.params.airspeed_m_s * np.cos(psi) + self.wind[0]
        gy = self.params.airspeed_m_s * np.sin(psi) + self.wind[1]
        off = np.arctan2(self.cy - ys, self.cx - xs) - np.arctan2(gy, gx)
        off = np.abs((off + math.pi) % (2 * math.pi) - math.pi)
        edge = edge_clearance(xs, ys, self.request)
        done = (off <= INWARD_RAD) | (edge >= self.deep_m)
        return edge, np.where(done.any(axis=1), done.argmax(axis=1), -1)

    def clearances(self, state: LateralState) -> Array:
        """Per command: the least edge clearance (m, beyond ``AREA_MARGIN_M``) until the track
        points inward or is deep inside; −inf when it never does within a circle."""
        if self.deep(state):
            return np.full(self.cmds.size, math.inf)
        edge, first = self._tracks(state)
        out = np.full(self.cmds.size, -math.inf)
        for i, k in enumerate(first):
            if k >= 0:
                out[i] = float(edge[i, : k + 1].min()) - AREA_MARGIN_M
        return out

    def way_out(self, state: LateralState) -> float:
        """The best command's clearance (m); negative: every turn leaves the area first."""
        return float(self.clearances(state).max())

    def manoeuvre(self, state: LateralState, dt: float, n: int) -> Array:
        """n commands on the dt grid of the best way out: its command held until the track
        points inward (or is deep inside), then wings level. Its remainder from any point
        along it is again a way out, so a horizon extended along it keeps one."""
        if self.deep(state):
            return np.zeros(n)
        i = int(np.argmax(self.clearances(state)))
        hold = float(self.hold_times(state)[i])
        u = float(self.cmds[i])
        return np.array([u if k * dt < hold - 1e-9 else 0.0 for k in range(n)])

    def certified(self, state: LateralState, dt: float, n: int) -> Array | None:
        """n commands on the dt grid of a way out that also keeps out of every zone inflated
        by r_uav (eq. 50) over its turn and ``ESCAPE_LOOKAHEAD_S`` of wings level beyond
        (where the area asks for no turn: the command held for that long); the one with the
        largest clearance from both, None if none does. Closed form (``tracks_from``)."""
        p = self.params
        area = self.clearances(state)
        holds = self.hold_times(state)
        look = AREA_STEP_S * np.arange(round(ESCAPE_LOOKAHEAD_S / AREA_STEP_S) + 1.0)
        k = self.cmds.size
        if self.deep(state):
            xs, ys, _psi, _phi = tracks_from(
                np.full(k, state.x_m), np.full(k, state.y_m), np.full(k, state.psi_rad),
                np.full(k, state.phi_rad), self.cmds, look, p, self.wind)
            clear = np.minimum(self._zone_clear(xs, ys), edge_clearance(xs, ys, self.request)
                               .min(axis=1))
            ok = clear >= 0.0
            hold = np.full(k, math.inf)
        elif not np.isfinite(holds).any():
            return None
        else:
            xs, ys, psi, phi = tracks_from(
                np.full(k, state.x_m), np.full(k, state.y_m), np.full(k, state.psi_rad),
                np.full(k, state.phi_rad), self.cmds, self.t, p, self.wind)
            idx = np.where(np.isfinite(holds), np.round(holds / AREA_STEP_S), 0).astype(int)
            rows = np.arange(k)
            turn = self.t[None, :] <= self.t[idx][:, None] + 1e-9
            zx, zy = np.where(turn, xs, np.nan), np.where(turn, ys, np.nan)
            # then wings level for ESCAPE_LOOKAHEAD_S from where the turn ends (roll-out exact)
            sx, sy, _sp, _sf = tracks_from(xs[rows, idx], ys[rows, idx], psi[rows, idx],
                                           phi[rows, idx], np.zeros(k), look, p, self.wind)
            clear = np.minimum(self._zone_clear(zx, zy), self._zone_clear(sx, sy))
            clear = np.minimum(clear, edge_clearance(sx, sy, self.request).min(axis=1))
            ok = np.isfinite(holds) & (area >= 0.0) & (clear >= 0.0)
            hold = holds
        if not ok.any():
            return None
        i = int(np.argmax(np.where(ok, np.minimum(clear, area), -np.inf)))
        u = float(self.cmds[i])
        return np.array([u if j * dt < hold[i] - 1e-9 else 0.0 for j in range(n)])

    def _zone_clear(self, xs: Array, ys: Array) -> Array:
        """Per row: the least distance of its (non-NaN) points to a zone inflated by r_uav."""
        if self.zx.size == 0:
            return np.full(xs.shape[0], math.inf)
        px, py = xs.ravel(), ys.ravel()
        keep = np.isfinite(px)
        near = (np.hypot(self.zx - np.nanmean(px), self.zy - np.nanmean(py)) - self.zr
                < np.nanmax(np.hypot(px[keep] - np.nanmean(px), py[keep] - np.nanmean(py)))
                + 1.0)
        if not near.any():
            return np.full(xs.shape[0], math.inf)
        d = (np.hypot(xs[:, :, None] - self.zx[near], ys[:, :, None] - self.zy[near])
             - self.zr[near])
        return np.asarray(np.nanmin(np.where(np.isnan(d), np.inf, d), axis=(1, 2)))

    def hold_times(self, state: LateralState) -> Array:
        """Per command: how long it is held before its track points inward or is deep inside
        (inf when it never does within a circle, and for a state deep inside, where the area
        asks for no turn)."""
        if self.deep(state):
            return np.full(self.cmds.size, math.inf)
        _edge, first = self._tracks(state)
        return np.where(first >= 0, self.t[np.maximum(first, 0)], math.inf)


@dataclass(frozen=True)
class Escape:
    """One escape manoeuvre: its commands on a grid, when it first enters an inflated zone and
    when it first leaves the area within its judged window (inf: never), and its least
    clearance from both there."""

    cmds: Array
    t_zone_s: float
    t_area_s: float
    clearance_m: float

    @property
    def clean(self) -> bool:
        return math.isinf(self.t_zone_s) and math.isinf(self.t_area_s)

    def rank(self) -> tuple[float, float, float]:
        """Larger is better: out of the zones the longest, then inside the area the longest,
        then the largest clearance."""
        return (self.t_zone_s, self.t_area_s, self.clearance_m)


ESCAPE_STEP_S = 0.125
"""Integration step of the escape manoeuvres."""


def escapes(state: LateralState, request: MissionRequest, dt: float, n: int,
            area: AreaEscape | None = None, min_window_s: float = 0.0) -> list[Escape]:
    """The escape manoeuvres from ``state``, n commands on the dt grid each: a constant roll
    command of ``AreaEscape.cmds`` held until its track points into the area, then wings level
    (held throughout where it already does and deep inside, where the area asks for no turn, and
    where it never does). Each is judged, against the zones inflated by r_uav (eq. 50) and the
    area's edges (eq. 49), over its turn and ``ESCAPE_LOOKAHEAD_S`` beyond (at least
    ``min_window_s``; until it leaves the area if it never points back in): the straight flight
    after the turn is the next horizon's to steer, not a commitment."""
    area = area or AreaEscape(request)
    params = lateral_params(request)
    wx, wy = request.wind.components_m_s
    sub = max(1, math.ceil(dt / ESCAPE_STEP_S - 1e-9))
    out = []
    deep = area.deep(state)
    for u, hold in zip(area.cmds, area.hold_times(state), strict=True):
        if deep or hold <= 0.0:  # the area asks for no turn: the command is held throughout
            hold, window = math.inf, max(min_window_s, ESCAPE_LOOKAHEAD_S)
        elif math.isfinite(hold):
            window = max(min_window_s, hold + ESCAPE_LOOKAHEAD_S)
        else:  # never points back in: judged until it leaves the area
            window = max(min_window_s, float(area.t[-1]))
        cmds = np.array([float(u) if k * dt < hold - 1e-9 else 0.0 for k in range(n)])
        xs, ys = [state.x_m], [state.y_m]
        s = state
        for k in range(math.ceil(window / dt - 1e-9)):
            c = float(cmds[k]) if k < n else (float(u) if k * dt < hold - 1e-9 else 0.0)
            for _ in range(sub):
                s = rk4_step(s, c, dt / sub, params, wx, wy)
                xs.append(s.x_m)
                ys.append(s.y_m)
        ax, ay = np.array(xs), np.array(ys)
        zone, edge = zone_clearances(ax, ay, request), edge_clearance(ax, ay, request)
        out.append(Escape(cmds, _first_below(zone, dt / sub), _first_below(edge, dt / sub),
                          float(np.minimum(zone, edge).min())))
    return out


def _first_below(clear: Array, step_s: float) -> float:
    """The time of the first sample below zero (inf: none)."""
    bad = np.flatnonzero(clear < 0.0)
    return float(bad[0] * step_s) if bad.size else math.inf


def start_zone_clearances(request: MissionRequest) -> Array:
    """Per constant roll command ±φ_max, ±φ_max/2, 0 (the order of ``AreaEscape.cmds``): the
    least clearance (m, negative = inside r_area + r_uav) to the no-fly zones over
    ``ESCAPE_LOOKAHEAD_S`` from the start pose (eq. 24, 28 with the mission's wind)."""
    lim = math.radians(request.vehicle.bank_limit_deg)
    cmds = (lim, -lim, lim / 2, -lim / 2, 0.0)
    if not request.map.no_fly_zones:
        return np.full(len(cmds), math.inf)
    st = request.start
    start = LateralState(st.x_m, st.y_m, math.radians(st.heading_deg))
    out = []
    for cmd in cmds:
        xs, ys = constant_command_track(start, cmd, ESCAPE_LOOKAHEAD_S, 0.05, request)
        out.append(zone_clearance(xs[1:], ys[1:], request))
    return np.array(out)


def start_escape_clearance(request: MissionRequest) -> float:
    """Largest clearance (m, negative = inside r_area + r_uav) to the no-fly zones over
    ``ESCAPE_LOOKAHEAD_S`` from the start pose, over the constant roll commands ±φ_max, ±φ_max/2
    and 0 (eq. 24, 28 with the mission's wind)."""
    return float(start_zone_clearances(request).max())


def start_area_clearances(request: MissionRequest) -> Array:
    """Per command (as :func:`start_zone_clearances`): the start pose's area way-out clearance
    (m; negative: that turn leaves the area before it points back in)."""
    st = request.start
    return AreaEscape(request).clearances(
        LateralState(st.x_m, st.y_m, math.radians(st.heading_deg)))


def check_start_escape(request: MissionRequest) -> str | None:
    """None when some escape manoeuvre from the start pose (:func:`escapes`) stays out of every
    zone and inside the area over its judged window, else the reason (naming ``start``)."""
    st = request.start
    start = LateralState(st.x_m, st.y_m, math.radians(st.heading_deg))
    found = escapes(start, request, 0.25, 1)
    if any(e.clean for e in found):
        return None
    zone = start_zone_clearances(request)
    area = start_area_clearances(request)
    latest = max(min(e.t_zone_s, e.t_area_s) for e in found)
    if zone.max() < 0.0:
        return (f"start: every turn from the start pose enters a no-fly zone within "
                f"{ESCAPE_LOOKAHEAD_S:g} s (best clearance {zone.max():.1f} m); move the start "
                f"or change its heading")
    if area.max() < 0.0:
        best = area.max()
        where = ("" if not math.isfinite(best)
                 else f" (best {best + AREA_MARGIN_M:.1f} m from the edge, "
                      f"{AREA_MARGIN_M:g} m needed)")
        return (f"start: every turn from the start pose leaves the operating area before it "
                f"points back in{where}; move the start inward or turn its heading towards the "
                f"area")
    return (f"start: every turn from the start pose that points back into the operating area "
            f"enters a no-fly zone, and the others leave the area (the best keeps clear for "
            f"{latest:.1f} s); move the start or change its heading")
