"""CasADi form of the lateral model: eq. (24) roll lag, eq. (28) kinematics with wind (eq. 29)."""

from __future__ import annotations

import casadi as ca

from simulator.lateral import G


def lateral_rhs(x: ca.SX, phi_cmd: ca.SX, v: float, tau: float, wind: ca.SX) -> ca.SX:
    """ẋ = [v cos ψ + W_x, v sin ψ + W_y, g tan φ / v, (φ_cmd − φ)/τ] for x = [x, y, ψ, φ]."""
    return ca.vertcat(
        v * ca.cos(x[2]) + wind[0],
        v * ca.sin(x[2]) + wind[1],
        G * ca.tan(x[3]) / v,
        (phi_cmd - x[3]) / tau,
    )


def rk4(x: ca.SX, phi_cmd: ca.SX, dt: float | ca.SX, v: float, tau: float, wind: ca.SX) -> ca.SX:
    """One RK4 step with φ_cmd held (zero-order hold), the simulator's integrator (``dt`` may be
    symbolic: a free final time)."""
    k1 = lateral_rhs(x, phi_cmd, v, tau, wind)
    k2 = lateral_rhs(x + dt / 2 * k1, phi_cmd, v, tau, wind)
    k3 = lateral_rhs(x + dt / 2 * k2, phi_cmd, v, tau, wind)
    k4 = lateral_rhs(x + dt * k3, phi_cmd, v, tau, wind)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def bspline3(t: ca.SX) -> ca.SX:
    """Centred uniform cubic B-spline (C², support |t| < 2)."""
    a = ca.fabs(t)
    inner = 2.0 / 3.0 - a**2 + 0.5 * a**3
    outer = (2.0 - a) ** 3 / 6.0
    return ca.if_else(a < 1.0, inner, ca.if_else(a < 2.0, outer, 0.0))


IPOPT_QUIET = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
}
