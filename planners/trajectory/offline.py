"""fly_offline: the planner and the kinematic vehicle of simulator/lateral.py, in-process.

The vehicle is integrated with RK4 at ``SIM_STEP_S`` (100 Hz) under the request's steady wind
(turbulence is not simulated offline); the planner replans every ``planner.replan_period_s``
from the simulated state (skipping the solve while the aircraft is on its plan, where the
preset's ``ReplanOptions`` allow it). The run ends at arrival (segment test, cannot be
overflown) or at ``planner.time_limit_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planners.escape import lateral_params
from planners.metrics import mission_metrics
from planners.trajectory.base import Array
from planners.trajectory.options import offline_options
from planners.trajectory.planner import MissionPlanner
from schemas.messages import MissionMetrics, SolveStats
from schemas.mission import MissionRequest
from simulator.lateral import rk4_step, start_state

SIM_STEP_S = 0.01


@dataclass
class OfflineRun:
    """A flown mission: samples at 100 Hz, every solve's stats, and the metrics."""

    t: Array
    x: Array
    y: Array
    psi: Array
    phi: Array
    roll_cmd: Array
    metrics: MissionMetrics
    solves: list[SolveStats] = field(default_factory=list)
    plan_starts: list[float] = field(default_factory=list)


def _segment_hits(x0: float, y0: float, x1: float, y1: float, tx: float, ty: float,
                  r: float) -> bool:
    dx, dy = x1 - x0, y1 - y0
    L2 = dx * dx + dy * dy
    u = 0.0 if L2 == 0 else max(0.0, min(1.0, ((tx - x0) * dx + (ty - y0) * dy) / L2))
    return math.hypot(x0 + u * dx - tx, y0 + u * dy - ty) <= r


def fly_offline(request: MissionRequest,
                progress: Callable[[float, float], None] | None = None,
                planner: MissionPlanner | None = None) -> OfflineRun:
    """Fly one mission; ``progress(t_s, remaining_m)`` is called after every replan."""
    planner = planner or MissionPlanner(request, offline_options(request.planner.preset))
    params = lateral_params(request)
    wx, wy = request.wind.components_m_s
    ps = request.planner
    tx, ty, r_arr = request.target.x_m, request.target.y_m, ps.arrival_radius_m
    s = start_state(request.start)
    steps_per_plan = max(1, round(ps.replan_period_s / SIM_STEP_S))
    n_max = math.ceil(ps.time_limit_s / SIM_STEP_S)
    t_l, x_l, y_l, psi_l, phi_l, cmd_l = [0.0], [s.x_m], [s.y_m], [s.psi_rad], [s.phi_rad], []
    solves: list[SolveStats] = []
    starts: list[float] = []
    i = 0
    done = False
    out = None
    while i < n_max and not done:
        t = i * SIM_STEP_S
        if out is None or not planner.on_plan(s, t):
            out = planner.plan(s, t)
            solves.append(out.stats)
            starts.append(t)
        for _ in range(steps_per_plan):
            t = i * SIM_STEP_S
            cmd = out.roll_cmd_rad(t)
            s_new = rk4_step(s, cmd, SIM_STEP_S, params, wx, wy)
            i += 1
            cmd_l.append(cmd)
            t_l.append(i * SIM_STEP_S)
            x_l.append(s_new.x_m)
            y_l.append(s_new.y_m)
            psi_l.append(s_new.psi_rad)
            phi_l.append(s_new.phi_rad)
            hit = _segment_hits(s.x_m, s.y_m, s_new.x_m, s_new.y_m, tx, ty, r_arr)
            s = s_new
            if hit or i >= n_max:
                done = True
                break
        if progress is not None:
            progress(i * SIM_STEP_S, math.hypot(s.x_m - tx, s.y_m - ty))
    cmd_l.append(cmd_l[-1] if cmd_l else 0.0)
    t_a, x_a, y_a = np.array(t_l), np.array(x_l), np.array(y_l)
    phi_a = np.array(phi_l)
    metrics = mission_metrics(
        t_a, x_a, y_a, phi_a, request,
        solve_ms=[st.solve_ms for st in solves],
        fallbacks=sum(1 for st in solves if st.fallback),
    )
    return OfflineRun(t_a, x_a, y_a, np.array(psi_l), phi_a, np.array(cmd_l), metrics,
                      solves, starts)
