"""The flying vehicle's last line of defence: always keep a way out of every no-fly zone (eq. 50).

Plans keep r_uav clear of every zone, but a vehicle flies them late (a plan solved from telemetry
that is 0.1–0.5 s old when planners are overloaded), after a fallback, or in a loiter that was
chosen without a plan. So each tick the vehicle asks one question of the command it was given:
after one more tick of it, would some constant roll command still keep the aircraft out of every
zone inflated by r_uav until it has turned 120° away (``guard_lookahead_s``)? If yes, the
command stands (a safe plan is flown untouched); if no, the aircraft flies now the constant
command whose track keeps the largest clearance. A viability guard: it acts at the last moment.

Pure: numpy and the simulator's kinematics (eq. 24, 28–29), no clock, no I/O.
"""

from __future__ import annotations

import math

import numpy as np

from planners.escape import lateral_params
from schemas.mission import MissionRequest
from simulator.lateral import G, LateralParams, LateralState, rk4_step

GUARD_STEP_S = 0.1
"""Sample spacing of the look-ahead tracks."""

GUARD_MARGIN_M = 0.5
"""Clearance a look-ahead track must keep: covers the chord between its samples 0.1 s apart
(3.3 m chords cut ≤ 0.07 m into a 20 m disc) and the quadrature error (~0.01 m)."""


SPARE_RATE_M_S = 300.0
"""Most the best candidate's clearance can shrink per second, whatever is flown: in a 0.05 s tick
the roll can move 0.07 rad (eq. 24), which bends a 9 s look-ahead by ≤ 6 m, and the heading
0.025 rad against the candidate's, ≤ 5 m at 200 m; so a check with S m to spare covers
⌊S / (300 m/s · tick)⌋ more ticks (15 m per 0.05 s tick) unchecked."""

GUARD_TURN_RAD = 2 * math.pi / 3
"""How far round a look-ahead turn must stay clear. 4 s (the start check's 55°) is too short for
a zone of 50 m and more: the turn away is clear for 4 s and enters after; 120° was clear in every
case of the property test (zones of 15–150 m, wind ≤ 10 m/s)."""


def guard_lookahead_s(params: LateralParams) -> float:
    """Roll-in τ plus the time of a 120° turn at the bank limit in still air (eq. 24, 28):
    9.3 s for the paper's aircraft."""
    rate = G * math.tan(params.bank_limit_rad) / params.airspeed_m_s
    return params.roll_time_constant_s + GUARD_TURN_RAD / rate


def _cumtrapz(f: np.ndarray) -> np.ndarray:
    """∫₀ᵗ f along each row on the 0.1 s grid (trapezoid rule), starting at 0."""
    steps = np.cumsum(GUARD_STEP_S / 2 * (f[:, 1:] + f[:, :-1]), axis=1)
    return np.concatenate([np.zeros((f.shape[0], 1)), steps], axis=1)


class Geofence:
    """The viability guard of one mission (its map, vehicle and steady wind)."""

    def __init__(self, request: MissionRequest, lookahead_s: float | None = None) -> None:
        zones = request.map.no_fly_zones
        r_uav = request.vehicle.safety_radius_m
        self._zx = np.array([z.x_m for z in zones], dtype=float)
        self._zy = np.array([z.y_m for z in zones], dtype=float)
        self._zr = np.array([z.radius_m + r_uav for z in zones], dtype=float)
        self._params = lateral_params(request)
        self._wx, self._wy = request.wind.components_m_s
        if lookahead_s is None:
            lookahead_s = guard_lookahead_s(self._params)
        self.lookahead_s = lookahead_s
        self._t = GUARD_STEP_S * np.arange(max(1, round(lookahead_s / GUARD_STEP_S)) + 1)
        lim = self._params.bank_limit_rad
        self._escapes = np.array([lim, -lim, 0.0, lim / 2, -lim / 2])
        self._credit = 0  # ticks that need no check
        # farthest the aircraft gets in the look-ahead, plus the step to come
        ground = self._params.airspeed_m_s + math.hypot(self._wx, self._wy)
        self._reach_m = ground * (lookahead_s + 1.0) + 1.0

    def _near(self, s: LateralState) -> np.ndarray:
        gap = np.hypot(self._zx - s.x_m, self._zy - s.y_m) - self._zr
        return np.flatnonzero(gap < self._reach_m)

    def tracks(self, s: LateralState, cmds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rows: commands; columns: 0, Δ, …, the look-ahead) under each constant roll
        command, all at once: φ(t) = u + (φ₀ − u)e^(−t/τ) exactly (eq. 24), then ψ̇ = g tan φ / v
        and the ground velocity with wind (eq. 28) by the cumulative trapezoid rule."""
        p = self._params
        lim = p.bank_limit_rad
        u = np.clip(cmds, -lim, lim)[:, None]
        t = self._t[None, :]
        phi = u + (s.phi_rad - u) * np.exp(-t / p.roll_time_constant_s)
        rate = G * np.tan(phi) / p.airspeed_m_s
        psi = s.psi_rad + _cumtrapz(rate)
        xs = s.x_m + _cumtrapz(p.airspeed_m_s * np.cos(psi) + self._wx)
        ys = s.y_m + _cumtrapz(p.airspeed_m_s * np.sin(psi) + self._wy)
        return xs, ys

    def clearances(self, s: LateralState, cmds: np.ndarray, zones: np.ndarray) -> np.ndarray:
        """Least clearance (m, negative = inside r_area + r_uav) to ``zones`` over the
        look-ahead under each constant roll command, the state ``s`` itself included."""
        xs, ys = self.tracks(s, cmds)
        zx, zy, zr = self._zx[zones], self._zy[zones], self._zr[zones]
        d = np.hypot(xs[:, :, None] - zx, ys[:, :, None] - zy) - zr
        return np.asarray(d.min(axis=(1, 2)))

    def viable(self, s: LateralState, zones: np.ndarray, first: float | None = None) -> bool:
        """Whether some constant command (the escapes, and ``first``) keeps ``s`` clear."""
        return self._spare(s, zones, first) >= 0.0

    def _spare(self, s: LateralState, zones: np.ndarray, first: float | None) -> float:
        """The best candidate's clearance beyond the margin (m; negative: no way out)."""
        cmds = self._escapes if first is None else np.append(self._escapes, first)
        return float(self.clearances(s, cmds, zones).max()) - GUARD_MARGIN_M

    def has_way_out(self, s: LateralState) -> bool:
        """Whether some constant command keeps ``s`` clear of every zone (or none is near)."""
        zones = self._near(s)
        return zones.size == 0 or self.viable(s, zones)

    def best_escape(self, s: LateralState, zones: np.ndarray) -> tuple[float, float]:
        """(φ_cmd, clearance) of the constant command with the largest clearance from ``s``."""
        c = self.clearances(s, self._escapes, zones)
        best = int(np.argmax(c))
        return float(self._escapes[best]), float(c[best])

    def escape(self, s: LateralState) -> float | None:
        """The best escape's φ_cmd from ``s`` against every zone, or None on a map without."""
        zones = np.arange(self._zx.size)
        return None if zones.size == 0 else self.best_escape(s, zones)[0]

    def command(self, s: LateralState, cmd: float, tick_s: float) -> tuple[float, bool]:
        """The roll command to fly for the next tick and whether the guard overrode ``cmd``."""
        if self._credit > 0:  # the last check had room to spare for this tick too
            self._credit -= 1
            return cmd, False
        zones = self._near(s)
        if zones.size == 0:
            return cmd, False
        nxt = rk4_step(s, cmd, tick_s, self._params, self._wx, self._wy)
        spare = self._spare(nxt, zones, cmd)
        if spare >= 0.0:
            self._credit = int(spare // (SPARE_RATE_M_S * tick_s))
            return cmd, False
        escape, _ = self.best_escape(s, zones)
        return escape, True
