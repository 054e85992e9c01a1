"""The `skytether` horizon NLP: built once, solved from every measured state.

Same horizon as the paper (N·Ts = 6 s by default) but M = N·Ts / Δ shooting intervals of
Δ = ``NlpOptions.node_step_s`` (0.25 s) with RK4, φ_cmd as the control (eq. 48), and the
objective in physical units, consistent with the global guidance (a Bellman split of the same
cost):

    J = Σ_k Δ · (W_o1 + W_o2 · o(p)) · A  +  A_M · [V(x_M, y_M) + H(x_M, y_M, θ_M)]

o is the best-server outage o(p) = Π_i (1 − σ((r_i² − χ_i²)/(2 r_i s))) over the station slots
(zero inside any coverage disc, one far from all: no dilution by the number of stations, cf.
eq. 31); A is an augmented state (like the paper's J, eq. 30), A_{k+1} = A_k (1 − σ(p_{k+1})),
σ a smooth arrival indicator: it drops to zero once the horizon passes within the arrival
radius, so reaching the target inside the horizon ends all further cost; V is the guidance
cost-to-go and H the flyable lattice's heading excess at the terminal ground track θ_M, cubic
B-spline patches around the aircraft (parameters). No-fly zones (eq. 50) are hard constraints
for the zone slots; the area (eq. 49, the map's bounds) is hard until arrival, and the last node
keeps room to turn back (docs/formulation.md, planner §4a); a small rate penalty on φ_cmd
(eq. 36's R) uses the previous command as a state, so the problem is stage-structured (IPOPT, or
FATROP). The variables and rows are laid out by planners/trajectory/layout.py.
"""

from __future__ import annotations

import json
import math
from typing import Any

import casadi as ca
import numpy as np

from planners.cache import LruCache
from planners.casadi_model import bspline3, rk4
from planners.heading_lattice import UNIFORM_HEADINGS
from planners.trajectory.base import Array, HorizonSolution, ipopt_options, solver_stats
from planners.trajectory.layout import StageLayout
from planners.trajectory.options import OFFLINE_GUARD_S, NlpOptions
from schemas.mission import MissionRequest

FAR = 1e6
"""Where empty zone and station slots lie."""
QP_OPTIONS: dict[str, dict[str, object]] = {
    "qpoases": {"printLevel": "none", "sparse": True},
    "osqp": {"verbose": False, "osqp": {"verbose": False}},
    "qrqp": {"print_iter": False, "print_header": False},
}


def wind_class(speed_m_s: float, width_m_s: float) -> float:
    """The strongest wind of the class ``speed_m_s`` falls in (0 for calm air)."""
    return width_m_s * math.ceil(speed_m_s / width_m_s - 1e-9)


def _solver_options(o: NlpOptions, budget_s: float, equality: list[bool], warm: bool
                    ) -> dict[str, Any]:
    if o.solver == "ipopt":
        return ipopt_options(budget_s, o.max_iter, warm=warm, acceptable_iter=o.acceptable_iter)
    if o.solver == "fatrop":
        return {"expand": True, "structure_detection": "auto", "equality": equality,
                "print_time": False, "record_time": True, "error_on_fail": False,
                "fatrop": {"print_level": 0, "max_iter": o.max_iter, "tol": 1e-4,
                           "acceptable_tol": 1e-2, "mu_init": 1e-3,
                           "warm_start_init_point": True}}
    qp = o.solver.split(":")[1]  # "sqpmethod:<qpsol>", sqp_iter iterations at most
    return {"expand": True, "qpsol": qp, "max_iter": o.sqp_iter, "print_header": False,
            "print_iteration": False, "print_time": False, "record_time": True,
            "error_on_fail": False, "convexify_strategy": "regularize",
            "qpsol_options": {"error_on_fail": False, **QP_OPTIONS.get(qp, {})}}


class HorizonNlp:
    """Built once per vehicle, horizon, wind class and ``NlpOptions``; parameters: x0, wind,
    weights, target, zone slots, V and H patches, station slots, the area and the turn figures
    (see ``parameters``)."""

    def __init__(self, request: MissionRequest, options: NlpOptions) -> None:
        o = options
        self.options = o
        ps = request.planner
        veh = request.vehicle
        horizon_s = ps.horizon_steps * ps.step_s * o.horizon_factor
        self.M = max(4, round(horizon_s / o.node_step_s))
        self.dt = horizon_s / self.M
        v, tau = veh.airspeed_m_s, veh.roll_time_constant_s
        self.phi_max = math.radians(veh.bank_limit_deg)
        # the reach sizes the patches: built for the wind class's strongest wind
        self.wind_class_m_s = wind_class(request.wind.speed_m_s, o.wind_class_m_s)
        self.reach_m = horizon_s * (v + self.wind_class_m_s) + 10.0
        self.half = math.ceil((self.reach_m + 2 * o.patch_spacing_m) / o.patch_spacing_m)
        P = 2 * self.half + 1
        self.P = P
        M, dt = self.M, self.dt
        self.layout = StageLayout(M, o.zone_slots)
        NXS = StageLayout.NX

        x0 = ca.SX.sym("x0", 4)
        wind = ca.SX.sym("wind", 2)
        w = ca.SX.sym("w", 2)
        tgt = ca.SX.sym("target", 2)
        zones = ca.SX.sym("zones", 3, o.zone_slots)  # x, y, inflated radius
        origin = ca.SX.sym("origin", 2)
        coef = ca.SX.sym("coef", P, P)  # rows y, columns x
        NU = UNIFORM_HEADINGS
        HS = o.heading_patch_spacing_m
        self.hhalf = math.ceil((self.reach_m + 2 * HS) / HS)
        PH = 2 * self.hhalf + 1
        self.PH = PH
        horigin = ca.SX.sym("horigin", 2)
        hcoef = [ca.SX.sym(f"hcoef{u}", PH, PH) for u in range(NU)]  # H at (x, y, θ_u)
        stations = ca.SX.sym("stations", 3, o.station_slots)  # x, y, coverage radius
        area = ca.SX.sym("area", 4)  # x_min, x_max, y_min, y_max (eq. 49)
        turn = ca.SX.sym("turn", 2)  # largest ground turn radius, roll-in distance
        p = ca.vertcat(x0, wind, w, tgt, ca.vec(zones), origin, ca.vec(coef), horigin,
                       *[ca.vec(c) for c in hcoef], ca.vec(stations), area, turn)
        self.NU = NU
        self.n_p = int(p.shape[0])

        # stage variables X_k = [x, y, ψ, φ, A, u⁻] (A: not-yet-arrived indicator, u⁻: the
        # previous command, for the rate penalty), U_k = φ_cmd; stage order for FATROP
        X = [ca.SX.sym(f"X{k}", NXS) for k in range(M + 1)]
        U = [ca.SX.sym(f"U{k}") for k in range(M)]
        x_min, x_max, y_min, y_max = area[0], area[1], area[2], area[3]
        r_arr = max(1.0, ps.arrival_radius_m - o.arrival_margin_m)

        def outage(q: ca.SX) -> ca.SX:
            # Π_i (1 − σ(z_i)) = exp(−Σ_i softplus(z_i)); z_i ≤ r/(2s), so exp cannot overflow
            acc = ca.SX(0.0)
            for j in range(o.station_slots):
                chi2 = (q[0] - stations[0, j]) ** 2 + (q[1] - stations[1, j]) ** 2
                r = stations[2, j]
                acc = acc + ca.log1p(ca.exp((r * r - chi2) / (2 * r * o.coverage_softness_m)))
            return ca.exp(-acc)

        def arrival(q: ca.SX) -> ca.SX:
            d2 = (q[0] - tgt[0]) ** 2 + (q[1] - tgt[1]) ** 2
            return 0.5 * (1 + ca.tanh((r_arr**2 - d2) / (4 * r_arr * o.arrival_softness_m)))

        def basis(q: ca.SX, org: ca.SX, spacing: float, n: int) -> tuple[ca.SX, ca.SX]:
            """Cubic B-spline bases in x and y of a patch of n² knots from ``org``."""
            tx = (q[0] - org[0]) / spacing
            ty = (q[1] - org[1]) / spacing
            return (ca.vertcat(*[bspline3(tx - i) for i in range(n)]),
                    ca.vertcat(*[bspline3(ty - j) for j in range(n)]))

        def value(q: ca.SX) -> ca.SX:
            bx, by = basis(q, origin, o.patch_spacing_m, P)
            return ca.mtimes(by.T, ca.mtimes(coef, bx))

        def value3(q: ca.SX) -> ca.SX:
            # H(x, y, θ): cubic B-splines in x, y and (periodic) in the ground track θ
            bx, by = basis(q, horigin, HS, PH)
            track = ca.atan2(v * ca.sin(q[2]) + wind[1], v * ca.cos(q[2]) + wind[0])
            tu = track / (2 * math.pi / NU)
            acc = ca.SX(0.0)
            for u in range(NU):
                d = tu - u
                d = d - NU * ca.floor((d + NU / 2) / NU)  # periodic; B vanishes at the wrap
                acc = acc + bspline3(d) * ca.mtimes(by.T, ca.mtimes(hcoef[u], bx))
            return acc

        g: list[ca.SX] = []
        lbg: list[float] = []
        ubg: list[float] = []
        equality: list[bool] = []
        w_t, w_c = w[0], w[1]
        J = ca.SX(0.0)
        scale = w_t + 0.05
        def zone_rows(xk: ca.SX, relaxed: bool) -> None:
            for j in range(o.zone_slots):
                g.append((xk[0] - zones[0, j]) ** 2 + (xk[1] - zones[1, j]) ** 2
                         - zones[2, j] ** 2)
                lbg.append(-ca.inf if relaxed else 0.0)
                ubg.append(ca.inf)
                equality.append(False)

        # the area (eq. 49) binds until arrival: past the target the horizon's remaining nodes
        # are not flown (the mission ends), so each row is relaxed by L·(1 − A_k)
        relax = 2.0 * (x_max - x_min + y_max - y_min) + self.reach_m

        # room to turn back at the horizon's end (the NLP's form of the way out of the area,
        # planners/escape.py): towards each edge, with c the cosine between the ground track
        # and the edge's outward normal, the turn's further excursion R_g(1 − √(1 − c₊²)) plus
        # the roll-in at the ground speed, R_g the largest ground turn radius (downwind)
        r_turn, roll_in = turn[0], turn[1]

        def turn_room_rows(xk: ca.SX) -> None:
            gx = v * ca.cos(xk[2]) + wind[0]
            gy = v * ca.sin(xk[2]) + wind[1]
            gn = ca.sqrt(gx**2 + gy**2 + 1e-6)
            # not near the target: there the way out is the capture (planners/trajectory/capture.py)
            d_tgt = ca.sqrt((xk[0] - tgt[0]) ** 2 + (xk[1] - tgt[1]) ** 2 + 1e-6)
            near = 0.5 * (1 - ca.tanh((d_tgt - o.turn_room_free_turns * r_turn)
                                      / (0.25 * r_turn)))
            slack = relax * (1 - xk[4] * (1 - near))
            for d, c in ((xk[0] - x_min, -gx / gn), (x_max - xk[0], gx / gn),
                         (xk[1] - y_min, -gy / gn), (y_max - xk[1], gy / gn)):
                cp = 0.5 * (c + ca.sqrt(c**2 + 1e-4))
                need = r_turn * (1 - ca.sqrt(ca.fmax(1 - cp**2, 0.0) + 1e-4)) + roll_in * cp
                g.append(d - need - o.turn_room_margin_m + slack)
                lbg.append(0.0)
                ubg.append(ca.inf)
                equality.append(False)

        def box_rows(xk: ca.SX, relaxed: bool) -> None:
            slack = relax * (1 - xk[4])
            m = o.box_margin_m
            for e in (xk[0] - x_min - m, x_max - m - xk[0], xk[1] - y_min - m, y_max - m - xk[1]):
                g.append(e + slack)
                lbg.append(-ca.inf if relaxed else 0.0)
                ubg.append(ca.inf)
                equality.append(False)

        # stage k: dynamics x_{k+1} = F(x_k, u_k), then the path constraints and the cost of
        # (x_k, u_k) alone (stage-separable, as FATROP requires); x_0 is fixed by bounds, so
        # its zone rows are relaxed (an aircraft already inside a zone must still get a plan)
        for k in range(M + 1):
            xk = X[k]
            if k < M:
                pos = rk4(xk[:4], U[k], dt, v, tau, wind)
                nxt = ca.vertcat(pos, xk[4] * (1 - arrival(pos)), U[k])
                g.append(X[k + 1] - nxt)
                lbg += [0.0] * NXS
                ubg += [0.0] * NXS
                equality += [True] * NXS
            zone_rows(xk, relaxed=(k == 0))
            box_rows(xk, relaxed=(k == 0))
            if k == M:
                turn_room_rows(xk)
            if k < M:
                J = J + dt * (w_t + w_c * outage(xk)) * xk[4]
                J = J + scale * o.rate_weight * (U[k] - xk[5]) ** 2 / dt
        qM = X[M]
        VM = value(qM)
        # the terminal heading's price away from the target: the flyable lattice's heading
        # excess H(x, y, θ)
        heading_term = value3(qM)
        J = J + qM[4] * (VM + heading_term)
        self.equality = equality

        stages: list[ca.SX] = []
        for k in range(M):
            stages += [X[k], U[k]]
        stages.append(X[M])
        self.z = ca.vertcat(*stages)
        nlp = {"x": self.z, "f": J, "g": ca.vertcat(*g), "p": p}
        self.solver_name = o.solver
        budget = ps.solve_budget_s if o.realtime else OFFLINE_GUARD_S
        self.solver = ca.nlpsol("skytether", o.solver.split(":")[0], nlp,
                                _solver_options(o, budget, equality, warm=True))
        # a second instance with IPOPT's default (cold) initialisation, used after a failure:
        # a warm start from a rejected or shifted plan with μ_init = 1e-3 tended to stay stuck
        self.cold_solver = self.solver
        if o.solver == "ipopt":
            self.cold_solver = ca.nlpsol("skytether_cold", "ipopt", nlp, _solver_options(
                o, budget, equality, warm=False))
        self.lbg = np.array(lbg)
        self.ubg = np.array(ubg)
        n = int(self.z.shape[0])
        self.lbx = np.full(n, -np.inf)
        self.ubx = np.full(n, np.inf)
        u = self.layout.column("u")
        self.lbx[u] = -self.phi_max
        self.ubx[u] = self.phi_max
        self.v, self.tau = v, tau
        # the NLP's own discrete dynamics, rolled over the horizon (dynamically consistent
        # warm starts: a shifted guess otherwise starts with defects of a whole node step)
        xs, us, ws = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("w", 2)
        step = ca.Function("F", [xs, us, ws], [rk4(xs, us, dt, v, tau, ws)])
        self._simulate = step.mapaccum("rollout", M)

    def simulate(self, x0: Array, roll_cmd: Array, wind: tuple[float, float]) -> Array:
        """States [x, y, ψ, φ] at the M + 1 nodes under the NLP's RK4 with ``roll_cmd`` held."""
        w = np.repeat(np.asarray(wind, dtype=float).reshape(2, 1), self.M, axis=1)
        nxt = np.asarray(self._simulate(x0, roll_cmd.reshape(1, -1), w))
        return np.vstack([x0.reshape(1, 4), nxt.T])

    def unpack(self, zval: Array) -> tuple[Array, Array]:
        """The node states [x, y, ψ, φ] and the commands of a decision vector."""
        return self.layout.states(zval), self.layout.commands(zval)

    def pack(self, states: Array, roll_cmd: Array, u_prev: float = 0.0) -> Array:
        """Decision vector from states [x, y, ψ, φ] and commands (A = 1, u⁻ consistent)."""
        return self.layout.pack(states, roll_cmd, u_prev)

    def parameters(self, x0: Array, wind: tuple[float, float], weights: tuple[float, float],
                   target: tuple[float, float], zones: Array, origin: tuple[float, float],
                   coef: Array, hvals: Array | None, horigin: tuple[float, float],
                   stations: Array, area: tuple[float, float, float, float],
                   turn: tuple[float, float]) -> Array:
        """The parameter vector; ``zones`` and ``stations`` are 3 × n (x, y, radius), at most
        the slot counts (unused slots lie far away)."""
        o = self.options
        zs = np.full((3, o.zone_slots), 0.0)
        zs[0, :], zs[1, :] = FAR, FAR
        m = min(o.zone_slots, zones.shape[1])
        zs[:, :m] = zones[:, :m]
        ss = np.full((3, o.station_slots), 1.0)
        ss[0, :], ss[1, :] = FAR, FAR
        m = min(o.station_slots, stations.shape[1])
        ss[:, :m] = stations[:, :m]
        parts: list[Array] = [np.asarray(a, dtype=float).ravel() for a in (
            x0, wind, weights, target, zs.ravel(order="F"), origin, coef.ravel(order="F"),
            horigin)]
        if hvals is None or hvals.shape[2] != self.NU:
            raise ValueError(f"hvals: the heading excess at {self.NU} directions is required")
        parts += [np.asarray(hvals[:, :, u], dtype=float).ravel(order="F")
                      for u in range(self.NU)]
        parts += [ss.ravel(order="F"), np.asarray(area, dtype=float),
                  np.asarray(turn, dtype=float)]
        return np.concatenate(parts)

    def solve(self, p: Array, u_prev: float, guess: Array | None, lam_g: Array | None = None,
              lam_x: Array | None = None, cold: bool = False
              ) -> tuple[HorizonSolution, Array, Array, Array]:
        NXS = StageLayout.NX
        x0 = np.concatenate([p[:4], [1.0, u_prev]])
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[:NXS] = x0
        ubx[:NXS] = x0
        args = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": self.lbg, "ubg": self.ubg}
        if guess is not None:
            guess = guess.copy()
            guess[:NXS] = x0
            args["x0"] = guess
        if lam_g is not None:
            args["lam_g0"] = lam_g
        if lam_x is not None:
            args["lam_x0"] = lam_x
        solver = self.cold_solver if cold else self.solver
        sol = solver(**args)
        status, ok, iters, wall = solver_stats(solver)
        zval = np.asarray(sol["x"]).ravel()
        states, roll = self.unpack(zval)
        f = float(sol["f"])
        res = HorizonSolution(states, roll, self.dt, status, ok, iters, wall,
                              f if np.isfinite(f) else None)
        return res, zval, np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()



NLPS: LruCache[HorizonNlp] = LruCache(4)
"""Built NLPs kept per process (least recently used first out): missions share one."""


def nlp_key(request: MissionRequest, options: NlpOptions) -> str:
    """What the built NLP depends on: the vehicle, the horizon settings, the wind class (it sizes
    the reachable patch) and every ``NlpOptions`` field; not the map (stations, zones and area are
    parameters), the target, weights, wind or start."""
    return json.dumps([
        request.vehicle.model_dump(),
        request.planner.model_dump(include={"horizon_steps", "step_s", "arrival_radius_m",
                                            "solve_budget_s"}),
        wind_class(request.wind.speed_m_s, options.wind_class_m_s), options.key(),
        UNIFORM_HEADINGS,
    ], sort_keys=True)


def shared_nlp(request: MissionRequest, options: NlpOptions) -> HorizonNlp:
    """The NLP for this request's vehicle, horizon, wind class and options, built on first use
    (~0.5 s, ~20 MB)."""
    return NLPS.get(nlp_key(request, options), lambda: HorizonNlp(request, options))


__all__ = ["FAR", "NLPS", "HorizonNlp", "nlp_key", "shared_nlp", "wind_class"]
