"""Defined commands when the solver's answer cannot be used (issue 4 §3).

Order of preference: the shifted previous solution (its remaining commands, re-checked from
the measured state, see ``MissionPlanner._fallback``); beyond its end, or without one, the best
of three constant commands (bank-limit left, bank-limit right, wings level), each simulated for
``LOOKAHEAD_S``: one that stays out of every inflated zone if any does (else the deepest
clearance), and among those the one whose closest approach to a zone or to the area's edge is
largest (ties: the turn away from the nearest zone). Zones rank first: a paper-preset flight
outside the area had chosen, for its edge clearance, a turn that entered a zone by 0.34 m.
"""

from __future__ import annotations

import math

import numpy as np

from planners.escape import constant_command_track, lateral_params, zone_clearance
from planners.trajectory.base import Array
from schemas.mission import MissionRequest
from simulator.lateral import LateralState, rk4_step


def away_turn_sign(state: LateralState, request: MissionRequest) -> float:
    """+1 (left, ψ increasing) or −1: the turn that does not close on the nearest zone."""
    zones = request.map.no_fly_zones
    if not zones:
        return 1.0
    z = min(zones, key=lambda z: math.hypot(z.x_m - state.x_m, z.y_m - state.y_m) - z.radius_m)
    c, s = math.cos(state.psi_rad), math.sin(state.psi_rad)
    cross = c * (z.y_m - state.y_m) - s * (z.x_m - state.x_m)
    return -1.0 if cross > 0 else 1.0


LOOKAHEAD_S = 15.0


def _clearance(xs: Array, ys: Array, request: MissionRequest) -> tuple[float, float]:
    """(zone score, overall clearance): the zone clearance capped at 0, so that staying out of
    the zones (eq. 50) ranks first and the area's edge (eq. 49) only among the zone-clear."""
    b = request.map.bounds
    edge = np.minimum.reduce([xs - b.x_min_m, b.x_max_m - xs, ys - b.y_min_m, b.y_max_m - ys])
    zone = zone_clearance(xs, ys, request)
    return min(zone, 0.0), min(float(edge.min()), zone)


def best_constant_command(state: LateralState, request: MissionRequest) -> float:
    """The constant roll command that keeps the most clearance over the lookahead: out of the
    zones first, then away from the area's edge."""
    away = away_turn_sign(state, request) * math.radians(request.vehicle.bank_limit_deg)
    best_cmd, best = away, (-math.inf, -math.inf)
    for cmd in (away, -away, 0.0):
        xs, ys = constant_command_track(state, cmd, LOOKAHEAD_S, 0.125, request)
        zone, overall = _clearance(xs, ys, request)
        if zone > best[0] + 1e-6 or (abs(zone - best[0]) <= 1e-6 and overall > best[1] + 1e-6):
            best_cmd, best = cmd, (zone, overall)
    return best_cmd


def safe_turn(state: LateralState, request: MissionRequest, n: int, dt: float,
              cmd: float | None = None) -> tuple[Array, Array]:
    """States and commands of ``cmd`` held (default: the best constant command, see the
    module), n intervals."""
    params = lateral_params(request)
    if cmd is None:
        cmd = best_constant_command(state, request)
    wx, wy = request.wind.components_m_s
    states = [state]
    sub = max(1, math.ceil(dt / 0.05))
    for _ in range(n):
        s = states[-1]
        for _ in range(sub):
            s = rk4_step(s, cmd, dt / sub, params, wx, wy)
        states.append(s)
    arr = np.array([[s.x_m, s.y_m, s.psi_rad, s.phi_rad] for s in states])
    return arr, np.full(n, cmd)


def rollout(state: LateralState, roll_cmd: Array, dt: float, request: MissionRequest,
            fine: list[tuple[float, float]] | None = None) -> Array:
    """Node states [x, y, ψ, φ] of the commands flown by the simulator's RK4 (eq. 24, 28);
    ``fine`` collects the positions at every sub-step (≤ 0.05 s)."""
    params = lateral_params(request)
    wx, wy = request.wind.components_m_s
    sub = max(1, math.ceil(dt / 0.05 - 1e-9))
    s = state
    out = [[s.x_m, s.y_m, s.psi_rad, s.phi_rad]]
    for c in roll_cmd:
        for _ in range(sub):
            s = rk4_step(s, float(c), dt / sub, params, wx, wy)
            if fine is not None:
                fine.append((s.x_m, s.y_m))
        out.append([s.x_m, s.y_m, s.psi_rad, s.phi_rad])
    return np.array(out)


def zones_clear(states: Array, request: MissionRequest, tol_m: float = 0.05) -> bool:
    """True when every node keeps r_area + r_uav − tol from every zone (eq. 50)."""
    r_uav = request.vehicle.safety_radius_m
    for z in request.map.no_fly_zones:
        d = np.hypot(states[:, 0] - z.x_m, states[:, 1] - z.y_m)
        if np.any(d < z.radius_m + r_uav - tol_m):
            return False
    return True
