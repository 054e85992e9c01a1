"""Δu-formulation MPC of the paper's §2.2.2 (eq. 18–22), condensed, on DAQP, warm-started.

Per step: (1) a disturbance estimate d̂ from the last one-step prediction error — the
offset-free part: an input disturbance x⁺ = A_d x + B_d (u + d) (default: it rejects wind and
gusts best, measured) or a state disturbance x⁺ = A_d x + B_d u + d (n_d = n_y = 5 with the
full state measured: offset-free for any model error, at a measured cost in gusts);
(2) the steady-state target (x_s, u_s) with C x_s = r under d̂; (3) the condensed QP in
ΔU = [Δu_0 … Δu_{Np−1}] over ξ = [x − x_s; u_{k−1} − u_s]:

    min Σ_{k=1..Np} ‖C x̃_k‖²_Qy + Σ_{k=0..Np−1} ‖Δu_k‖²_R + ξ_Npᵀ P ξ_Np     (eq. 18)
    s.t. u_min ≤ u_k ≤ u_max (eq. 20, hard), |Δu_k| ≤ rate·Ts (eq. 21, hard),
         y_min ≤ y_k ≤ y_max (eq. 22, soft so the QP is always feasible)

P solves the DARE of the Δu-augmented system (a terminal cost the paper does not state: with it
the short Np = 10 horizon keeps the infinite-horizon behaviour and stability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import daqp
import numpy as np
import scipy.linalg

from simulator.control.limits import Limits
from simulator.control.lqr import steady_state_map
from simulator.control.model import NXC, LinearModel

MPC_QY = np.diag([1.0 / 0.3**2, 1.0 / math.radians(0.3) ** 2])
"""Output weights Q_y on [V (m/s), θ (rad)]."""
MPC_R = np.diag([1.0 / math.radians(5.0) ** 2, 1.0 / 0.05**2])
"""Δu weights R on [Δδe (rad), Δδt] per control period."""
STATE_EPS = 1e-6
"""Tiny state weight that keeps the DARE well posed (α, q, T are not in y)."""
SOFT = 8
"""DAQP's sense flag of a soft constraint."""


@dataclass
class MpcController:
    """Offset-free linear MPC on the controllers' linear model; ``step`` is the whole cycle."""

    lin: LinearModel
    limits: Limits = field(default_factory=Limits)
    horizon: int = 10
    Qy: np.ndarray = field(default_factory=lambda: MPC_QY.copy())
    R: np.ndarray = field(default_factory=lambda: MPC_R.copy())
    disturbance_gain: float = 0.3
    disturbance_model: Literal["input", "state"] = "input"
    name: str = "mpc"

    def __post_init__(self) -> None:
        lin, N = self.lin, self.horizon
        n, m, ny = NXC, 2, 2
        Ad, Bd, C = lin.Ad, lin.Bd, lin.C
        nz = n + m
        At = np.block([[Ad, Bd], [np.zeros((m, n)), np.eye(m)]])
        Bt = np.vstack([Bd, np.eye(m)])
        Qt = np.zeros((nz, nz))
        Qt[:n, :n] = C.T @ self.Qy @ C + STATE_EPS * np.eye(n)
        Qt[n:, n:] = STATE_EPS * np.eye(m)
        self.P = scipy.linalg.solve_discrete_are(At, Bt, Qt, self.R)
        Phi = np.zeros((N * nz, nz))
        Gam = np.zeros((N * nz, N * m))
        Ak = np.eye(nz)
        for k in range(N):
            Ak = At @ Ak
            Phi[k * nz : (k + 1) * nz] = Ak
            for j in range(k + 1):
                Gam[k * nz : (k + 1) * nz, j * m : (j + 1) * m] = (
                    np.linalg.matrix_power(At, k - j) @ Bt
                )
        Qbar = scipy.linalg.block_diag(*([Qt] * (N - 1) + [self.P]))
        Rbar = scipy.linalg.block_diag(*([self.R] * N))
        H = 2.0 * (Gam.T @ Qbar @ Gam + Rbar)
        self._H = 0.5 * (H + H.T)
        self._F = 2.0 * Gam.T @ Qbar @ Phi
        # Input rows: u_k = u_{−1} + Σ_{j≤k} Δu_j.
        S = np.kron(np.tril(np.ones((N, N))), np.eye(m))
        # Output rows: y_k − y_trim = C x_s + [C 0] ξ_k.
        Cz = np.hstack([C, np.zeros((ny, m))])
        CzN = np.kron(np.eye(N), Cz)
        Gy = CzN @ Gam
        self._A = np.vstack([S, Gy])
        Phiy = CzN @ Phi
        CxsPad = np.hstack([np.tile(C, (N, 1)), np.zeros((N * ny, m))])
        Bw = np.eye(n) if self.disturbance_model == "state" else Bd
        nd = Bw.shape[1]
        self._nd = nd
        M = steady_state_map(Ad, Bd, C, discrete=True, Bw=Bw)  # [x_s; u_s] = M [d; r]
        # One matrix maps [z; v] (z = [x − x_trim; u_prev − u_trim], v = [d̂; r − y_trim]) to the
        # QP's linear term f = F(z − s) and the output-row shift Φ_y(z − s) + C x_s, s = M v.
        self._G = np.block([[self._F, -self._F @ M], [Phiy, (CxsPad - Phiy) @ M]])
        self._ss = M
        self._Kd = self.disturbance_gain * np.linalg.pinv(Bw)
        self._ABd = np.hstack([Ad, Bd, Bw])
        self._y_trim = C @ lin.x_trim
        self._du = self.limits.du_max(lin.dt_s)
        self._umin, self._umax = self.limits.u_min, self.limits.u_max
        nm = N * m
        self._nm = nm
        self._ymin = np.tile(self.limits.y_min - self._y_trim, N)
        self._ymax = np.tile(self.limits.y_max - self._y_trim, N)
        self._sense = np.zeros(3 * nm, dtype=np.int32)
        self._sense[2 * nm :] = SOFT
        self._z = np.zeros(NXC + m)
        self._zv = np.zeros(NXC + m + nd + ny)
        self._pv = np.zeros(NXC + m + nd)
        self._up = np.concatenate([np.tile(self._du, N), np.zeros(2 * nm)])
        self._lo = -self._up
        self.reset()

    def reset(self, u0: np.ndarray | None = None) -> None:
        """Forget the past: last input u0 (trim if None), d̂ = 0, a cold QP workspace."""
        lin = self.lin
        self.u_prev = lin.u_trim.copy() if u0 is None else np.asarray(u0, float).copy()
        self.d_hat = np.zeros(self._nd)
        self._has_prev = False
        self.violated = False
        self.failures = 0
        self.iterations = 0
        self._qp = daqp.Model()
        self._fill_bounds(np.zeros(self._nm))
        self._qp.setup(self._H, np.zeros(self._nm), self._A, self._up, self._lo, self._sense)

    def _fill_bounds(self, shift: np.ndarray) -> None:
        nm = self._nm
        self._up[nm : 2 * nm].reshape(-1, 2)[:] = self._umax - self.u_prev
        self._lo[nm : 2 * nm].reshape(-1, 2)[:] = self._umin - self.u_prev
        np.subtract(self._ymax, shift, out=self._up[2 * nm :])
        np.subtract(self._ymin, shift, out=self._lo[2 * nm :])

    def target(self, ref: np.ndarray) -> np.ndarray:
        """The steady-state target [x_s; u_s] (deviations from trim) for r under d̂."""
        return np.asarray(self._ss @ np.concatenate([self.d_hat, ref - self._y_trim]))

    def step(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """x: measured [V, α, q, θ, T, ...] (absolute); ref: [V, θ] (m/s, rad) → applied u."""
        lin, z, zv, pv, nm = self.lin, self._z, self._zv, self._pv, self._nm
        np.subtract(x[:NXC], lin.x_trim, out=z[:NXC])
        np.subtract(self.u_prev, lin.u_trim, out=z[NXC:])
        if self._has_prev:  # input-disturbance estimate from the one-step prediction error
            self.d_hat += self._Kd @ (z[:NXC] - self._ABd @ pv)
        nd = self._nd
        zv[: NXC + 2] = z
        zv[NXC + 2 : NXC + 2 + nd] = self.d_hat
        np.subtract(ref, self._y_trim, out=zv[NXC + 2 + nd :])
        g = self._G @ zv
        self._fill_bounds(g[nm:])
        self._qp.update(f=g[:nm], bupper=self._up, blower=self._lo)
        dU, _, flag, info = self._qp.solve()
        if flag < 1:  # keep the last input: it satisfies every bound
            self.failures += 1
            u = self.u_prev.copy()
        else:
            self.iterations = int(info["iterations"])
            u = self.u_prev + dU[:2]
        e, t = float(u[0]), float(u[1])
        du_e, du_t = e - float(self.u_prev[0]), t - float(self.u_prev[1])
        tol = 1e-7
        self.violated = (
            abs(e) > self._umax[0] + tol
            or not (self._umin[1] - tol <= t <= self._umax[1] + tol)
            or abs(du_e) > self._du[0] + tol
            or abs(du_t) > self._du[1] + tol
        )
        # the QP meets its bounds to its tolerance (~1e-9); the applied input meets them exactly
        u = np.clip(np.clip(u, self.u_prev - self._du, self.u_prev + self._du),
                    self._umin, self._umax)
        pv[:NXC] = z[:NXC]
        np.subtract(u, lin.u_trim, out=pv[NXC : NXC + 2])
        pv[NXC + 2 :] = self.d_hat
        self._has_prev = True
        self.u_prev = u
        return u
