"""What every horizon NLP returns, and the IPOPT plumbing they share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

SUCCESS = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
SQP_ACCEPTS_MAX_ITER = False
"""Real-time iteration: an SQP iterate at the iteration cap is used (constraints are checked
by the planner before a plan is accepted)."""
BUDGET = frozenset({"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})


@dataclass
class HorizonSolution:
    """States [x, y, ψ, φ] at the M + 1 nodes, the roll command held over each interval."""

    states: Array
    roll_cmd: Array
    dt_s: float
    status: str
    success: bool
    iterations: int
    solve_ms: float
    objective: float | None


def solver_stats(solver: ca.Function) -> tuple[str, bool, int, float]:
    """(return status, success, iterations, wall time in ms) of the last call."""
    st: dict[str, Any] = solver.stats()
    status = str(st.get("return_status", "unknown"))
    if "iter_count" not in st and "iterations" in st:  # sqpmethod
        st["iter_count"] = len(st["iterations"].get("obj", [])) if isinstance(
            st["iterations"], dict) else 0
    if status == "Maximum_Iterations_Exceeded" and st.get("unified_return_status") is not None \
            and SQP_ACCEPTS_MAX_ITER:
        return status, True, int(st.get("iter_count", 0) or 0), float(
            st.get("t_wall_total", 0.0) or 0.0) * 1e3
    ok = bool(st.get("success", False)) or status in SUCCESS
    iters = int(st.get("iter_count", 0) or 0)
    wall = float(st.get("t_wall_total", 0.0) or 0.0) * 1e3
    return status, ok and status not in BUDGET, iters, wall


def ipopt_options(budget_s: float, max_iter: int, warm: bool, tol: float = 1e-4,
                  acceptable_tol: float = 1e-2, acceptable_iter: int = 3) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "expand": True,
        "print_time": False,
        "record_time": True,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter,
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": acceptable_tol,
        "ipopt.acceptable_iter": acceptable_iter,
        "ipopt.max_wall_time": budget_s,
        "ipopt.max_cpu_time": budget_s,
        "ipopt.linear_solver": "mumps",
        # MUMPS' own scaling/permutation: same iterates here, ~10 % less time per solve
        "ipopt.mumps_permuting_scaling": 0,
        "ipopt.mumps_scaling": 0,
    }
    if warm:
        opts.update({
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_init": 1e-3,
        })
    return opts
