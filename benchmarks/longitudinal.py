"""Longitudinal controller speed (docs/formulation.md longitudinal §5). Prints a table, or with
--json one JSON object.

1. One MPC step — measured state in, applied input out, the Python call included (observer,
   target, condensed QP update, DAQP solve, warm start) — at Np = 10, 30, 50, in closed loop on
   the plant model over the step, sine, wind and gust scenarios (realistic active sets).
2. One LQR step, for comparison.
3. ``simulator.aircraft.Aircraft``: wall time per 0.05 s vehicle step (what the vehicle service
   calls at 20 Hz), with the MPC and with the LQR, at the paper's 23.15 m/s (Froude-scaled GTM)
   through 30° turns in moderate turbulence.
4. ``--solvers``: the same condensed Np = 10 QPs (recorded along the step scenario) solved by
   DAQP directly (with and without a reused workspace) and through CasADi's conic interface
   (daqp, qpoases, osqp, proxqp plugins) — the measurement behind the solver choice.

    .venv/bin/python benchmarks/longitudinal.py [--json] [--repeat 3] [--solvers]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tqdm import tqdm  # noqa: E402

from simulator.aircraft import Aircraft  # noqa: E402
from simulator.control.experiments import SCENARIOS, ControllerName, experiment  # noqa: E402

VEHICLE_STEP_S = 0.05


def controller_steps(controller: ControllerName, horizon: int, repeat: int) -> list[float]:
    samples: list[float] = []
    for _ in range(repeat):
        for sc in SCENARIOS:
            tr = experiment(sc, (controller,), horizon=horizon, clock=time.perf_counter)
            samples.extend(tr[controller].step_s[5:])  # skip the cold first steps
    return samples


def aircraft_steps(controller: ControllerName, seconds: float) -> list[float]:
    ac = Aircraft(controller=controller, turbulence="moderate", seed=1, wind=(4.0, -2.0))
    out: list[float] = []
    n = round(seconds / VEHICLE_STEP_S)
    for k in range(n):
        t = k * VEHICLE_STEP_S
        phi = math.radians(30.0) * math.copysign(1.0, math.sin(2 * math.pi * t / 40.0))
        t0 = time.perf_counter()
        ac.step(phi if t > 5.0 else 0.0, VEHICLE_STEP_S)
        out.append(time.perf_counter() - t0)
    return out


def solver_comparison() -> dict[str, dict[str, float]]:
    """Per-solve wall time of the recorded QPs of one step-scenario run, by solver path."""
    import casadi as ca
    import daqp

    from simulator.control.experiments import run, scenario
    from simulator.control.model import linear_model, trim
    from simulator.control.mpc import MpcController
    from simulator.gtm import GtmParams

    recorded: list[dict[str, np.ndarray]] = []

    class Recorder:
        def __init__(self, model: daqp.Model) -> None:
            self.model = model

        def update(self, **kw: np.ndarray) -> int:
            recorded.append({k: np.array(v) for k, v in kw.items()})
            return int(self.model.update(**kw))

        def solve(self) -> tuple[np.ndarray, float, int, dict[str, float]]:
            return self.model.solve()

    class RecordingMpc(MpcController):
        def reset(self, u0: np.ndarray | None = None) -> None:
            super().reset(u0)
            self._qp = Recorder(self._qp)

    p = GtmParams()
    lin = linear_model(p, "plant")
    mpc = RecordingMpc(lin)
    run(mpc, scenario("step"), p, trim(p, "plant"), lin.dt_s)
    H, A, sense = mpc._H, mpc._A, mpc._sense
    qps = recorded[10:]
    out: dict[str, dict[str, float]] = {}

    def timed(name: str, solve: Callable[[dict[str, np.ndarray]], object]) -> None:
        ts = []
        for d in qps:
            t0 = time.perf_counter()
            solve(d)
            ts.append(time.perf_counter() - t0)
        out[name] = stats(ts)

    timed("daqp.solve", lambda d: daqp.solve(H, d["f"], A, d["bupper"], d["blower"], sense))
    ws = daqp.Model()
    ws.setup(H, qps[0]["f"], A, qps[0]["bupper"], qps[0]["blower"], sense)

    def warm(d: dict[str, np.ndarray]) -> None:
        ws.update(f=d["f"], bupper=d["bupper"], blower=d["blower"])
        ws.solve()

    timed("daqp.Model update+solve", warm)
    n = H.shape[0]
    Hd, Ad = ca.DM(H), ca.DM(np.vstack([np.eye(n), A]))
    plugins: dict[str, dict[str, Any]] = {
        "daqp": {}, "qpoases": {"printLevel": "none"}, "osqp": {"osqp": {"verbose": False}},
        "proxqp": {},
    }  # fmt: skip
    for name, opts in plugins.items():
        solver = ca.conic("qp", name, {"h": Hd.sparsity(), "a": Ad.sparsity()},
                          {**opts, "error_on_fail": False})  # fmt: skip

        def through_casadi(d: dict[str, np.ndarray], s: Any = solver) -> None:
            s(h=Hd, g=d["f"], a=Ad, lba=d["blower"], uba=d["bupper"])

        timed(f"casadi conic {name}", through_casadi)
    return out


def stats(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
            "n": int(a.size)}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=3, help="runs of every scenario per horizon")
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated aircraft seconds")
    ap.add_argument("--solvers", action="store_true", help="also compare QP solver paths")
    args = ap.parse_args()
    res: dict[str, Any] = {}
    jobs: list[tuple[str, ControllerName, int]] = [
        ("np10", "mpc", 10), ("np30", "mpc", 30), ("np50", "mpc", 50), ("lqr", "lqr", 10)]
    for key, ctrl, n in tqdm(jobs, desc="controllers", disable=args.json):
        res[key] = stats(controller_steps(ctrl, n, args.repeat))
    aircraft: tuple[ControllerName, ...] = ("mpc", "lqr")
    for ctrl in tqdm(aircraft, desc="aircraft", disable=args.json):
        s = stats(aircraft_steps(ctrl, args.seconds))
        s["us_per_simulated_s"] = s["median_us"] / VEHICLE_STEP_S
        res[f"aircraft_{ctrl}"] = s
    if args.solvers:  # qpOASES prints a banner from C: keep stdout clean for --json
        sys.stdout.flush()
        saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            res["solvers"] = solver_comparison()
        finally:
            os.dup2(saved, 1)
            os.close(devnull)
            os.close(saved)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"{'what':<40}{'median µs':>12}{'p99 µs':>12}{'samples':>10}")
    names = {"np10": "MPC step, Np = 10", "np30": "MPC step, Np = 30", "np50": "MPC step, Np = 50",
             "lqr": "LQR step",
             "aircraft_mpc": "Aircraft.step(0.05 s), MPC",
             "aircraft_lqr": "Aircraft.step(0.05 s), LQR"}  # fmt: skip
    for k, v in res.items():
        if k in names:
            print(f"{names[k]:<40}{v['median_us']:>12.1f}{v['p99_us']:>12.1f}{v['n']:>10}")
    for c in ("mpc", "lqr"):
        ms = res[f"aircraft_{c}"]["us_per_simulated_s"] / 1000.0
        print(f"aircraft with {c}: {ms:.2f} ms of CPU per simulated second "
              f"({20 * ms:.0f} ms/s for 20 aircraft)")  # fmt: skip
    if args.solvers:
        print(f"\n{'QP solve only (Np = 10, condensed)':<40}{'median µs':>12}{'p99 µs':>12}")
        for k, v in res["solvers"].items():
            print(f"{k:<40}{v['median_us']:>12.1f}{v['p99_us']:>12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
