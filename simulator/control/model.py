"""Trim, linearization (paper eq. 12) and exact zero-order-hold discretization (eq. 13)."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg

from simulator.atmosphere import FT_M, KT_M_S
from simulator.gtm import IH, IV, NU, NW, NX, GtmParams, ModelName, dynamics, jacobians

TRIM_AIRSPEED_M_S = 80.0 * KT_M_S
"""The paper's trim: straight and level at 80 kt (41.156 m/s) ..."""
TRIM_ALTITUDE_M = 800.0 * FT_M
"""... and 800 ft (243.84 m)."""
CONTROL_PERIOD_S = 0.05
"""Our control period (20 Hz, the vehicle service's rate); see docs/formulation.md."""
NXC = 5
"""Controller states [V, α, q, θ, T]: the altitude h only enters through ρ(h) and is dropped."""
OUTPUTS = (IV, 3)
"""y = [V, θ]."""


@dataclass(frozen=True)
class TrimPoint:
    """Straight flight at constant airspeed and altitude (q = 0, θ = α + γ, Ṫ = 0)."""

    x: np.ndarray
    u: np.ndarray
    w: np.ndarray
    residual: float
    model: ModelName


def trim(
    p: GtmParams,
    model: ModelName = "plant",
    airspeed_m_s: float = TRIM_AIRSPEED_M_S,
    altitude_m: float = TRIM_ALTITUDE_M,
    gamma_rad: float = 0.0,
    phi_rad: float = 0.0,
) -> TrimPoint:
    """Solve V̇ = α̇ = q̇ = Ṫ = 0 for z = [α, δe, δt, T] with CasADi's Newton rootfinder."""
    f = dynamics(p, model)
    z = ca.SX.sym("z", 4)
    alpha, de, dt, thrust = z[0], z[1], z[2], z[3]
    x = ca.vertcat(airspeed_m_s, alpha, 0.0, alpha + gamma_rad, thrust, altitude_m)
    w = ca.DM([0.0, 0.0, phi_rad])
    xdot = f(x, ca.vertcat(de, dt), w)
    g = ca.Function("g", [z], [ca.vertcat(xdot[0], xdot[1], xdot[2], xdot[4])])
    solver = ca.rootfinder("trim", "newton", g, {"abstol": 1e-13, "max_iter": 100})
    z0 = ca.DM([0.06, 0.05, 0.15, 0.15 * p.max_thrust_n])
    zs = np.asarray(solver(z0)).ravel()
    xs = np.array([airspeed_m_s, zs[0], 0.0, zs[0] + gamma_rad, zs[3], altitude_m])
    us = zs[1:3].copy()
    res = np.asarray(f(xs, us, np.asarray(w).ravel())).ravel()
    res[IH] -= airspeed_m_s * np.sin(gamma_rad)  # a climb trim has ḣ = V sin γ by design
    return TrimPoint(xs, us, np.asarray(w).ravel(), float(np.max(np.abs(res))), model)


@dataclass(frozen=True)
class LinearModel:
    """ẋ = A x + B u (eq. 12) and x⁺ = A_d x + B_d u (eq. 13) about a trim, in deviations,
    on the controller states [V, α, q, θ, T]; y = C x = [V, θ]."""

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    dt_s: float
    trim: TrimPoint
    x_trim: np.ndarray = field(init=False)
    u_trim: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_trim", self.trim.x[:NXC].copy())
        object.__setattr__(self, "u_trim", self.trim.u.copy())


def linearize(p: GtmParams, tp: TrimPoint) -> tuple[np.ndarray, np.ndarray]:
    """Exact full-state Jacobians (6×6, 6×2) of the trim's model at the trim point."""
    a, b = jacobians(p, tp.model)(tp.x, tp.u, tp.w)
    return np.asarray(a), np.asarray(b)


def discretize(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH: expm([[A, B], [0, 0]]·dt) = [[A_d, B_d], [0, I]]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def linear_model(
    p: GtmParams,
    model: ModelName = "design",
    dt_s: float = CONTROL_PERIOD_S,
    airspeed_m_s: float = TRIM_AIRSPEED_M_S,
    altitude_m: float = TRIM_ALTITUDE_M,
) -> LinearModel:
    """Trim, linearize, drop h and discretize: the controllers' model."""
    tp = trim(p, model, airspeed_m_s, altitude_m)
    a, b = linearize(p, tp)
    A, B = a[:NXC, :NXC], b[:NXC, :]
    Ad, Bd = discretize(A, B, dt_s)
    C = np.zeros((2, NXC))
    C[0, OUTPUTS[0]] = C[1, OUTPUTS[1]] = 1.0
    return LinearModel(A, B, Ad, Bd, C, dt_s, tp)


__all__ = [
    "CONTROL_PERIOD_S", "NU", "NW", "NX", "NXC", "TRIM_AIRSPEED_M_S", "TRIM_ALTITUDE_M",
    "LinearModel", "TrimPoint", "discretize", "linear_model", "linearize", "trim",
]  # fmt: skip
