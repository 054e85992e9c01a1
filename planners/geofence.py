"""The flying vehicle's last line of defence: out of every no-fly zone (eq. 50) and inside the
operating area (eq. 49), whatever the planner does.

Each tick the vehicle hands the guard what it is about to fly:

* **a fresh plan**: its command and its path ahead (the plan's nodes from the one in force).
  The plan stands while that path, less how far the aircraft is off it, stays clear of every
  inflated zone and inside the area (what the planner checked, re-checked from where the
  aircraft actually is: a plan solved from late telemetry, or flown after drift, can fail it).
  Planned flights are flown untouched (tests: the default and the robustness missions).
* **no fresh plan** (the vehicle loiters): the loiter is an *orbit* the guard certified (below),
  preferring one whose circle lies in coverage; it is kept for ever.
* **any other command**, or a plan whose path fails: a viability guard. The command stands if,
  after one more tick of it, an *escape* is certified; otherwise the guard flies an escape now,
  and keeps it until the given command is safe again.

Escapes, both vectorised over their commands (closed-form roll lag, eq. 24; trapezoid
quadrature of eq. 28 on a 0.1 s grid):

* the escape manoeuvres of planners/escape.py (``escapes``, with the hold times of
  ``AreaEscape``): a constant roll command u ∈ {±φ_max, ±φ_max/2, 0} held until the ground track
  points into the area (held throughout where it already does, and deep inside the area), then
  wings level; certified when its track keeps ``GUARD_MARGIN_M`` outside every inflated zone and
  ``GUARD_AREA_MARGIN_M`` inside the area over its window (its turn and ``ESCAPE_LOOKAHEAD_S``
  beyond; for the zones at least ``guard_lookahead_s``, a 120° turn at the bank limit);
* orbits: a bank held for 3 τ, then the circle tangent to the track there (left or right, flown
  at 80 % or 55 % of the bank limit downwind), flown by the wind-correcting orbit law of
  planners/tracking.py; certified when the entry is clear and the annulus of the circle
  ± ``ORBIT_BAND_M`` is clear of every inflated zone (zones inside the circle are allowed) and
  inside the area. An orbit's remainder is itself: once on a certified orbit the aircraft is
  safe for ever, which a finite look-ahead alone never proves.

When overriding, the guard prefers a certified orbit, else a certified escape manoeuvre, else
the one it is flying, else the one that certified the last command (certified from here a tick
ago). Zone clearances against thousands of zones use a k-d tree of the zone centres (a lower
bound, exact when the nearest zones decide): ~1–8 ms a check near zones or edges, none deep
inside the area far from every zone, and a plan's path check costs ~0.05 ms.

Pure: numpy, scipy and the simulator's kinematics (eq. 24, 28–29), no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from planners.escape import ESCAPE_LOOKAHEAD_S, AreaEscape, edge_clearance, lateral_params
from planners.tracking import orbit_command
from schemas.mission import MissionRequest
from simulator.lateral import G, LateralParams, LateralState, rk4_step

Array = NDArray[np.float64]
FArray = NDArray[np.floating[Any]]

GUARD_STEP_S = 0.1
"""Sample spacing of the look-ahead tracks."""

GUARD_MARGIN_M = 0.5
"""Clearance a look-ahead track must keep: covers the chord between its samples 0.1 s apart
(3.3 m chords cut ≤ 0.07 m into a 20 m disc) and the quadrature error (~0.01 m)."""

GUARD_AREA_MARGIN_M = 0.5
"""Edge clearance a certified escape keeps (the plans keep 1 m: planners/trajectory)."""

SPARE_RATE_M_S = 300.0
"""Most the best candidate's clearance can shrink per second, whatever is flown: in a 0.05 s tick
the roll can move 0.07 rad (eq. 24), which bends a 9 s look-ahead by ≤ 6 m, and the heading
0.025 rad against the candidate's, ≤ 5 m at 200 m; so a check with S m to spare covers
⌊S / (300 m/s · tick)⌋ more ticks (15 m per 0.05 s tick) unchecked."""

GUARD_TURN_RAD = 2 * math.pi / 3
"""How far round a look-ahead turn must stay clear. 4 s (the start check's 55°) is too short for
a zone of 50 m and more: the turn away is clear for 4 s and enters after; 120° was clear in every
case of the property test (zones of 15–150 m, wind ≤ 10 m/s)."""

ORBIT_BANKS = (0.8, 0.55)
"""Orbit escapes: circles flown downwind at these fractions of the bank limit (the rest is the
orbit law's room to correct), left and right."""
ORBIT_BAND_M = 5.0
"""Half-width of the annulus an orbit must find clear: the orbit law holds the radius within
1.9 m in winds up to 12 m/s when entered tangent (tests/test_geofence.py)."""
ORBIT_ENTRY_TAUS = 3.0
"""An orbit is entered by holding its still-air bank for this many roll time constants (the roll
settles to 5 %); the circle is the one tangent to the track where that entry ends."""

BRUTE_ZONES = 64
"""Up to this many zones within reach, clearances are exact (every pair); beyond, a k-d tree."""
KNN = 6
"""Nearest zone centres the k-d tree looks at per point."""
BIG_FACTOR = 2.0
"""Zones wider than this many times the median radius are checked pairwise (a few), the rest
through the k-d tree, so one large zone does not loosen the bound of a field of small ones."""


def guard_lookahead_s(params: LateralParams) -> float:
    """Roll-in τ plus the time of a 120° turn at the bank limit in still air (eq. 24, 28):
    9.3 s for the paper's aircraft."""
    rate = G * math.tan(params.bank_limit_rad) / params.airspeed_m_s
    return params.roll_time_constant_s + GUARD_TURN_RAD / rate


def _cumtrapz(f: Array, dt: float) -> Array:
    """∫₀ᵗ f along each row on a grid of step dt (trapezoid rule), starting at 0."""
    steps = np.cumsum(dt / 2 * (f[:, 1:] + f[:, :-1]), axis=1)
    return np.concatenate([np.zeros((f.shape[0], 1)), steps], axis=1)


class ZoneIndex:
    """Clearance (m, negative inside) of points to a set of inflated discs: exact pairwise for
    few discs, a lower bound through a k-d tree of the centres for many."""

    def __init__(self, x: Array, y: Array, r: Array) -> None:
        self.x, self.y, self.r = x, y, r
        self.n = int(x.size)
        self._tree: cKDTree | None = None
        if self.n > BRUTE_ZONES:
            big = r > BIG_FACTOR * float(np.median(r))
            self._big = np.flatnonzero(big)
            small = np.flatnonzero(~big)
            self._small = small
            self._tree = cKDTree(np.column_stack([x[small], y[small]]))
            self._r_small_max = float(r[small].max())

    def clearance(self, xs: Array, ys: Array, subset: NDArray[np.int64] | None = None) -> Array:
        """Per point (any shape): the least distance to an inflated disc (∞ without discs).
        ``subset`` restricts an exact pairwise computation to those discs (few discs only)."""
        shape = np.shape(xs)
        px, py = np.ravel(xs), np.ravel(ys)
        if self.n == 0:
            return np.full(shape, math.inf)
        if self._tree is None or subset is not None:
            idx = np.arange(self.n) if subset is None else subset
            if idx.size == 0:
                return np.full(shape, math.inf)
            d = np.hypot(px[:, None] - self.x[idx], py[:, None] - self.y[idx]) - self.r[idx]
            return np.asarray(d.min(axis=1)).reshape(shape)
        out = np.full(px.size, math.inf)
        k = min(KNN, self._small.size)
        if k:
            dist, j = self._tree.query(np.column_stack([px, py]), k=k)
            dist, j = dist.reshape(px.size, k), j.reshape(px.size, k)
            near = dist - self.r[self._small[j]]
            # any zone beyond the k nearest centres is at least this far
            out = np.minimum(near.min(axis=1), dist[:, -1] - self._r_small_max)
        if self._big.size:
            b = self._big
            d = np.hypot(px[:, None] - self.x[b], py[:, None] - self.y[b]) - self.r[b]
            out = np.minimum(out, d.min(axis=1))
        return out.reshape(shape)


@dataclass
class Manoeuvre:
    """A certified escape, flown from the state it was certified at: the ``phases`` (roll
    command, duration) in turn, then for ever the orbit law round ``centre``
    (planners/tracking.py)."""

    phases: list[tuple[float, float]]
    centre: tuple[float, float]
    radius_m: float
    """0: no orbit (wings level after the phases; safe only over the phases)."""
    direction: int
    score_m: float
    elapsed_s: float = 0.0

    @property
    def invariant(self) -> bool:
        """Whether it ends on an orbit (safe for ever once certified)."""
        return self.radius_m > 0.0

    def command(self, s: LateralState, params: LateralParams, wind: tuple[float, float]
                ) -> float:
        """The roll command for the next tick (the manoeuvre then advances by ``advance``)."""
        t = self.elapsed_s
        for u, duration in self.phases:
            if t < duration - 1e-9:
                return u
            t -= duration
        if not self.invariant:
            return 0.0
        return orbit_command(s, self.centre, self.radius_m, self.direction, params, wind)

    def advance(self, dt_s: float) -> None:
        self.elapsed_s += dt_s


class Geofence:
    """The viability guard of one mission (its map, vehicle and steady wind)."""

    def __init__(self, request: MissionRequest, lookahead_s: float | None = None) -> None:
        zones = request.map.no_fly_zones
        r_uav = request.vehicle.safety_radius_m
        self._zx = np.array([z.x_m for z in zones], dtype=float)
        self._zy = np.array([z.y_m for z in zones], dtype=float)
        self._zr = np.array([z.radius_m + r_uav for z in zones], dtype=float)
        self.index = ZoneIndex(self._zx, self._zy, self._zr)
        self._params = lateral_params(request)
        self._wx, self._wy = request.wind.components_m_s
        if lookahead_s is None:
            lookahead_s = guard_lookahead_s(self._params)
        self.lookahead_s = lookahead_s
        self._t = GUARD_STEP_S * np.arange(max(1, round(lookahead_s / GUARD_STEP_S)) + 1)
        lim = self._params.bank_limit_rad
        self._escapes = np.array([lim, -lim, 0.0, lim / 2, -lim / 2])
        self.area = AreaEscape(request)
        self._base = self.area.cmds.copy()
        self._probe = AreaEscape(request)
        """Hold times of the escapes and of a given command (its ``cmds`` set per call)."""
        self._credit = 0  # ticks that need no check
        self._backup: Manoeuvre | None = None
        """The escape that certified the last command checked (from where that command led)."""
        self._committed: Manoeuvre | None = None
        """The escape being flown since the guard overrode the commands."""
        self._loitering: Manoeuvre | None = None
        """The loiter being flown (no fresh plan)."""
        self._mission_map = request.map
        wind = math.hypot(self._wx, self._wy)
        v = self._params.airspeed_m_s
        lim = self._params.bank_limit_rad
        radii = [(v + wind) ** 2 / (G * math.tan(f * lim)) for f in ORBIT_BANKS]
        self._orbit_r = np.array([r for r in radii for _d in (1, -1)])
        self._orbit_d = np.array([d for _r in radii for d in (1, -1)])
        self._orbit_u = self._orbit_d * np.arctan(v * v / (G * self._orbit_r))
        n_entry = max(1, math.ceil(ORBIT_ENTRY_TAUS * self._params.roll_time_constant_s
                                   / GUARD_STEP_S))
        self._t_entry = GUARD_STEP_S * np.arange(n_entry + 1)
        # farthest the aircraft gets in the look-ahead, plus the step to come
        ground = self._params.airspeed_m_s + math.hypot(self._wx, self._wy)
        self._ground = ground
        self._reach_m = ground * (lookahead_s + 1.0) + 1.0
        self.checks = 0
        """Ticks on which the guard computed its escapes (the others had room to spare)."""

    # ------------------------------------------------------------------ zones only
    def _near(self, s: LateralState, reach_m: float | None = None) -> NDArray[np.int64]:
        reach = self._reach_m if reach_m is None else reach_m
        gap = np.hypot(self._zx - s.x_m, self._zy - s.y_m) - self._zr
        return np.flatnonzero(gap < reach)

    def tracks(self, s: LateralState, cmds: Array) -> tuple[Array, Array]:
        """Positions (rows: commands; columns: 0, Δ, …, the look-ahead) under each constant roll
        command, all at once: φ(t) = u + (φ₀ − u)e^(−t/τ) exactly (eq. 24), then ψ̇ = g tan φ / v
        and the ground velocity with wind (eq. 28) by the cumulative trapezoid rule."""
        xs, ys, _psi = self._held_tracks(s, cmds, np.full(cmds.size, math.inf), self._t)
        return xs, ys

    def _held_tracks(self, s: LateralState, cmds: FArray, holds: FArray, t: FArray
                     ) -> tuple[Array, Array, Array]:
        """Positions and air headings under each command held for its hold time, then wings
        level (the roll decays from where it got to, eq. 24), on the grid ``t``."""
        n = cmds.size
        xs, ys, psi, _phi = self._tracks_from(np.full(n, s.x_m), np.full(n, s.y_m),
                                              np.full(n, s.psi_rad), np.full(n, s.phi_rad),
                                              cmds, holds, t)
        return xs, ys, psi

    def _tracks_from(self, x0: FArray, y0: FArray, psi0: FArray, phi0: FArray, cmds: FArray,
                     holds: FArray, t: FArray) -> tuple[Array, Array, Array, Array]:
        """Rows: one start state and command each (``cmds`` held for ``holds``, then wings
        level); columns: the grid ``t``. φ closed form (eq. 24), ψ and x, y by the cumulative
        trapezoid rule with the wind (eq. 28)."""
        p = self._params
        lim, tau = p.bank_limit_rad, p.roll_time_constant_s
        u = np.clip(cmds, -lim, lim)[:, None]
        h = np.minimum(holds, t[-1])[:, None]
        f0 = phi0[:, None]
        tt = t[None, :]
        phi_held = u + (f0 - u) * np.exp(-tt / tau)
        phi_h = u + (f0 - u) * np.exp(-h / tau)
        phi = np.where(tt <= h, phi_held, phi_h * np.exp(-(tt - h) / tau))
        dt = float(t[1] - t[0]) if t.size > 1 else GUARD_STEP_S
        psi = psi0[:, None] + _cumtrapz(G * np.tan(phi) / p.airspeed_m_s, dt)
        xs = x0[:, None] + _cumtrapz(p.airspeed_m_s * np.cos(psi) + self._wx, dt)
        ys = y0[:, None] + _cumtrapz(p.airspeed_m_s * np.sin(psi) + self._wy, dt)
        return xs, ys, psi, phi

    def clearances(self, s: LateralState, cmds: Array, zones: NDArray[np.int64]) -> Array:
        """Least clearance (m, negative = inside r_area + r_uav) to ``zones`` over the
        look-ahead under each constant roll command, the state ``s`` itself included."""
        xs, ys = self.tracks(s, cmds)
        subset = zones if zones.size <= BRUTE_ZONES else None
        return np.asarray(self.index.clearance(xs, ys, subset).min(axis=1))

    def viable(self, s: LateralState, zones: NDArray[np.int64], first: float | None = None
               ) -> bool:
        """Whether some constant command (the escapes, and ``first``) keeps ``s`` clear."""
        cmds = self._escapes if first is None else np.append(self._escapes, first)
        return float(self.clearances(s, cmds, zones).max()) - GUARD_MARGIN_M >= 0.0

    def has_way_out(self, s: LateralState) -> bool:
        """Whether some constant command keeps ``s`` clear of every zone (or none is near)."""
        zones = self._near(s)
        return zones.size == 0 or self.viable(s, zones)

    def best_escape(self, s: LateralState, zones: NDArray[np.int64]) -> tuple[float, float]:
        """(φ_cmd, clearance) of the constant command with the largest clearance from ``s``."""
        c = self.clearances(s, self._escapes, zones)
        best = int(np.argmax(c))
        return float(self._escapes[best]), float(c[best])

    def escape(self, s: LateralState) -> float | None:
        """The best escape's φ_cmd from ``s`` against every zone, or None on a map without."""
        zones = np.arange(self._zx.size)
        return None if zones.size == 0 else self.best_escape(s, zones)[0]

    # ------------------------------------------------------------------ zones and area
    def escapes(self, s: LateralState, first: float | None = None) -> list[Manoeuvre]:
        """The escape manoeuvres from ``s``, best first: those of ``planners.escape.escapes``
        (a constant command held until the track points into the area, held throughout where
        it already does or deep inside, then wings level), each judged like there over its
        window (its turn and ``ESCAPE_LOOKAHEAD_S`` beyond; a whole circle if it never points
        inward) against the zones, beyond ``GUARD_MARGIN_M`` and over at least
        ``guard_lookahead_s``, and the edges, beyond ``GUARD_AREA_MARGIN_M``. ``first`` joins
        the constant commands."""
        deep = self.area.deep(s)
        cmds = self._base if first is None else np.append(self._base, first)
        if deep:
            holds = np.full(cmds.size, math.inf)
            windows = np.full(cmds.size, self.lookahead_s)
        else:
            self._probe.cmds = cmds
            h = self._probe.hold_times(s)
            holds = np.where(h <= 0.0, math.inf, h)
            windows = np.where(h <= 0.0, max(self.lookahead_s, ESCAPE_LOOKAHEAD_S),
                               np.where(np.isfinite(h),
                                        np.maximum(self.lookahead_s, h + ESCAPE_LOOKAHEAD_S),
                                        float(self.area.t[-1])))
        end = float(windows.max())
        t = GUARD_STEP_S * np.arange(max(1, math.ceil(end / GUARD_STEP_S - 1e-9)) + 1)
        xs, ys, _psi = self._held_tracks(s, cmds, holds, t)
        inside = t[None, :] <= windows[:, None] + 1e-9
        score = np.where(inside, self._clearance(xs, ys), math.inf).min(axis=1)
        out = [Manoeuvre([(float(cmds[i]), float(holds[i]))], (0.0, 0.0), 0.0, 0,
                         float(score[i])) for i in range(cmds.size)]
        return sorted(out, key=lambda m: -m.score_m)

    def _clearance(self, xs: Array, ys: Array) -> Array:
        """Per point: the least of the zone clearance beyond ``GUARD_MARGIN_M`` and the edge
        clearance beyond ``GUARD_AREA_MARGIN_M`` (m)."""
        edge = edge_clearance(xs, ys, self.area.request) - GUARD_AREA_MARGIN_M
        if self._zx.size == 0:
            return np.asarray(edge)
        zone = self.index.clearance(xs, ys) - GUARD_MARGIN_M
        return np.asarray(np.minimum(zone, edge))

    def orbits(self, s: LateralState) -> list[Manoeuvre]:
        """The orbit escapes from ``s`` (see ``_orbits``), in the order of ``ORBIT_BANKS`` ×
        (left, right)."""
        return self._orbits(np.array([s.x_m]), np.array([s.y_m]), np.array([s.psi_rad]),
                            np.array([s.phi_rad]))[1][0]

    def _orbits(self, x0: Array, y0: Array, psi0: Array, phi0: Array
                ) -> tuple[Array, list[list[Manoeuvre]]]:
        """For each start state and each (bank fraction, side): its bank held for
        ``ORBIT_ENTRY_TAUS`` τ, then the circle tangent to the track there, flown by the orbit
        law. Score (m): the least of the entry's clearances and the annulus' (the circle ±
        ``ORBIT_BAND_M`` against every inflated zone, and inside the area), beyond the margins.
        Once on it, an orbit is safe for ever: its remainder is itself."""
        m, k = x0.size, self._orbit_u.size
        rep = np.repeat
        u, d, r = (np.tile(self._orbit_u, m), np.tile(self._orbit_d, m),
                   np.tile(self._orbit_r, m))
        xs, ys, psi, _phi = self._tracks_from(rep(x0, k), rep(y0, k), rep(psi0, k),
                                              rep(phi0, k), u, np.full(u.size, math.inf),
                                              self._t_entry)
        v = self._params.airspeed_m_s
        ex, ey, pe = xs[:, -1], ys[:, -1], psi[:, -1]
        chi = np.arctan2(v * np.sin(pe) + self._wy, v * np.cos(pe) + self._wx)
        cx, cy = ex - d * r * np.sin(chi), ey + d * r * np.cos(chi)
        b = self._mission_map.bounds
        ring_edge = np.minimum(np.minimum(cx - b.x_min_m, b.x_max_m - cx),
                               np.minimum(cy - b.y_min_m, b.y_max_m - cy)) - r - ORBIT_BAND_M
        score = np.minimum(self._clearance(xs, ys).min(axis=1),
                           ring_edge - GUARD_AREA_MARGIN_M)
        if self._zx.size:
            ring = np.abs(np.hypot(cx[:, None] - self._zx, cy[:, None] - self._zy)
                          - r[:, None]) - self._zr - ORBIT_BAND_M
            score = np.minimum(score, ring.min(axis=1) - GUARD_MARGIN_M)
        entry = float(self._t_entry[-1])
        score = score.reshape(m, k)
        out = [[Manoeuvre([(float(u[i * k + j]), entry)],
                          (float(cx[i * k + j]), float(cy[i * k + j])), float(r[i * k + j]),
                          int(d[i * k + j]), float(score[i, j])) for j in range(k)]
               for i in range(m)]
        return score, out

    def certificate(self, s: LateralState, first: float | None = None,
                    invariant: bool = False) -> Manoeuvre:
        """An escape from ``s`` (certified when its score ≥ 0): with ``invariant`` the best
        certified orbit when there is one; else the best escape manoeuvre."""
        if invariant:
            best = max(self.orbits(s), key=lambda m: m.score_m)
            if best.score_m >= 0.0:
                return best
        return self.escapes(s, first)[0]

    def spare(self, s: LateralState, first: float | None = None) -> float:
        """The best escape's clearance beyond the margins (m; negative: no escape)."""
        return self.certificate(s, first).score_m

    def path_clearance(self, s: LateralState, xs: Array, ys: Array) -> float:
        """How far a plan's path ahead (its nodes from the one in force on, where the planner
        checked it) stays clear of the inflated zones and inside the area, less how far the
        aircraft is off the path's first segment (m; negative: the plan, flown from here, may
        enter a zone or leave the area)."""
        if xs.size == 0:
            return -math.inf
        off = math.hypot(s.x_m - float(xs[0]), s.y_m - float(ys[0]))
        if xs.size > 1:  # from the segment of the node in force, which the aircraft flies along
            dx, dy = float(xs[1] - xs[0]), float(ys[1] - ys[0])
            L2 = dx * dx + dy * dy
            u = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((s.x_m - float(xs[0])) * dx
                                                        + (s.y_m - float(ys[0])) * dy) / L2))
            off = math.hypot(s.x_m - float(xs[0]) - u * dx, s.y_m - float(ys[0]) - u * dy)
        edge = float(edge_clearance(xs, ys, self.area.request).min())
        zone = float(self.index.clearance(xs, ys).min()) if self._zx.size else math.inf
        return min(edge, zone) - off

    def command(self, s: LateralState, cmd: float | None, tick_s: float,
                path: tuple[Array, Array] | None = None, trusted: bool = False
                ) -> tuple[float, bool]:
        """The roll command to fly for the next tick and whether the guard overrode ``cmd``.

        * A fresh plan (``cmd`` and its ``path`` ahead): flown while its path from here stays
          clear of every zone and inside the area (``path_clearance`` ≥ 0: what the planner
          checked, from where the aircraft is).
        * No plan (``cmd`` None): the loiter, a certified orbit (``loiter``) kept for ever;
          until one is certified, the best escape manoeuvre.
        * Any other command (and a plan whose path does not stay clear): flown when an escape
          is certified from where it leads (viability). Otherwise the guard flies an escape,
          kept until ``cmd`` is safe again: a certified orbit from here (safe for ever), else a
          certified escape manoeuvre, else the one it is flying, else the one that certified
          the last command (certified from here a tick ago: safe over what is left of its
          window); with nothing certified, ``trusted`` commands are flown as they are."""
        params, wind = self._params, (self._wx, self._wy)
        if cmd is None:
            return self._loiter_command(s, tick_s), False
        self._loitering = None
        if path is not None and self.path_clearance(s, *path) >= 0.0:
            self._backup = self._committed = None
            self._credit = 0
            return cmd, False
        if self._credit > 0:  # the last check had room to spare for this tick too
            self._credit -= 1
            self._backup = None
            return cmd, False
        if self.area.deep(s) and self._near(s).size == 0:
            self._backup = self._committed = None
            return cmd, False
        self.checks += 1
        nxt = rk4_step(s, cmd, tick_s, params, self._wx, self._wy)
        cert = self.certificate(nxt, cmd)
        if cert.score_m >= 0.0:
            self._backup, self._committed = cert, None
            if math.isfinite(cert.score_m):
                self._credit = int(cert.score_m // (SPARE_RATE_M_S * tick_s))
            return cmd, False
        keep = self._committed
        if keep is not None and keep.invariant and keep.score_m >= 0.0:
            fresh = keep  # on a certified orbit: nothing fresh can beat for ever
        else:
            fresh = self.certificate(s, invariant=True)
        if fresh.score_m >= 0.0:
            self._committed = fresh
        elif self._committed is None and self._backup is not None:
            self._committed = self._backup
        self._backup = None
        if self._committed is None:
            if trusted:
                return cmd, False  # nothing certifies a way out here: the checked plan does
            self._committed = fresh  # the best there is
        m = self._committed
        out = m.command(s, params, wind)
        m.advance(tick_s)
        return out, True

    def _loiter_command(self, s: LateralState, tick_s: float) -> float:
        """The loiter's command: its certified orbit, chosen on entry (in coverage where one
        is); until one is certified, the best escape manoeuvre."""
        m = self._loitering
        if m is None or not (m.invariant and m.score_m >= 0.0):
            orbit = self.loiter(s)
            if orbit.score_m >= 0.0:
                m = self._loitering = orbit
            elif m is None:
                m = self._loitering = self.certificate(s)
        out = m.command(s, self._params, (self._wx, self._wy))
        m.advance(tick_s)
        return out

    def loiter(self, s: LateralState) -> Manoeuvre:
        """The orbit to loiter on from ``s`` (no fresh plan): among the certified orbits the
        one with the largest share of its circle in coverage, then the largest score; the
        best-scoring one when none is certified."""
        orbits = self.orbits(s)
        stations = self._mission_map.base_stations
        ang = np.linspace(0.0, 2 * math.pi, 36, endpoint=False)

        def covered(m: Manoeuvre) -> float:
            if not stations:
                return 0.0
            px = m.centre[0] + m.radius_m * np.cos(ang)
            py = m.centre[1] + m.radius_m * np.sin(ang)
            inside = np.zeros(ang.size, dtype=bool)
            for st in stations:
                inside |= np.hypot(px - st.x_m, py - st.y_m) <= st.coverage_radius_m
            return float(inside.mean())

        ok = [m for m in orbits if m.score_m >= 0.0]
        if not ok:
            return max(orbits, key=lambda m: m.score_m)
        return max(ok, key=lambda m: (covered(m), m.score_m))
