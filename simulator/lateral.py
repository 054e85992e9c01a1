"""Lateral kinematics of the paper's §3.1–3.2: eq. (23)–(24) with wind, eq. (28)–(29).

Angles are radians: heading ψ counter-clockwise from +x (East), roll φ positive for a turn to
the left (ψ increasing), so that ψ̇ = g tan φ / v holds with the paper's signs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas import StartPose
from schemas.common import STANDARD_GRAVITY_M_S2 as G


@dataclass(frozen=True)
class LateralState:
    """The paper's kinematic state [x, y, ψ, φ] (eq. 29)."""

    x_m: float
    y_m: float
    psi_rad: float
    phi_rad: float = 0.0


def start_state(start: StartPose) -> LateralState:
    """The state of eq. 29 at a mission's start pose: wings level (φ = 0), heading ψ from the
    pose's ``heading_deg`` (ENU, counter-clockwise from east)."""
    return LateralState(start.x_m, start.y_m, math.radians(start.heading_deg), 0.0)


@dataclass(frozen=True)
class LateralParams:
    airspeed_m_s: float = 23.15
    roll_time_constant_s: float = 0.76
    bank_limit_rad: float = math.radians(30.0)


def derivative(
    s: LateralState, phi_cmd_rad: float, p: LateralParams, wind_x_m_s: float, wind_y_m_s: float
) -> tuple[float, float, float, float]:
    """ẋ, ẏ, ψ̇, φ̇ of eq. (29); φ_cmd is saturated at the bank limit (eq. 48)."""
    phi_cmd = max(-p.bank_limit_rad, min(p.bank_limit_rad, phi_cmd_rad))
    v = p.airspeed_m_s
    return (
        v * math.cos(s.psi_rad) + wind_x_m_s,
        v * math.sin(s.psi_rad) + wind_y_m_s,
        G * math.tan(s.phi_rad) / v,
        (phi_cmd - s.phi_rad) / p.roll_time_constant_s,
    )


def rk4_step(
    s: LateralState,
    phi_cmd_rad: float,
    dt_s: float,
    p: LateralParams,
    wind_x_m_s: float = 0.0,
    wind_y_m_s: float = 0.0,
) -> LateralState:
    """One fourth-order Runge–Kutta step with φ_cmd held over the step (zero-order hold).

    Written on plain floats (no intermediate states): the planner checks every plan with ~120
    of these steps, so this is on the replanning path."""
    lim = p.bank_limit_rad
    u = max(-lim, min(lim, phi_cmd_rad))
    v, tau = p.airspeed_m_s, p.roll_time_constant_s
    cos, sin, tan = math.cos, math.sin, math.tan
    x, y, psi, phi = s.x_m, s.y_m, s.psi_rad, s.phi_rad
    h = dt_s / 2
    a0, a1, a2, a3 = (v * cos(psi) + wind_x_m_s, v * sin(psi) + wind_y_m_s,
                      G * tan(phi) / v, (u - phi) / tau)
    p2, f2 = psi + h * a2, phi + h * a3
    b0, b1, b2, b3 = (v * cos(p2) + wind_x_m_s, v * sin(p2) + wind_y_m_s,
                      G * tan(f2) / v, (u - f2) / tau)
    p3, f3 = psi + h * b2, phi + h * b3
    c0, c1, c2, c3 = (v * cos(p3) + wind_x_m_s, v * sin(p3) + wind_y_m_s,
                      G * tan(f3) / v, (u - f3) / tau)
    p4, f4 = psi + dt_s * c2, phi + dt_s * c3
    d0, d1, d2, d3 = (v * cos(p4) + wind_x_m_s, v * sin(p4) + wind_y_m_s,
                      G * tan(f4) / v, (u - f4) / tau)
    w1, w2 = 1 / 6, 1 / 3
    return LateralState(
        x_m=x + dt_s * (w1 * a0 + w2 * b0 + w2 * c0 + w1 * d0),
        y_m=y + dt_s * (w1 * a1 + w2 * b1 + w2 * c1 + w1 * d1),
        psi_rad=psi + dt_s * (w1 * a2 + w2 * b2 + w2 * c2 + w1 * d2),
        phi_rad=phi + dt_s * (w1 * a3 + w2 * b3 + w2 * c3 + w1 * d3),
    )


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
