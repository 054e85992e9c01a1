"""Is a start pose flyable? The extreme turns from it, checked against the no-fly zones (eq. 50).

Also the constant-command tracks and zone clearances the planner's fallback uses. Kept out of
``planners.trajectory`` so that the planner service can check submissions without importing
CasADi (pure: numpy and the simulator's kinematics only).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from schemas.mission import MissionRequest
from simulator.lateral import LateralParams, LateralState, rk4_step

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


def zone_clearance(xs: Array, ys: Array, request: MissionRequest) -> float:
    """Least distance (m) of the points to any zone inflated by r_uav (∞ without zones)."""
    zones = request.map.no_fly_zones
    if not zones:
        return math.inf
    r_uav = request.vehicle.safety_radius_m
    zx = np.array([z.x_m for z in zones])
    zy = np.array([z.y_m for z in zones])
    zr = np.array([z.radius_m + r_uav for z in zones])
    return float((np.hypot(xs[:, None] - zx[None, :], ys[:, None] - zy[None, :])
                  - zr[None, :]).min())


def start_escape_clearance(request: MissionRequest) -> float:
    """Largest clearance (m, negative = inside r_area + r_uav) to the no-fly zones over
    ``ESCAPE_LOOKAHEAD_S`` from the start pose, over the constant roll commands ±φ_max, ±φ_max/2
    and 0 (eq. 24, 28 with the mission's wind)."""
    if not request.map.no_fly_zones:
        return math.inf
    lim = math.radians(request.vehicle.bank_limit_deg)
    st = request.start
    start = LateralState(st.x_m, st.y_m, math.radians(st.heading_deg))
    best = -math.inf
    for cmd in (lim, -lim, lim / 2, -lim / 2, 0.0):
        xs, ys = constant_command_track(start, cmd, ESCAPE_LOOKAHEAD_S, 0.05, request)
        best = max(best, zone_clearance(xs[1:], ys[1:], request))
    return best


def check_start_escape(request: MissionRequest) -> str | None:
    """None when the start pose can avoid every zone, else the reason (naming ``start``)."""
    c = start_escape_clearance(request)
    if c >= 0.0:
        return None
    return (f"start: every turn from the start pose enters a no-fly zone within "
            f"{ESCAPE_LOOKAHEAD_S:g} s (best clearance {c:.1f} m); move the start or change "
            f"its heading")
