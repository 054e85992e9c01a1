"""LQR benchmark of the paper's §2.2.1 (eq. 14–17) with a steady-state feedforward.

u = u_s(r) − K (x − x_s(r)), K = R⁻¹BᵀP (eq. 15), P the CARE solution (eq. 16); (x_s, u_s) the
steady state of eq. (12) whose output is the reference r = [V, θ]. Applied at the control period
through the same command limiter (rate, then amplitude) an autopilot would have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from simulator.control.limits import Limits, clip_command
from simulator.control.model import NXC, LinearModel


def bryson(scales: tuple[float, ...]) -> np.ndarray:
    """Bryson's rule: diag(1/max²)."""
    return np.diag([1.0 / s**2 for s in scales])


# State scales [V m/s, α rad, q rad/s, θ rad, T N] and input scales [δe rad, δt].
LQR_Q = bryson((1.0, math.radians(4.0), math.radians(20.0), math.radians(1.0), 40.0))
LQR_R = bryson((math.radians(5.0), 0.5))
LQI_QI = bryson((4.0, math.radians(2.0)))
"""Integral-state scales of the LQI option: [∫e_V (m), ∫e_θ (rad·s)]."""


def steady_state_map(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, discrete: bool, Bw: np.ndarray | None = None
) -> np.ndarray:
    """M with [x_s; u_s] = M [d; r]: the steady state of x⁺ = Ax + Bu + B_w d (or ẋ = ...) with
    output C x_s = r; B_w = B (an input disturbance) unless given. Square: 5 states + 2 inputs,
    5 + 2 equations."""
    n, m = B.shape
    Bw = B if Bw is None else Bw
    nd = Bw.shape[1]
    lhs = np.zeros((n + C.shape[0], n + m))
    lhs[:n, :n] = A - np.eye(n) if discrete else A
    lhs[:n, n:] = B
    lhs[n:, :n] = C
    rhs = np.zeros((n + C.shape[0], nd + C.shape[0]))
    rhs[:n, :nd] = -Bw
    rhs[n:, nd:] = np.eye(C.shape[0])
    return np.asarray(np.linalg.solve(lhs, rhs))


@dataclass
class LqrController:
    """Continuous-time LQR (eq. 14–17) with feedforward; no integral action (the paper's)."""

    lin: LinearModel
    limits: Limits = field(default_factory=Limits)
    Q: np.ndarray = field(default_factory=lambda: LQR_Q.copy())
    R: np.ndarray = field(default_factory=lambda: LQR_R.copy())
    integral: bool = False
    """LQI: add ξ̇ = y − r to the state (CARE on the augmented system), integrated only while
    the command is not clipped (anti-windup). Off by default: the paper's LQR has none."""
    name: str = "lqr"

    def __post_init__(self) -> None:
        A, B, C = self.lin.A, self.lin.B, self.lin.C
        if self.integral:
            n, m, ny = A.shape[0], B.shape[1], C.shape[0]
            Aa = np.block([[A, np.zeros((n, ny))], [C, np.zeros((ny, ny))]])
            Ba = np.vstack([B, np.zeros((ny, m))])
            Qa = scipy.linalg.block_diag(self.Q, LQI_QI)
            Pa = scipy.linalg.solve_continuous_are(Aa, Ba, Qa, self.R)
            Ka = np.linalg.solve(self.R, Ba.T @ Pa)
            self.P, self.K, self.Ki = Pa, Ka[:, :n], Ka[:, n:]
        else:
            self.P = scipy.linalg.solve_continuous_are(A, B, self.Q, self.R)
            self.K = np.linalg.solve(self.R, B.T @ self.P)
            self.Ki = np.zeros((B.shape[1], C.shape[0]))
        self._ss = steady_state_map(A, B, C, discrete=False)[:, 2:]
        self._y_trim = C @ self.lin.x_trim
        self.reset()

    def reset(self, u0: np.ndarray | None = None) -> None:
        self.u_prev = self.lin.u_trim.copy() if u0 is None else np.asarray(u0, float).copy()
        self.violated = False
        self.xi = np.zeros(2)

    def step(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """x: measured [V, α, q, θ, T, ...] (absolute); ref: [V, θ] (m/s, rad)."""
        r = np.asarray(ref, float)
        s = self._ss @ (r - self._y_trim)
        dx = np.asarray(x[:NXC], float) - self.lin.x_trim - s[:NXC]
        u_raw = self.lin.u_trim + s[NXC:] - self.K @ dx - self.Ki @ self.xi
        u, self.violated = clip_command(u_raw, self.u_prev, self.limits, self.lin.dt_s)
        if self.integral and not self.violated:
            self.xi += (self.lin.C @ np.asarray(x[:NXC], float) - r) * self.lin.dt_s
        self.u_prev = u
        return u
