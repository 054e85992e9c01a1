"""The ``skytether`` horizon NLP: what a careful engineer would fly (issue 4 §1).

Same horizon as the paper (N·Ts = 6 s by default) but M = N·Ts / Δ shooting intervals of
Δ = ``NODE_STEP_S`` (0.25 s) with RK4, φ_cmd as the control (eq. 48), and the objective in
physical units, consistent with the global guidance (a Bellman split of the same cost):

    J = Σ_k Δ · (W_o1 + W_o2 · o(p)) · A  +  A_M · [V(x_M, y_M) + H(x_M, y_M, ψ_M)]

o is the best-server outage o(p) = Π_i (1 − σ((r_i² − χ_i²)/(2 r_i s))) (zero inside any
coverage disc, one far from all: no dilution by the number of stations, cf. eq. 31); A is an
augmented state (like the paper's J, eq. 30), A_{k+1} = A_k (1 − σ_arrive(p_{k+1})): it drops to
zero once the horizon passes within the arrival radius, so reaching the target inside the horizon
ends all further cost (the terminal approach flies through the target instead of ending the
horizon near it); V is the guidance cost-to-go, a cubic B-spline patch around the aircraft
(parameters). H prices the heading V ignores: the flyable lattice's heading excess H_θ (or, without
it, a local proxy, the heading term); optionally (``APPROACH_TURNS``, off since 2026-12-13) within
a few turn radii of the target the turn-radius excess of the wind-corrected Dubins time to it
(see ``intercept_time``).
No-fly zones (eq. 50) are hard constraints for the K zones the horizon can reach (fixed slots,
parameters); the area (eq. 49, the map's bounds) is hard until arrival, and the last node keeps
room to turn back (docs/formulation.md, planner §4a); a
small rate penalty on φ_cmd (eq. 36's R) uses the previous command as a state, so the problem
is stage-structured (IPOPT, or FATROP).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.ndimage import gaussian_filter, minimum_filter

from planners.cache import LruCache
from planners.escape import ground_turn_radius_max, lateral_params
from planners.guidance import Guidance
from planners.heading_lattice import UNIFORM_HEADINGS, HeadingField, ground_track
from planners.trajectory.base import Array, HorizonSolution, ipopt_options, solver_stats
from planners.trajectory.model import bspline3, rk4
from planners.trajectory.route_guess import pursue
from schemas.mission import MissionRequest
from simulator.lateral import LateralState

NODE_STEP_S = 0.25
HORIZON_FACTOR = 1.0
"""The skytether horizon is this multiple of N·Ts (the paper's 6 s)."""
HEADING_TERM = 1.5
"""Weight of the local terminal heading term, used only without the heading field (0: off)."""
HEADING_FIELD = True
"""The terminal heading is priced away from the target by the flyable lattice's heading excess
H(x, y, θ) (planners/heading_lattice.py, θ the ground track); False: by the local heading
term (the rule before 2026-12-13)."""
FLYABLE_POSITION_VALUE = True
"""With the heading field, V(x, y) away from the target is the flyable cost-to-go from the best
direction (min_θ of the heading lattice's), not the heading-free guidance's, whose corridors in
strong wind need turns the aircraft cannot fly (docs/formulation.md, planner §3)."""
FLYABLE_FROM_TURNS = 3.0
"""Within this many (air) turn radii of the target V stays the heading-free one (the flyable V
there sent two windy approaches round, with the approach term on; H_θ prices the heading)."""
FLYABLE_BLEND_TURNS = 1.0
"""... and blends linearly into the flyable V over this many turn radii further out."""
APPROACH_TURNS = 0.0
"""Within about this many (air) turn radii of the target the terminal heading term gives way to
the turn-radius excess of the wind-corrected Dubins time to the target; 0: off, the default
since 2026-12-13 (3.0 before): with the flyable heading excess H_θ it no longer added anything
but a wider approach round zones beside the target (docs/formulation.md, planner §2)."""
APPROACH_BLEND_TURNS = 0.75
"""Width of that hand-over (turn radii)."""
SIGHT_MARGIN_M = 10.0
SIGHT_SOFTNESS_M = 10.0
"""The approach term fades out as the segment to the target comes within ~this of a zone."""
INTERCEPT_ITER = 3
"""Fixed-point steps of the intercept time under wind (contraction factor W/v ≈ 0.43)."""
INTERCEPT_DAMPING = 0.7
"""The Dubins intercept iterates from the heading-free time, damped (D is steep at the circles)."""
DUBINS_CELL_M = 7.5
DUBINS_EXTENT_TURNS = 5.0
DUBINS_SMOOTH_M = 7.5
ZONE_SLOTS = 8
STATION_SLOTS = 16
"""The stations whose coverage the horizon can reach, nearest first (parameters: one built NLP
serves every map)."""
WIND_CLASS_M_S = 4.0
"""Built NLPs are shared by wind classes of this width (the reach of the horizon sizes the V
and H patches for the class's strongest wind)."""
ROUTE_CANDIDATE = True
"""Every ROUTE_EVERY-th solve beyond ROUTE_FROM_TURNS turn radii of the target, a second solve
from a guess that pursues the flyable lattice's route from the current state; kept when its
objective is lower by ROUTE_GAIN (a warm start otherwise stays in the corridor it chose); not
when the warm solve took half the solve budget."""
ROUTE_EVERY = 4
ROUTE_FROM_TURNS = 4.0
ROUTE_GAIN = 0.05
PATCH_SPACING_M = 20.0
HEADING_PATCH_SPACING_M = 40.0
"""Knot spacing of the heading field's patch (a multiple of the lattice spacing)."""
COVERAGE_SOFTNESS_M = 5.0
DISCRETISATION_MARGIN_M = 1.0
"""Added to r_area + r_uav at the nodes: covers the chord between nodes (< 0.5 m sagitta)."""
RATE_WEIGHT = 0.02
BOX_MARGIN_M = 1.5
"""The nodes keep this far inside the area (eq. 49, hard until arrival): less than the way-out
margin of planners/escape.py, more than the plan check's (planners/trajectory/planner.py)."""
BOX_ROWS = 4
TURN_ROOM_FREE_TURNS = 2.0
"""Within this many (largest ground) turn radii of the target the horizon's last node needs no
room to turn back: the target is its way out."""
TURN_ROOM_MARGIN_M = 3.0
"""The horizon's last node keeps this beyond the room its turn back needs (more than the way-out
test's margin, planners/escape.py)."""
FAR = 1e6
SOLVER = "ipopt"
"""``ipopt`` or ``sqpmethod:<qpsol>`` (qpoases, osqp, qrqp, ...); see benchmarks/planner.py."""
SQP_ITER = 3
ACCEPTABLE_ITER = 1
"""IPOPT stops at the first iterate within its acceptable tolerances (1e-2): every plan is
re-checked by a rollout against the zones before it is flown, and the next solve polishes it.
Median 2 iterations instead of 4 on the default mission, same flight (benchmarks/planner.py)."""
QP_OPTIONS: dict[str, dict[str, object]] = {
    "qpoases": {"printLevel": "none", "sparse": True},
    "osqp": {"verbose": False, "osqp": {"verbose": False}},
    "qrqp": {"print_iter": False, "print_header": False},
}
NXS = 6
"""Stage state: x, y, ψ, φ, A (not yet arrived), u⁻ (previous command)."""
BLOCK = NXS + 1
ARRIVAL_MARGIN_M = 4.0
ARRIVAL_SOFTNESS_M = 2.0


class SkytetherNlp:
    """Built once per map and horizon; parameters: x0, wind, weights, target, zones, V patch."""

    def __init__(self, request: MissionRequest, *, max_iter: int = 60) -> None:
        ps = request.planner
        veh = request.vehicle
        horizon_s = ps.horizon_steps * ps.step_s * HORIZON_FACTOR
        self.M = max(4, round(horizon_s / NODE_STEP_S))
        self.dt = horizon_s / self.M
        v, tau = veh.airspeed_m_s, veh.roll_time_constant_s
        self.phi_max = math.radians(veh.bank_limit_deg)
        # the reach sizes the patches: built for the wind class's strongest wind
        self.wind_class_m_s = wind_class(request.wind.speed_m_s)
        self.reach_m = horizon_s * (v + self.wind_class_m_s) + 10.0
        self.half = math.ceil((self.reach_m + 2 * PATCH_SPACING_M) / PATCH_SPACING_M)
        P = 2 * self.half + 1
        self.P = P
        M, dt = self.M, self.dt

        x0 = ca.SX.sym("x0", 4)
        wind = ca.SX.sym("wind", 2)
        w = ca.SX.sym("w", 2)
        tgt = ca.SX.sym("target", 2)
        zones = ca.SX.sym("zones", 3, ZONE_SLOTS)  # x, y, inflated radius
        origin = ca.SX.sym("origin", 2)
        coef = ca.SX.sym("coef", P, P)  # rows y, columns x
        NU = UNIFORM_HEADINGS if HEADING_FIELD else 0
        HS = HEADING_PATCH_SPACING_M
        self.hhalf = math.ceil((self.reach_m + 2 * HS) / HS)
        PH = 2 * self.hhalf + 1
        self.PH = PH
        horigin = ca.SX.sym("horigin", 2)
        hcoef = [ca.SX.sym(f"hcoef{u}", PH, PH) for u in range(NU)]  # H at (x, y, θ_u)
        stations = ca.SX.sym("stations", 3, STATION_SLOTS)  # x, y, coverage radius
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
        r_arr = max(1.0, ps.arrival_radius_m - ARRIVAL_MARGIN_M)

        def outage(q: ca.SX) -> ca.SX:
            # Π_i (1 − σ(z_i)) = exp(−Σ_i softplus(z_i)); z_i ≤ r/(2s), so exp cannot overflow
            acc = ca.SX(0.0)
            for j in range(STATION_SLOTS):
                chi2 = (q[0] - stations[0, j]) ** 2 + (q[1] - stations[1, j]) ** 2
                r = stations[2, j]
                acc = acc + ca.log1p(ca.exp((r * r - chi2) / (2 * r * COVERAGE_SOFTNESS_M)))
            return ca.exp(-acc)

        def arrival(q: ca.SX) -> ca.SX:
            d2 = (q[0] - tgt[0]) ** 2 + (q[1] - tgt[1]) ** 2
            return 0.5 * (1 + ca.tanh((r_arr**2 - d2) / (4 * r_arr * ARRIVAL_SOFTNESS_M)))

        def basis(q: ca.SX, org: ca.SX, spacing: float, n: int) -> tuple[ca.SX, ca.SX]:
            """Cubic B-spline bases in x and y of a patch of n² knots from ``org``."""
            tx = (q[0] - org[0]) / spacing
            ty = (q[1] - org[1]) / spacing
            return (ca.vertcat(*[bspline3(tx - i) for i in range(n)]),
                    ca.vertcat(*[bspline3(ty - j) for j in range(n)]))

        def value(q: ca.SX) -> ca.SX:
            bx, by = basis(q, origin, PATCH_SPACING_M, P)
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
            for j in range(ZONE_SLOTS):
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
            near = 0.5 * (1 - ca.tanh((d_tgt - TURN_ROOM_FREE_TURNS * r_turn) / (0.25 * r_turn)))
            slack = relax * (1 - xk[4] * (1 - near))
            for d, c in ((xk[0] - x_min, -gx / gn), (x_max - xk[0], gx / gn),
                         (xk[1] - y_min, -gy / gn), (y_max - xk[1], gy / gn)):
                cp = 0.5 * (c + ca.sqrt(c**2 + 1e-4))
                need = r_turn * (1 - ca.sqrt(ca.fmax(1 - cp**2, 0.0) + 1e-4)) + roll_in * cp
                g.append(d - need - TURN_ROOM_MARGIN_M + slack)
                lbg.append(0.0)
                ubg.append(ca.inf)
                equality.append(False)

        def box_rows(xk: ca.SX, relaxed: bool) -> None:
            slack = relax * (1 - xk[4])
            for e in (xk[0] - x_min - BOX_MARGIN_M, x_max - BOX_MARGIN_M - xk[0],
                      xk[1] - y_min - BOX_MARGIN_M, y_max - BOX_MARGIN_M - xk[1]):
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
                J = J + scale * RATE_WEIGHT * (U[k] - xk[5]) ** 2 / dt
        qM = X[M]
        VM = value(qM)
        # the terminal heading's price away from the target: the flyable lattice's heading
        # excess H(x, y, θ), or without it the local heading term
        heading_term = ca.SX(0.0)
        if HEADING_FIELD:
            heading_term = value3(qM)
        elif HEADING_TERM:
            # heading-aware cost-to-go: V ignores ψ; a terminal heading away from the descent
            # direction −∇V costs about R_turn·|∇V|·(1 − cos Δψ) (a U-turn ≈ 2 R_turn of flight)
            gV = ca.gradient(VM, qM)[:2]
            vgx = v * ca.cos(qM[2]) + wind[0]
            vgy = v * ca.sin(qM[2]) + wind[1]
            gnorm = ca.sqrt(gV[0] ** 2 + gV[1] ** 2 + 1e-10)
            along = (gV[0] * vgx + gV[1] * vgy) / ca.sqrt(vgx**2 + vgy**2 + 1e-6)
            heading_term = HEADING_TERM * veh.turn_radius_m * (gnorm + along)
        if APPROACH_TURNS:
            # near the target: what the turn radius adds to the time to the target, from the
            # wind-corrected Dubins time (turn, then straight) minus the heading-free time,
            # priced at the local cost rate W_o1 + W_o2·o
            R = veh.turn_radius_m
            free = intercept_time(qM, tgt, wind, v, R, r_arr, False)
            excess = intercept_time(qM, tgt, wind, v, R, r_arr, True, free) - free
            dist = ca.sqrt((tgt[0] - qM[0]) ** 2 + (tgt[1] - qM[1]) ** 2 + 1e-6)
            near = 0.5 * (1 - ca.tanh((dist - APPROACH_TURNS * R) / (APPROACH_BLEND_TURNS * R)))
            # only with a clear line of sight to the target: behind a zone the way round is
            # the guidance's (V and the heading term), not a straight approach
            ex_, ey_ = tgt[0] - qM[0], tgt[1] - qM[1]
            for j in range(ZONE_SLOTS):
                u = ((zones[0, j] - qM[0]) * ex_ + (zones[1, j] - qM[1]) * ey_) / (dist**2)
                u = ca.fmin(ca.fmax(u, 0.0), 1.0)
                gap = ca.sqrt((zones[0, j] - qM[0] - u * ex_) ** 2
                              + (zones[1, j] - qM[1] - u * ey_) ** 2 + 1e-6) - zones[2, j]
                near = near * 0.5 * (1 + ca.tanh((gap - SIGHT_MARGIN_M) / SIGHT_SOFTNESS_M))
            # priced where the turning is flown: at the target (docs/formulation.md §2)
            rate = w_t + w_c * outage(tgt)
            heading_term = near * rate * excess + (1 - near) * heading_term
        J = J + qM[4] * (VM + heading_term)
        self.equality = equality

        stages: list[ca.SX] = []
        for k in range(M):
            stages += [X[k], U[k]]
        stages.append(X[M])
        self.z = ca.vertcat(*stages)
        nlp = {"x": self.z, "f": J, "g": ca.vertcat(*g), "p": p}
        self.solver_name = SOLVER
        if SOLVER == "ipopt":
            opts = ipopt_options(ps.solve_budget_s, max_iter, warm=True,
                                 acceptable_iter=ACCEPTABLE_ITER)
        elif SOLVER.startswith("sqpmethod"):  # "sqpmethod:<qpsol>", SQP_ITER iterations at most
            opts = {"expand": True, "qpsol": SOLVER.split(":")[1], "max_iter": SQP_ITER,
                    "print_header": False, "print_iteration": False, "print_time": False,
                    "record_time": True, "error_on_fail": False,
                    "convexify_strategy": "regularize",
                    "qpsol_options": {"error_on_fail": False, **QP_OPTIONS.get(
                        SOLVER.split(":")[1], {})}}
        if SOLVER == "fatrop":
            opts = {"expand": True, "structure_detection": "auto", "equality": equality,
                    "print_time": False, "record_time": True, "error_on_fail": False,
                    "fatrop": {"print_level": 0, "max_iter": max_iter, "tol": 1e-4,
                               "acceptable_tol": 1e-2, "mu_init": 1e-3,
                               "warm_start_init_point": True}}
        plugin = SOLVER.split(":")[0]
        self.solver = ca.nlpsol("skytether", plugin, nlp, opts)
        # a second instance with IPOPT's default (cold) initialisation, used after a failure:
        # a warm start from a rejected or shifted plan with μ_init = 1e-3 tended to stay stuck
        self.cold_solver = self.solver
        if SOLVER == "ipopt":
            self.cold_solver = ca.nlpsol("skytether_cold", "ipopt", nlp, ipopt_options(
                ps.solve_budget_s, max_iter, warm=False, acceptable_iter=ACCEPTABLE_ITER))
        self.lbg = np.array(lbg)
        self.ubg = np.array(ubg)
        n = int(self.z.shape[0])
        self.lbx = np.full(n, -np.inf)
        self.ubx = np.full(n, np.inf)
        for k in range(M):
            self.lbx[BLOCK * k + NXS] = -self.phi_max
            self.ubx[BLOCK * k + NXS] = self.phi_max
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

    # -- layout helpers --------------------------------------------------------------------
    def unpack(self, zval: Array) -> tuple[Array, Array]:
        M = self.M
        idx = np.arange(M + 1) * BLOCK
        states = np.stack([zval[idx + i] for i in range(4)], axis=1)
        return states, zval[np.arange(M) * BLOCK + NXS]

    def pack(self, states: Array, roll_cmd: Array, u_prev: float = 0.0) -> Array:
        """Decision vector from states [x, y, ψ, φ] and commands (A = 1, u⁻ consistent)."""
        z = np.zeros(BLOCK * self.M + NXS)
        for k in range(self.M + 1):
            z[BLOCK * k:BLOCK * k + 4] = states[k]
            z[BLOCK * k + 4] = 1.0
            z[BLOCK * k + 5] = u_prev if k == 0 else roll_cmd[k - 1]
            if k < self.M:
                z[BLOCK * k + NXS] = roll_cmd[k]
        return z

    def parameters(self, x0: Array, wind: tuple[float, float], weights: tuple[float, float],
                   target: tuple[float, float], zones: Array, origin: tuple[float, float],
                   coef: Array, hvals: Array | None, horigin: tuple[float, float],
                   stations: Array, area: tuple[float, float, float, float],
                   turn: tuple[float, float]) -> Array:
        """The parameter vector; ``zones`` and ``stations`` are 3 × n (x, y, radius), at most
        the slot counts (unused slots lie far away)."""
        zs = np.full((3, ZONE_SLOTS), 0.0)
        zs[0, :], zs[1, :] = FAR, FAR
        m = min(ZONE_SLOTS, zones.shape[1])
        zs[:, :m] = zones[:, :m]
        ss = np.full((3, STATION_SLOTS), 1.0)
        ss[0, :], ss[1, :] = FAR, FAR
        m = min(STATION_SLOTS, stations.shape[1])
        ss[:, :m] = stations[:, :m]
        parts: list[Array] = [np.asarray(a, dtype=float).ravel() for a in (
            x0, wind, weights, target, zs.ravel(order="F"), origin, coef.ravel(order="F"),
            horigin)]
        if self.NU:
            assert hvals is not None and hvals.shape[2] == self.NU
            parts += [np.asarray(hvals[:, :, u], dtype=float).ravel(order="F")
                      for u in range(self.NU)]
        parts += [ss.ravel(order="F"), np.asarray(area, dtype=float),
                  np.asarray(turn, dtype=float)]
        return np.concatenate(parts)

    def solve(self, p: Array, u_prev: float, guess: Array | None, lam_g: Array | None = None,
              lam_x: Array | None = None, cold: bool = False
              ) -> tuple[HorizonSolution, Array, Array, Array]:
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


def dubins_to_point(fwd: Array, left: Array, R: float) -> Array:
    """Shortest length from the origin heading +x to the points (fwd, left) with turn radius R,
    free final heading: turn towards the point's side, then straight (CS); a point inside that
    turning circle is reached around the opposite circle (an upper bound on the CC path)."""
    side = np.abs(left)

    def cs(cy: float) -> Array:
        dc2 = fwd**2 + (side - cy) ** 2
        straight = np.sqrt(np.maximum(dc2 - R * R, 0.0))
        spread = np.arctan2(straight, R)  # acos(R / d_c)
        if cy > 0:  # counter-clockwise around (0, R), towards the point
            arc = np.mod(np.arctan2(side - cy, fwd) - spread + 0.5 * math.pi, 2 * math.pi)
        else:  # clockwise around (0, −R), away from the point
            arc = np.mod(0.5 * math.pi - np.arctan2(side - cy, fwd) - spread, 2 * math.pi)
        arc = np.where(arc > 2 * math.pi - 1e-6, 0.0, arc)  # −0 wraps to 2π: straight ahead
        return np.asarray(R * arc + straight)

    inside = fwd**2 + (side - R) ** 2 < R * R
    return np.where(inside, cs(-R), cs(R))


@lru_cache(maxsize=8)
def dubins_table(R: float, r: float) -> ca.Function:
    """D_r(fwd, left): the shortest length to come within r of the point (a minimum filter of
    :func:`dubins_to_point` over the disc, so a point already within r costs nothing), on a
    DUBINS_CELL_M grid over ±DUBINS_EXTENT_TURNS·R, smoothed (Gaussian, DUBINS_SMOOTH_M): the
    NLP sees a C² surrogate of a function that jumps by a loop across the turning circles;
    fitted by CasADi's cubic B-spline (evaluated locally)."""
    half = math.ceil(DUBINS_EXTENT_TURNS * R / DUBINS_CELL_M)
    g = DUBINS_CELL_M * np.arange(-half, half + 1)
    F, L = np.meshgrid(g, g, indexing="ij")
    k = math.floor(r / DUBINS_CELL_M)
    u = np.arange(-k, k + 1)
    disc = np.hypot(u[:, None], u[None, :]) * DUBINS_CELL_M <= r
    D = minimum_filter(dubins_to_point(F, L, R), footprint=disc, mode="nearest")
    D = gaussian_filter(D, DUBINS_SMOOTH_M / DUBINS_CELL_M, mode="nearest")
    return ca.interpolant("dubins", "bspline", [g, g], D.ravel(order="F"))


def intercept_time(q: ca.SX, tgt: ca.SX, wind: ca.SX, v: float, R: float, r: float,
                   turns: bool, start: ca.SX | None = None) -> ca.SX:
    """Time to come within r of the target from state q = [x, y, ψ, …] under the steady wind:
    in the air mass the target drifts at −W, so T solves D(target − q − W·T) = v·T (eq. 26–29);
    D is the Dubins distance (``turns``; beyond the table, extended radially) or the straight
    distance (heading-free). The Dubins iteration starts from ``start`` (the heading-free time,
    a lower bound) and is damped."""
    c, s = ca.cos(q[2]), ca.sin(q[2])
    rx, ry = tgt[0] - q[0], tgt[1] - q[1]
    table = dubins_table(R, r)
    lim = DUBINS_CELL_M * (math.ceil(DUBINS_EXTENT_TURNS * R / DUBINS_CELL_M) - 2)
    T = ca.SX(0.0) if start is None else start
    for _ in range(INTERCEPT_ITER + 1):
        ax, ay = rx - wind[0] * T, ry - wind[1] * T
        n = ca.sqrt(ax**2 + ay**2 + 1e-6)
        if turns:
            shrink = ca.fmin(1.0, lim / n)
            d = table(ca.vertcat(c * ax + s * ay, -s * ax + c * ay) * shrink) + n * (1 - shrink)
            T = (1 - INTERCEPT_DAMPING) * T + INTERCEPT_DAMPING * d / v
        else:
            T = ca.sqrt((n - r) ** 2 + 1.0) / v  # smooth max(n − r, 0)
    return T


def wind_class(speed_m_s: float) -> float:
    """The strongest wind of the class ``speed_m_s`` falls in (0 for calm air)."""
    return WIND_CLASS_M_S * math.ceil(speed_m_s / WIND_CLASS_M_S - 1e-9)


NLPS: LruCache[SkytetherNlp] = LruCache(4)
"""Built NLPs kept per process (least recently used first out): missions on one map share one."""


def nlp_key(request: MissionRequest, max_iter: int) -> str:
    """What the built NLP depends on: the vehicle, the horizon settings, the wind class (it sizes
    the reachable patch) and the solver set-up; not the map (stations, zones and area are
    parameters), the target, weights, wind or start."""
    return json.dumps([
        request.vehicle.model_dump(),
        request.planner.model_dump(include={"horizon_steps", "step_s", "arrival_radius_m",
                                            "solve_budget_s"}),
        wind_class(request.wind.speed_m_s), max_iter, STATION_SLOTS, ZONE_SLOTS, SOLVER,
        ACCEPTABLE_ITER, HEADING_TERM,
        HEADING_FIELD, UNIFORM_HEADINGS, HEADING_PATCH_SPACING_M, APPROACH_TURNS,
        APPROACH_BLEND_TURNS, SIGHT_MARGIN_M, SIGHT_SOFTNESS_M, INTERCEPT_ITER,
        INTERCEPT_DAMPING, BOX_MARGIN_M, TURN_ROOM_MARGIN_M, TURN_ROOM_FREE_TURNS,
        DUBINS_CELL_M, DUBINS_EXTENT_TURNS, DUBINS_SMOOTH_M, ARRIVAL_MARGIN_M,
        ARRIVAL_SOFTNESS_M,
    ], sort_keys=True)


def shared_nlp(request: MissionRequest, *, max_iter: int = 60) -> SkytetherNlp:
    """The NLP for this request's map and settings, built on first use (0.4 s, ~20 MB)."""
    return NLPS.get(nlp_key(request, max_iter), lambda: SkytetherNlp(request, max_iter=max_iter))


class SkytetherHorizon:
    """Receding-horizon use of :class:`SkytetherNlp`: parameters, slots, warm starts."""

    def __init__(self, request: MissionRequest, guidance: Guidance, weights: tuple[float, float],
                 *, max_iter: int = 60, field: HeadingField | None = None) -> None:
        self.nlp = shared_nlp(request, max_iter=max_iter)
        self.request = request
        self.guidance = guidance
        if bool(self.nlp.NU) != (field is not None):
            raise ValueError("a HeadingField goes with (and only with) HEADING_FIELD")
        self.field = field
        self.weights = weights
        self.dt = self.nlp.dt
        self.M = self.nlp.M
        self.stride = max(1, round(PATCH_SPACING_M / guidance.lattice.h))
        self.hstride = (max(1, round(HEADING_PATCH_SPACING_M / field.lattice.h))
                        if field is not None else 1)
        self._t0: float | None = None
        self._z: Array | None = None
        self._lam_g: Array | None = None
        self._lam_x: Array | None = None
        self.failures = 0
        """Consecutive failed or rejected solves (the next solve is then a cold one)."""
        self._slot_zone = [-1] * ZONE_SLOTS
        """The map zone index held by each zone slot (−1: empty)."""
        self.lateral = lateral_params(request)
        """The lateral model's parameters the route candidate's pursuit rolls out (eq. 24, 48)."""
        r_uav = request.vehicle.safety_radius_m
        zs = request.map.no_fly_zones
        self._zones = (np.array([z.x_m for z in zs], dtype=float),
                       np.array([z.y_m for z in zs], dtype=float),
                       np.array([z.radius_m + r_uav + DISCRETISATION_MARGIN_M for z in zs],
                                dtype=float))
        """Zone centres and radii inflated by r_uav and the discretisation margin."""
        st = request.map.base_stations
        self._stations = np.array([[s.x_m for s in st], [s.y_m for s in st],
                                   [s.coverage_radius_m for s in st]], dtype=float).reshape(3, -1)
        b = request.map.bounds
        self.area = (b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m)
        veh = request.vehicle
        self.turn = (ground_turn_radius_max(request),
                     2.0 * veh.roll_time_constant_s * (veh.airspeed_m_s + request.wind.speed_m_s))
        """The largest ground turn radius and the roll-in distance of the horizon's terminal
        room-to-turn rows."""
        self.solves = 0
        self._last: tuple[Array, Array, float, float] | None = None
        """The last solve's (x0, parameters, u⁻, time), for ``retry_along_route``."""
        self.route_tried = 0
        self.route_taken = 0
        """Route candidates solved, and kept (ROUTE_CANDIDATE)."""

    def station_slots(self, x: float, y: float) -> Array:
        """The STATION_SLOTS stations whose coverage comes nearest (x, y): rows x, y, radius
        (the others lie beyond the horizon's reach, where their coverage term vanishes)."""
        st = self._stations
        if st.shape[1] <= STATION_SLOTS:
            return st
        gap = np.hypot(st[0] - x, st[1] - y) - st[2]
        return st[:, np.argsort(gap)[:STATION_SLOTS]]

    def zone_slots(self, x: float, y: float) -> tuple[Array, list[int]]:
        """The K zones the horizon can reach, nearest first, in *stable* slots: rows x, y,
        inflated radius (empty slots far away), and the slots whose zone changed since the
        last call. A zone keeps its slot while it stays among the K nearest reachable ones,
        so the shifted multipliers of the warm start stay with their zone (a swap of two
        slots' order sent a warm solve of the seed-18 Step 3 mission to another route)."""
        zx, zy, zr = self._zones
        gap = np.hypot(zx - x, zy - y) - zr
        near = np.flatnonzero(gap <= self.nlp.reach_m)
        near = near[np.lexsort((near, gap[near]))][:ZONE_SLOTS]  # by gap, then index
        rows = [(float(gap[i]), int(i), float(zx[i]), float(zy[i]), float(zr[i])) for i in near]
        wanted = {r[1]: r for r in rows}
        old = self._slot_zone
        slots = [i if i in wanted else -1 for i in old]
        free = [j for j, i in enumerate(slots) if i < 0]
        for r in rows:
            if r[1] not in slots:
                slots[free.pop(0)] = r[1]
        self._slot_zone = slots
        out = np.zeros((3, ZONE_SLOTS))
        out[0, :], out[1, :] = FAR, FAR
        for j, i in enumerate(slots):
            if i >= 0:
                out[:, j] = wanted[i][2:]
        return out, [j for j in range(ZONE_SLOTS) if slots[j] != old[j]]

    def _position_value(self, x: float, y: float) -> tuple[float, float, Array]:
        """The V patch around (x, y): the heading-free guidance's within FLYABLE_FROM_TURNS
        turn radii of the target, blending into the flyable best direction's further out."""
        half = self.nlp.half
        ox, oy, vals = self.guidance.patch(x, y, half, self.stride)
        if self.field is None or not FLYABLE_POSITION_VALUE:
            return ox, oy, vals
        _fx, _fy, fvals = self.field.best_patch(x, y, half, self.stride)
        knots = np.arange(2 * half + 1) * PATCH_SPACING_M  # rows y, columns x
        t = self.request.target
        d = np.hypot(ox + knots[None, :] - t.x_m, oy + knots[:, None] - t.y_m)
        R = self.request.vehicle.turn_radius_m
        wf = np.clip((d - FLYABLE_FROM_TURNS * R) / (FLYABLE_BLEND_TURNS * R), 0.0, 1.0)
        return ox, oy, wf * fvals + (1 - wf) * vals

    def _shift(self, arr: Array, k: int, block: int, n_blocks: int) -> Array:
        """Shift stage-ordered data by k blocks, repeating the last block."""
        if k <= 0:
            return arr
        head = arr[: block * n_blocks].reshape(n_blocks, block)
        tail = arr[block * n_blocks:]
        head = np.concatenate([head[k:], np.repeat(head[-1:], min(k, n_blocks), axis=0)])
        return np.concatenate([head.ravel(), tail])

    def seed(self, states: Array, roll: Array, t0: float, cold: bool = True) -> None:
        """Use a given horizon (a fallback, ``cold``: the next solve is a cold one; or a
        capture) as the next warm start; multipliers are dropped."""
        self.failures += int(cold)
        self._z = self.nlp.pack(states, roll, float(roll[0]) if roll.size else 0.0)
        self._t0 = t0
        self._lam_g = None
        self._lam_x = None

    def solve(self, x0: Array, t_s: float, u_prev: float) -> HorizonSolution:
        nlp = self.nlp
        guess = None
        lam_g = lam_x = None
        if self._z is not None and self._t0 is not None:
            k = round((t_s - self._t0) / self.dt)
            states, _roll = nlp.unpack(self._z)
            k = min(max(k, 0), self.M)
            # unwrap ψ of the new state next to the guess's heading at that time
            ref = states[k, 2]
            x0 = x0.copy()
            x0[2] = ref + (x0[2] - ref + math.pi) % (2 * math.pi) - math.pi
            guess = self._shift(self._z, k, BLOCK, self.M)
            _st, roll = nlp.unpack(guess)
            guess = nlp.pack(nlp.simulate(x0, roll, self.request.wind.components_m_s), roll,
                             u_prev)
            if self._lam_g is not None and self._lam_x is not None:
                lam_g = self._shift(self._lam_g, k, NXS + ZONE_SLOTS + BOX_ROWS, self.M)
                lam_x = self._shift(self._lam_x, k, BLOCK, self.M)
        else:
            # cold: straight-ahead guess
            ts = np.arange(self.M + 1) * self.dt
            wx, wy = self.request.wind.components_m_s
            v = nlp.v
            sx = x0[0] + ts * (v * math.cos(x0[2]) + wx)
            sy = x0[1] + ts * (v * math.sin(x0[2]) + wy)
            st = np.stack([sx, sy, np.full_like(ts, x0[2]), np.zeros_like(ts)], axis=1)
            guess = nlp.pack(st, np.zeros(self.M), u_prev)
        zones, changed = self.zone_slots(float(x0[0]), float(x0[1]))
        if lam_g is not None and changed:  # a slot's new zone starts without a multiplier
            rows = np.arange(self.M + 1)[:, None] * (NXS + ZONE_SLOTS + BOX_ROWS) + NXS
            rows[-1] -= NXS  # the last stage has no dynamics rows
            lam_g = lam_g.copy()
            lam_g[(rows + np.asarray(changed)[None, :]).ravel()] = 0.0
        ox, oy, vals = self._position_value(float(x0[0]), float(x0[1]))
        hvals = None
        hox = hoy = 0.0
        if self.field is not None:
            hox, hoy, hvals = self.field.excess_patch(float(x0[0]), float(x0[1]), nlp.hhalf,
                                                      self.hstride)
        p = nlp.parameters(
            x0, self.request.wind.components_m_s, self.weights,
            (self.request.target.x_m, self.request.target.y_m),
            zones, (ox, oy), vals, hvals, (hox, hoy),
            self.station_slots(float(x0[0]), float(x0[1])), self.area, self.turn,
        )
        cold = self.failures > 0
        res, z, lg, lx = nlp.solve(p, u_prev, guess, None if cold else lam_g,
                                   None if cold else lam_x, cold=cold)
        self.solves += 1
        self._last = (x0, p, u_prev, t_s)
        # only while the warm solve left half the budget: the two together stay within 1.5 ×
        if self._route_due(x0) and res.solve_ms < 500.0 * self.request.planner.solve_budget_s:
            res, z, lg, lx = self._route_candidate(x0, p, u_prev, (res, z, lg, lx))
        if res.success:
            self.failures = 0
            self._z, self._lam_g, self._lam_x, self._t0 = z, lg, lx, t_s
        return res

    def retry_along_route(self) -> HorizonSolution | None:
        """The last solve again, from a guess along the flyable route (same parameters), for a
        plan the planner would not fly; None when there is no route or it does not converge.
        On success it becomes the warm start."""
        if self.field is None or self._last is None:
            return None
        x0, p, u_prev, t_s = self._last
        nlp = self.nlp
        wind = self.request.wind.components_m_s
        route = self.field.route_from(float(x0[0]), float(x0[1]),
                                      ground_track(float(x0[2]), nlp.v, *wind))
        if route is None:
            return None
        roll = pursue(LateralState(*map(float, x0)), route[0], route[1], self.M, self.dt,
                      self.lateral, wind)
        res, z, lg, lx = nlp.solve(p, u_prev, nlp.pack(nlp.simulate(x0, roll, wind), roll,
                                                       u_prev))
        self.route_tried += 1
        if not res.success:
            return None
        self.failures = 0
        self._z, self._lam_g, self._lam_x, self._t0 = z, lg, lx, t_s
        return res

    def _route_due(self, x0: Array) -> bool:
        if self.field is None or not ROUTE_CANDIDATE or (self.solves - 1) % ROUTE_EVERY:
            return False
        t = self.request.target
        far = ROUTE_FROM_TURNS * self.request.vehicle.turn_radius_m
        return math.hypot(float(x0[0]) - t.x_m, float(x0[1]) - t.y_m) >= far

    def _route_candidate(self, x0: Array, p: Array, u_prev: float,
                         warm: tuple[HorizonSolution, Array, Array, Array]
                         ) -> tuple[HorizonSolution, Array, Array, Array]:
        """The better of the warm solve and a solve from a guess along the flyable route from
        the current state (same parameters, so the objectives compare); solve times add up."""
        assert self.field is not None
        nlp = self.nlp
        wind = self.request.wind.components_m_s
        track = ground_track(float(x0[2]), nlp.v, *wind)
        route = self.field.route_from(float(x0[0]), float(x0[1]), track)
        if route is None:
            return warm
        roll = pursue(LateralState(*map(float, x0)), route[0], route[1], self.M, self.dt,
                      self.lateral, wind)
        guess = nlp.pack(nlp.simulate(x0, roll, wind), roll, u_prev)
        self.route_tried += 1
        cand = nlp.solve(p, u_prev, guess)
        res, alt = warm[0], cand[0]
        better = alt.success and (not res.success or (
            alt.objective is not None and res.objective is not None
            and alt.objective < res.objective - ROUTE_GAIN))
        kept, other = (cand, res) if better else (warm, alt)
        kept[0].solve_ms += other.solve_ms
        self.route_taken += int(better)
        return kept
