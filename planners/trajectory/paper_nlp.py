"""The ``paper`` horizon NLP: as faithful to §3 as the text allows (docs/formulation.md).

States [x, y, ψ, φ, J, time] (eq. 30), controls u = [v, ψ_cmd] (eq. 25, 47) with
v_min = v_max = 23.15 m/s and ψ_cmd ∈ [0, 2π]; φ_cmd = atan(v K (ψ_cmd − ψ)/g) (eq. 26) with
|φ_cmd| ≤ 30° (eq. 48) as a path constraint; explicit Euler over N = 120 steps of Ts = 0.05 s
(eq. 51); J̇ = η = Σ_i (1 − exp(−χ_i²/r_BS²)) over all stations (eq. 31, 33); the coverage
time of eq. 32 as a smooth indicator (weight 0, eq. 35); objective 1 from eq. 38 then eq. 40
(both normalisations, as printed), objective 2 = J_N/(BS·N·T) (eq. 41) gated at 67 %, combined by
eq. 42; all no-fly zones at every node (eq. 50); the ±1000 m box of eq. 49 as hard bounds.
Added, because the printed objective does not arrive: a terminal position term with the Q of
eq. 35 (4, 5 on x, y), normalised by the initial distance and scaled by ``TERMINAL_SCALE``, and
R of eq. 36 on the change of u between steps.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from planners.trajectory.base import Array, HorizonSolution, ipopt_options, solver_stats
from schemas.mission import MissionRequest
from simulator.lateral import G

EPSILON = 1e-6
"""ε of eq. 38."""
ACTIVATION = 0.67
"""The 67 % activation of the connectivity objective (§3.3)."""
ACTIVATION_WIDTH = 0.01
TERMINAL_SCALE = 0.05
Q_DIAG = (4.0, 5.0, 0.05, 0.1, 11.0, 0.0)
R_DIAG = (0.5, 0.05)
BOX_M = 1000.0
"""Eq. 49: x, y ∈ [−1000, 1000] m."""
NX, NU = 6, 2


class PaperNlp:
    def __init__(self, request: MissionRequest, *, max_iter: int = 150) -> None:
        ps, veh = request.planner, request.vehicle
        self.request = request
        N, Ts = ps.horizon_steps, ps.step_s
        self.M, self.dt = N, Ts
        v_nom, tau, K = veh.airspeed_m_s, veh.roll_time_constant_s, veh.heading_gain
        self.phi_max = math.radians(veh.bank_limit_deg)
        stations = request.map.base_stations
        zones = request.map.no_fly_zones
        r_uav = veh.safety_radius_m
        tx, ty = request.target.x_m, request.target.y_m
        L0 = max(1.0, math.hypot(tx - request.start.x_m, ty - request.start.y_m))

        x0 = ca.SX.sym("x0", 4)
        wind = ca.SX.sym("wind", 2)
        w = ca.SX.sym("w", 2)
        u_prev = ca.SX.sym("u_prev", 2)
        p = ca.vertcat(x0, wind, w, u_prev)
        X = [ca.SX.sym(f"X{k}", NX) for k in range(N + 1)]
        U = [ca.SX.sym(f"U{k}", NU) for k in range(N)]

        def roll_cmd(xk: ca.SX, uk: ca.SX) -> ca.SX:
            return ca.atan(uk[0] * K * (uk[1] - xk[2]) / G)  # eq. 26

        def eta(xk: ca.SX) -> ca.SX:
            acc = ca.SX(0.0)
            for s in stations:
                chi2 = (xk[0] - s.x_m) ** 2 + (xk[1] - s.y_m) ** 2  # eq. 33
                acc = acc + (1 - ca.exp(-chi2 / s.coverage_radius_m**2))  # eq. 31
            return acc

        def in_coverage(xk: ca.SX) -> ca.SX:
            out = ca.SX(1.0)
            for s in stations:
                r = s.coverage_radius_m
                z = (r * r - (xk[0] - s.x_m) ** 2 - (xk[1] - s.y_m) ** 2) / (2 * r * 2.0)
                out = out * 0.5 * (1 - ca.tanh(0.5 * z))
            return 1 - out  # smooth heaviside(r_BS − χ) of any station (eq. 32, 34)

        g, lbg, ubg = [], [], []
        obj1 = ca.SX(0.0)
        reg = ca.SX(0.0)
        for k in range(N):
            xk, uk = X[k], U[k]
            pc = roll_cmd(xk, uk)
            vx = uk[0] * ca.cos(xk[2]) + wind[0]
            vy = uk[0] * ca.sin(xk[2]) + wind[1]
            f = ca.vertcat(vx, vy, G * ca.tan(xk[3]) / uk[0], (pc - xk[3]) / tau, eta(xk),
                           in_coverage(xk))
            g.append(X[k + 1] - (xk + Ts * f))  # eq. 51, Euler
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            g.append(pc)  # eq. 48
            lbg.append(-self.phi_max)
            ubg.append(self.phi_max)
            for z in zones:
                R = z.radius_m + r_uav
                g.append((X[k + 1][0] - z.x_m) ** 2 + (X[k + 1][1] - z.y_m) ** 2 - R * R)  # eq. 50
                lbg.append(0.0)
                ubg.append(ca.inf)
            dx, dy = tx - xk[0], ty - xk[1]  # eq. 39
            cosang = (dx * vx + dy * vy) / (ca.sqrt(dx**2 + dy**2) * ca.sqrt(vx**2 + vy**2)
                                            + EPSILON)
            obj1 = obj1 + (1 - cosang)
            du = uk - (u_prev if k == 0 else U[k - 1])
            reg = reg + (R_DIAG[0] * du[0] ** 2 + R_DIAG[1] * du[1] ** 2) / N
            reg = reg + Q_DIAG[3] * xk[3] ** 2 / N
        obj1 = obj1 / (2 * N)  # eq. 38
        obj1 = (1 + obj1) / N * 0.5  # eq. 40, as printed
        n_bs = max(1, len(stations))
        obj2 = X[N][4] / (n_bs * N * Ts)  # eq. 41
        gate = 0.5 * (1 + ca.tanh((obj2 - ACTIVATION) / (2 * ACTIVATION_WIDTH)))
        obj_g = (w[0] * obj1 + w[1] * gate * obj2) / (w[0] + w[1])  # eq. 42
        dxN, dyN = (X[N][0] - tx) / L0, (X[N][1] - ty) / L0
        terminal = TERMINAL_SCALE * (Q_DIAG[0] * dxN**2 + Q_DIAG[1] * dyN**2)
        J = obj_g + terminal + reg

        stages: list[ca.SX] = []
        for k in range(N):
            stages += [X[k], U[k]]
        stages.append(X[N])
        self.z = ca.vertcat(*stages)
        nlp = {"x": self.z, "f": J, "g": ca.vertcat(*g), "p": p}
        self.solver = ca.nlpsol("paper", "ipopt", nlp,
                                ipopt_options(ps.solve_budget_s, max_iter, warm=True,
                                             tol=1e-7, acceptable_tol=1e-5))
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        n = int(self.z.shape[0])
        self.lbx, self.ubx = np.full(n, -np.inf), np.full(n, np.inf)
        B = NX + NU
        for k in range(N + 1):
            self.lbx[B * k:B * k + 2] = -BOX_M  # eq. 49
            self.ubx[B * k:B * k + 2] = BOX_M
            if k < N:
                self.lbx[B * k + NX] = self.ubx[B * k + NX] = v_nom  # eq. 47
                self.lbx[B * k + NX + 1] = 0.0
                self.ubx[B * k + NX + 1] = 2 * math.pi
        self.v, self.tau, self.K = v_nom, tau, K
        self.block = B

    def unpack(self, zval: Array) -> tuple[Array, Array, Array]:
        """States [x, y, ψ, φ], ψ_cmd and the implied roll commands."""
        N, B = self.M, self.block
        idx = np.arange(N + 1) * B
        states = np.stack([zval[idx + i] for i in range(4)], axis=1)
        psi_cmd = zval[np.arange(N) * B + NX + 1]
        roll = np.arctan(self.v * self.K * (psi_cmd - states[:-1, 2]) / G)
        return states, psi_cmd, np.clip(roll, -self.phi_max, self.phi_max)


class PaperHorizon:
    """Receding-horizon use of :class:`PaperNlp` (ψ wrapped to [0, 2π) for eq. 47)."""

    def __init__(self, request: MissionRequest, weights: tuple[float, float], *,
                 max_iter: int = 150) -> None:
        self.nlp = PaperNlp(request, max_iter=max_iter)
        self.request = request
        self.weights = weights
        self.dt = self.nlp.dt
        self.M = self.nlp.M
        self._z: Array | None = None
        self._t0: float | None = None
        self._lam: tuple[Array, Array] | None = None

    def seed(self, states: Array, roll: Array, t0: float, cold: bool = True) -> None:
        self._z, self._t0, self._lam = None, None, None

    def _shift(self, arr: Array, k: int, block: int) -> Array:
        n = self.M
        head = arr[: block * n].reshape(n, block)
        tail = arr[block * n:]
        if k > 0:
            head = np.concatenate([head[k:], np.repeat(head[-1:], min(k, n), axis=0)])
        return np.concatenate([head.ravel(), tail])

    def solve(self, x0: Array, t_s: float, u_prev: float) -> HorizonSolution:
        nlp, B = self.nlp, self.nlp.block
        x0 = x0.copy()
        x0[2] = x0[2] % (2 * math.pi)
        xfull = np.concatenate([x0, [0.0, 0.0]])
        lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
        lbx[:NX] = ubx[:NX] = xfull
        wx, wy = self.request.wind.components_m_s
        args: dict[str, Array] = {"lbx": lbx, "ubx": ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
        if self._z is not None and self._t0 is not None:
            k = min(max(round((t_s - self._t0) / self.dt), 0), self.M)
            guess = self._shift(self._z, k, B)
            off = guess[2] - x0[2]
            guess[np.arange(self.M + 1) * B + 2] -= off
            guess[np.arange(self.M) * B + NX + 1] = np.clip(
                guess[np.arange(self.M) * B + NX + 1] - off, 0.0, 2 * math.pi)
            guess[np.arange(self.M + 1) * B + 4] -= guess[4]
            guess[np.arange(self.M + 1) * B + 5] -= guess[5]
            psi_prev = float(guess[NX + 1])
            args["x0"] = guess
            if self._lam is not None:
                args["lam_g0"] = self._shift(self._lam[0], k, NX + 1 + len(
                    self.request.map.no_fly_zones))
                args["lam_x0"] = self._shift(self._lam[1], k, B)
        else:
            ts = np.arange(self.M + 1) * self.dt
            v = nlp.v
            st = np.zeros((self.M + 1, NX))
            st[:, 0] = x0[0] + ts * (v * math.cos(x0[2]) + wx)
            st[:, 1] = x0[1] + ts * (v * math.sin(x0[2]) + wy)
            st[:, 2] = x0[2]
            guess = np.zeros(B * self.M + NX)
            for k in range(self.M + 1):
                guess[B * k:B * k + NX] = st[k]
                if k < self.M:
                    guess[B * k + NX] = v
                    guess[B * k + NX + 1] = x0[2]
            psi_prev = float(x0[2])
            args["x0"] = guess
        p = np.concatenate([x0, [wx, wy], self.weights, [nlp.v, psi_prev]])
        args["p"] = p
        sol = nlp.solver(**args)
        status, ok, iters, wall = solver_stats(nlp.solver)
        zval = np.asarray(sol["x"]).ravel()
        states, _, roll = nlp.unpack(zval)
        if ok:
            self._z, self._t0 = zval, t_s
            self._lam = (np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel())
        f = float(sol["f"])
        return HorizonSolution(states, roll, self.dt, status, ok, iters, wall,
                               f if np.isfinite(f) else None)
