"""Defined commands when the solver's answer cannot be used.

Order of preference: the shifted previous solution (its remaining commands, re-checked from
the measured state, see ``MissionPlanner._fallback``); beyond its end, or without one, the best
escape manoeuvre (planners/escape.py, ``escapes``): a constant roll command (bank-limit left or
right, half of it, wings level) held until the ground track points into the area, then wings
level. Each is judged over its turn and 4 s beyond (at least the horizon); the best keeps out of
every inflated zone (eq. 50) the longest, then inside the area (eq. 49) the longest, then keeps
the largest clearance from both. The zones rank first: ranking the area's edge first once sent
a paper-preset flight 0.34 m into a zone, and ranking by the earlier of the two violations
let a chain of safe turns drift 56 m into a zone that every candidate reached within 15 s.
"""

from __future__ import annotations

import math

import numpy as np

from planners.escape import edge_clearance, escapes, lateral_params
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


def escape_manoeuvre(state: LateralState, request: MissionRequest, dt: float, n: int
                     ) -> Array:
    """Commands on the dt grid (n intervals) of the best escape manoeuvre from ``state``
    (planners/escape.py, ``escapes``, judged over at least the n intervals): out of every
    inflated zone the longest, then inside the area the longest, then the largest clearance
    from both (ties: the turn away from the nearest zone)."""
    away = away_turn_sign(state, request)
    lim = math.radians(request.vehicle.bank_limit_deg)
    best = max(escapes(state, request, dt, n, min_window_s=n * dt),
               key=lambda e: (*e.rank(), float(e.cmds[0] * away > 0)
                              if abs(e.cmds[0]) >= lim - 1e-9 else 0.0))
    return best.cmds


def safe_turn(state: LateralState, request: MissionRequest, n: int, dt: float,
              cmd: float | None = None) -> tuple[Array, Array]:
    """States and commands of n intervals: ``cmd`` held, or by default the best escape
    manoeuvre (see the module)."""
    params = lateral_params(request)
    cmds = np.full(n, cmd) if cmd is not None else escape_manoeuvre(state, request, dt, n)
    wx, wy = request.wind.components_m_s
    states = [state]
    sub = max(1, math.ceil(dt / 0.05))
    for c in cmds:
        s = states[-1]
        for _ in range(sub):
            s = rk4_step(s, float(c), dt / sub, params, wx, wy)
        states.append(s)
    arr = np.array([[s.x_m, s.y_m, s.psi_rad, s.phi_rad] for s in states])
    return arr, cmds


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


def inside_area(points: Array, request: MissionRequest, margin_m: float = 0.0) -> bool:
    """True when every point keeps ``margin_m`` inside the area (eq. 49)."""
    return bool(edge_clearance(points[:, 0], points[:, 1], request).min() >= margin_m)


def zones_clear(states: Array, request: MissionRequest, tol_m: float = 0.05) -> bool:
    """True when every node keeps r_area + r_uav − tol from every zone (eq. 50)."""
    r_uav = request.vehicle.safety_radius_m
    for z in request.map.no_fly_zones:
        d = np.hypot(states[:, 0] - z.x_m, states[:, 1] - z.y_m)
        if np.any(d < z.radius_m + r_uav - tol_m):
            return False
    return True
