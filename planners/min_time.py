"""The least flight time of the vehicle model from the start to the arrival disc
(docs/formulation.md, planner §3).

The heading lattice's shortest route is an upper bound on the least flight time: its 16 track
directions and two turn shapes per corner make routes 0.07–1.1 % longer than the continuous
optimum on the sweep's maps (3.3 % on seed 12 in wind, whose start the lattice cannot leave in
its own direction), and a flown mission can beat it. This module computes the continuous
optimum, locally: one free-final-time optimal-control problem over the whole mission, started
from a lattice route (which fixes the side each zone is passed on, the homotopy class),

    min T   s.t.  ẋ = f(x, φ_cmd; W)        eq. 24, 28–29 (roll lag τ, wind), RK4, N intervals
                  |φ_cmd| ≤ φ_max            eq. 48
                  x(0) = start, φ(0) = 0
                  ‖p_k − c_j‖ ≥ r_j + r_uav + margin   at every node, eq. 50 (as ‖·‖²/r² ≥ 1)
                  area bounds                eq. 49
                  ‖p_N − target‖ ≤ r_arrive  arrival disc

with dt = T / N. Its solution is flown again (the same RK4, fine sub-steps) and scored by
planners/metrics, so the figures are those of a trajectory the vehicle model flies; the point
(T, disconnection) joins the flyable envelope (docs/formulation.md, planner §3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from planners.casadi_model import IPOPT_QUIET, rk4
from planners.escape import lateral_params
from planners.metrics import mission_metrics
from schemas.messages import MissionMetrics
from schemas.mission import MissionRequest
from simulator.lateral import LateralParams, LateralState, rk4_step

Array = NDArray[np.float64]

NODE_S = 0.25
"""Interval length of the initial guess (the solved T sets the final one)."""
REACH_M = 150.0
"""Zones farther than this from the guess route are left out of the problem."""
SUBSTEPS = 25
"""RK4 sub-steps per interval when the solution is flown again for its metrics."""
MAX_WALL_S = 30.0
"""A guard, not a budget: the solves take 0.7–3.1 s (benchmarks/envelope.py); past this IPOPT
stops and the lattice envelope stands alone."""
SMOOTH = 1e-3
"""Weight of Σ(Δφ_cmd)² (rad²) beside T: picks one of the equal-time bang-bang solutions."""


@dataclass(frozen=True)
class MinTimeFlight:
    """The solved flight: nodes and commands, and the metrics of the re-flown trajectory."""

    t_s: Array
    x_m: Array
    y_m: Array
    psi_rad: Array
    phi_rad: Array
    roll_cmd_rad: Array
    metrics: MissionMetrics
    solver_status: str


def _resample_route(gx: Array, gy: Array, n: int) -> tuple[Array, Array, Array]:
    """n + 1 points equally spaced along the polyline, and the polyline's direction there."""
    seg = np.hypot(np.diff(gx), np.diff(gy))
    keep = np.concatenate([[True], seg > 1e-6])
    gx, gy = gx[keep], gy[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(gx), np.diff(gy)))])
    u = np.linspace(0.0, s[-1], n + 1)
    x, y = np.interp(u, s, gx), np.interp(u, s, gy)
    head = np.unwrap(np.arctan2(np.diff(gy), np.diff(gx)))
    mid = 0.5 * (s[1:] + s[:-1])
    psi = np.interp(u, mid, head)
    return x, y, psi


def fly_min_time(request: MissionRequest, guess_x: Array, guess_y: Array, guess_t_s: float, *,
                 margin_m: float = 2.0, max_iter: int = 400) -> MinTimeFlight | None:
    """Solve the least-time problem from the guess route (start → target polyline, its flight
    time); None when IPOPT does not converge or the re-flown trajectory misses the disc or
    enters a zone."""
    veh = request.vehicle
    v, tau = veh.airspeed_m_s, veh.roll_time_constant_s
    phi_max = math.radians(veh.bank_limit_deg)
    s0 = request.start
    tgt = request.target
    b = request.map.bounds
    n = max(20, math.ceil(guess_t_s / NODE_S))
    gx = np.concatenate([[s0.x_m], np.asarray(guess_x, float), [tgt.x_m]])
    gy = np.concatenate([[s0.y_m], np.asarray(guess_y, float), [tgt.y_m]])
    x_g, y_g, psi_g = _resample_route(gx, gy, n)
    # the start heading is the aircraft's; keep the guess's within ±π of it
    psi0 = math.radians(s0.heading_deg)
    psi_g = psi_g - 2 * math.pi * round((psi_g[0] - psi0) / (2 * math.pi))
    zones = [z for z in request.map.no_fly_zones
             if np.min(np.hypot(x_g - z.x_m, y_g - z.y_m)) < z.radius_m + REACH_M]

    T = ca.SX.sym("T")
    X = ca.SX.sym("X", 4, n + 1)
    U = ca.SX.sym("U", 1, n)
    w_sx = ca.SX(ca.DM(list(request.wind.components_m_s)))
    dt = T / n
    g: list[ca.SX] = [X[:, 0] - ca.DM([s0.x_m, s0.y_m, psi0, 0.0])]
    lbg: list[float] = [0.0] * 4
    ubg: list[float] = [0.0] * 4
    # the n RK4 steps as one mapped function: built once, not n times by operator overloading
    x_s, u_s, h_s = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("h")
    step = ca.Function("rk4", [x_s, u_s, h_s], [rk4(x_s, u_s, h_s, v, tau, w_sx)]).map(n)
    g.append(ca.vec(X[:, 1:] - step(X[:, :n], U, ca.repmat(dt, 1, n))))
    lbg += [0.0] * (4 * n)
    ubg += [0.0] * (4 * n)
    for z in zones:
        r = z.radius_m + veh.safety_radius_m + margin_m
        # only at the nodes whose guess passes within REACH_M of the zone: the solution keeps
        # the guess's side of every zone and stays near it
        near = np.flatnonzero(np.hypot(x_g[1:] - z.x_m, y_g[1:] - z.y_m) < r + REACH_M) + 1
        if near.size:
            idx = near.tolist()
            g.append(ca.vec(((X[0, idx] - z.x_m) ** 2 + (X[1, idx] - z.y_m) ** 2) / r**2))
        lbg += [1.0] * near.size
        ubg += [math.inf] * near.size
    r_arrive = 0.98 * request.planner.arrival_radius_m
    g.append(((X[0, n] - tgt.x_m) ** 2 + (X[1, n] - tgt.y_m) ** 2) / r_arrive**2)
    lbg.append(0.0)
    ubg.append(1.0)
    w = ca.vertcat(T, ca.vec(X), ca.vec(U))
    inf = math.inf
    state_lb = np.tile([b.x_min_m, b.y_min_m, -inf, -phi_max], n + 1)
    state_ub = np.tile([b.x_max_m, b.y_max_m, inf, phi_max], n + 1)
    lbw = np.concatenate([[0.5 * guess_t_s], state_lb, np.full(n, -phi_max)])
    ubw = np.concatenate([[1.5 * guess_t_s], state_ub, np.full(n, phi_max)])
    w0 = np.concatenate([[guess_t_s], np.vstack([x_g, y_g, psi_g, np.zeros(n + 1)]).T.ravel(),
                         np.zeros(n)])
    cost = T + SMOOTH * ca.sumsqr(U[0, 1:] - U[0, :-1])
    opts: dict[str, Any] = {**IPOPT_QUIET, "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6,
                            "ipopt.max_wall_time": MAX_WALL_S}
    solver = ca.nlpsol("least_time", "ipopt", {"x": w, "f": cost, "g": ca.vertcat(*g)}, opts)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=np.array(lbg), ubg=np.array(ubg))
    status = str(solver.stats()["return_status"])
    if not solver.stats()["success"]:
        return None
    wv = np.asarray(sol["x"], dtype=float).ravel()
    t_end = float(wv[0])
    xs = wv[1:1 + 4 * (n + 1)].reshape(n + 1, 4).T
    us = wv[1 + 4 * (n + 1):]
    t, x, y, psi, phi = _reflown(LateralState(*map(float, xs[:, 0])), us, t_end / n,
                                 lateral_params(request), request.wind.components_m_s)
    m = mission_metrics(t, x, y, phi, request)
    if not m.reached or m.nfz_incursions:
        return None
    return MinTimeFlight(t, x, y, psi, phi, us, m, status)


def _reflown(s: LateralState, cmds: Array, dt: float, p: LateralParams,
             wind: tuple[float, float]) -> tuple[Array, Array, Array, Array, Array]:
    """The commands flown by the simulator's RK4 with SUBSTEPS sub-steps per interval."""
    h = dt / SUBSTEPS
    out = [s]
    for u in cmds:
        for _ in range(SUBSTEPS):
            s = rk4_step(s, float(u), h, p, *wind)
            out.append(s)
    a = np.array([(q.x_m, q.y_m, q.psi_rad, q.phi_rad) for q in out], dtype=float)
    t = np.arange(a.shape[0], dtype=float) * h
    return t, a[:, 0], a[:, 1], a[:, 2], a[:, 3]


__all__ = ["MinTimeFlight", "fly_min_time"]
