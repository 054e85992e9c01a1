"""Lateral guidance of the vehicle between replans, and the orbit law of its loiter.

The planner publishes a horizon of nodes (t, x, y, ψ, φ, φ_cmd) at step T_s. The vehicle applies
the planned φ_cmd of the node in force (zero-order hold, as the NLP assumes between nodes,
eq. 51) plus a small heading correction K_ψ·(ψ_plan − ψ) that absorbs the difference between
the planning model and the flown aircraft. φ_cmd is saturated at the bank limit (eq. 48).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from schemas.messages import HorizonState
from schemas.mission import MissionMap, VehicleSpec
from simulator.lateral import G, LateralParams, LateralState, wrap_pi

HEADING_GAIN = 0.6
"""K_ψ: rad of roll command per rad of heading error (small: the plan does the steering)."""


def node_at(horizon: Sequence[HorizonState], t_s: float) -> HorizonState | None:
    """The node in force at mission time ``t_s``; None past the end of the horizon."""
    if not horizon or t_s < horizon[0].t_s - 1e-9:
        return horizon[0] if horizon else None
    lo, hi = 0, len(horizon) - 1
    if t_s > horizon[-1].t_s + 1e-9:
        return None
    while lo < hi:  # last node with node.t_s <= t_s
        mid = (lo + hi + 1) // 2
        if horizon[mid].t_s <= t_s + 1e-9:
            lo = mid
        else:
            hi = mid - 1
    return horizon[lo]


def roll_command(
    horizon: Sequence[HorizonState], t_s: float, state: LateralState, vehicle: VehicleSpec
) -> float | None:
    """φ_cmd (rad) to fly now, or None when the horizon has run out."""
    node = node_at(horizon, t_s)
    if node is None:
        return None
    heading_error = wrap_pi(math.radians(node.heading_deg) - state.psi_rad)
    cmd = math.radians(node.roll_cmd_deg) + HEADING_GAIN * heading_error
    limit = math.radians(vehicle.bank_limit_deg)
    return max(-limit, min(limit, cmd))


def coverage(mission_map: MissionMap, x_m: float, y_m: float) -> tuple[bool, str | None]:
    """(connected, serving station): the nearest station whose coverage disc holds the point."""
    best: tuple[float, str] | None = None
    for s in mission_map.base_stations:
        d = math.hypot(x_m - s.x_m, y_m - s.y_m)
        if d <= s.coverage_radius_m and (best is None or d < best[0]):
            best = (d, s.id)
    return (best is not None, None if best is None else best[1])



ORBIT_RADIAL_GAIN = 1.0
"""Orbit law: the desired course turns towards the circle by atan(k_r (ρ − R) / R)."""
ORBIT_COURSE_GAIN = 1.0
"""Orbit law: course-rate feedback per rad of course error (1/s)."""


def orbit_command(state: LateralState, centre: tuple[float, float], radius_m: float,
                  direction: int, params: LateralParams, wind: tuple[float, float]) -> float:
    """φ_cmd (rad) that holds the ground track on a circle round a fixed ground point in steady
    wind (+1: counter-clockwise, a left turn; −1: clockwise): the course along the tangent,
    turned towards the circle by atan(k_r (ρ − R)/R); the course rate of the circle,
    ±v_g/R, plus k_χ times the course error; then the air heading rate that gives that course
    rate with the wind, ψ̇ = χ̇ |v_g|² / (v (v_g · ψ̂)) (eq. 28), and φ = atan(v ψ̇ / g)
    (eq. 24), saturated at the bank limit. Entered tangent to the circle, it holds the radius
    within 1.9 m in winds up to 12 m/s at a radius flown at 80 % of the bank limit downwind
    (tests/test_geofence.py)."""
    v = params.airspeed_m_s
    wx, wy = wind
    c, s_ = math.cos(state.psi_rad), math.sin(state.psi_rad)
    gx, gy = v * c + wx, v * s_ + wy
    vg2 = gx * gx + gy * gy
    vg = math.sqrt(vg2)
    rx, ry = state.x_m - centre[0], state.y_m - centre[1]
    rho = math.hypot(rx, ry)
    tangent = math.atan2(ry, rx) + direction * math.pi / 2
    course = tangent + direction * math.atan(ORBIT_RADIAL_GAIN * (rho - radius_m) / radius_m)
    error = wrap_pi(course - math.atan2(gy, gx))
    chi_dot = direction * vg / max(rho, 0.5 * radius_m) + ORBIT_COURSE_GAIN * error
    along = max(1e-3, gx * c + gy * s_)  # v_g · ψ̂ > 0 while the wind is below the airspeed
    psi_dot = chi_dot * vg2 / (v * along)
    lim = params.bank_limit_rad
    return max(-lim, min(lim, math.atan(v * psi_dot / G)))
