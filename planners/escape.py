"""Is a start pose flyable? The extreme turns from it, checked against the no-fly zones (eq. 50).

Kept out of ``planners.trajectory`` so that the planner service can check submissions without
importing CasADi (pure: numpy and the simulator's kinematics only).
"""

from __future__ import annotations

import math

import numpy as np

from schemas.mission import MissionRequest
from simulator.lateral import LateralParams, LateralState, rk4_step

ESCAPE_LOOKAHEAD_S = 4.0
"""A start pose is flyable when some constant roll command keeps it out of every inflated zone
for this long (about the time to roll in and turn 45°): the extreme turns bound what the
aircraft can reach that soon, so when all of them enter a zone no command avoids it."""


def start_escape_clearance(request: MissionRequest) -> float:
    """Largest clearance (m, negative = inside r_area + r_uav) to the no-fly zones over
    ``ESCAPE_LOOKAHEAD_S`` from the start pose, over the constant roll commands ±φ_max, ±φ_max/2
    and 0 (eq. 24, 28 with the mission's wind)."""
    veh = request.vehicle
    lim = math.radians(veh.bank_limit_deg)
    params = LateralParams(veh.airspeed_m_s, veh.roll_time_constant_s, lim)
    wx, wy = request.wind.components_m_s
    r_uav = veh.safety_radius_m
    st = request.start
    zones = request.map.no_fly_zones
    if not zones:
        return math.inf
    zx = np.array([z.x_m for z in zones])
    zy = np.array([z.y_m for z in zones])
    zr = np.array([z.radius_m + r_uav for z in zones])
    best = -math.inf
    for cmd in (lim, -lim, lim / 2, -lim / 2, 0.0):
        s = LateralState(st.x_m, st.y_m, math.radians(st.heading_deg))
        pts = []
        for _ in range(round(ESCAPE_LOOKAHEAD_S / 0.05)):
            s = rk4_step(s, cmd, 0.05, params, wx, wy)
            pts.append((s.x_m, s.y_m))
        p = np.array(pts)
        d = np.hypot(p[:, :1] - zx[None, :], p[:, 1:] - zy[None, :]) - zr[None, :]
        best = max(best, float(d.min()))
    return best


def check_start_escape(request: MissionRequest) -> str | None:
    """None when the start pose can avoid every zone, else the reason (naming ``start``)."""
    c = start_escape_clearance(request)
    if c >= 0.0:
        return None
    return (f"start: every turn from the start pose enters a no-fly zone within "
            f"{ESCAPE_LOOKAHEAD_S:g} s (best clearance {c:.1f} m); move the start or change "
            f"its heading")
