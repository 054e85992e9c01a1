"""Sweep of the `skytether` preset over seeded maps against its goals, in parallel processes.

    python benchmarks/sweep.py [--maps 20] [--processes 2] [--json] [--out FILE] [--paper-steps 3]
                               [--set GROUP.FIELD=VALUE ...]

The cases of `skytether reproduce tables` (by default without the slow `paper` preset): the
default map and ``--maps`` seeded maps × Steps 1–3 × {no wind, 10 m/s at 60°}; ``--paper-steps``
adds the `paper` preset at those steps and the goal "better than paper where both arrive".
Prints the goals (docs/benchmarks.md; arrival, incursions, undefined commands, trend, envelope
gaps, Step 3 against the shortest flyable path) and every `skytether` case that did not arrive
or lies more than 15 % above the lower envelope.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _case(job: tuple[int, str, int, str, list[str]]) -> dict[str, Any]:
    from planners.scenarios import default_mission
    from planners.trajectory.options import SkytetherOptions, offline_options, with_overrides
    from schemas.mission import WindSpec
    from services.cli.common import CliError
    from services.cli.plan_cmd import (
        PAPER_BUDGET_S,
        PAPER_TIME_LIMIT_S,
        PAPER_WIND,
        STEPS,
        _with,
        envelope_for,
        flyable_envelope_for,
        run_mission,
    )

    seed, wname, si, preset, settings = job
    wind = WindSpec() if wname == "no_wind" else PAPER_WIND
    w = STEPS[si]
    req = _with(default_mission(seed), weights=w, wind=wind, preset=preset)
    if preset == "paper":  # as `reproduce tables` flies it
        req.planner.solve_budget_s = PAPER_BUDGET_S
        req.planner.time_limit_s = PAPER_TIME_LIMIT_S
    env = envelope_for(req)
    try:
        fly = flyable_envelope_for(req)
    except CliError:  # reported as NaN (not judged) instead of ending the sweep
        fly = None
    base = offline_options("skytether")
    assert isinstance(base, SkytetherOptions)
    run = run_mission(req, bar=False, options=(with_overrides(base, settings)
                                               if preset == "skytether" else None))
    m = run.metrics
    return {
        "seed": seed, "wind": wname, "preset": preset, "step": si + 1, "w_target": w[0],
        "metrics": m.model_dump(),
        "envelope_disconnection_s": env.disconnection_at(m.flight_time_s),
        "envelope_shortest_s": env.shortest_flight_s,
        "flyable_disconnection_s": (fly.disconnection_at(m.flight_time_s) if fly is not None
                                    else math.nan),
        "flyable_shortest_s": fly.shortest_flight_s if fly is not None else math.nan,
        "undefined_commands": int(sum(1 for c in run.roll_cmd if not math.isfinite(float(c)))),
    }


def main() -> int:
    from planners.scenarios import DEFAULT_SEED
    from planners.trajectory.tables import ENVELOPE_TOL, Case, summarise

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=20, help="seeded maps besides the default map")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", help="write every case as JSON here")
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.FIELD=VALUE",
                    help="a skytether planner setting (planners/trajectory/options.py), e.g. "
                         "guidance.bank_fraction=0.95; repeatable")
    ap.add_argument("--paper-steps", default="",
                    help="also fly the `paper` preset at these steps, e.g. 3 or 1,2,3 (slow: "
                         "~1 min per case), for the goal 'better than paper where both arrive'")
    args = ap.parse_args()
    seeds = [DEFAULT_SEED, *[s for s in range(1, args.maps + 2) if s != DEFAULT_SEED][:args.maps]]
    winds = ("no_wind", "wind_10_at_60")
    jobs = [(s, w, si, "skytether", args.set) for s in seeds for w in winds for si in range(3)]
    paper_steps = [int(x) - 1 for x in args.paper_steps.split(",") if x.strip()]
    jobs += [(s, w, si, "paper", []) for s in seeds for w in winds for si in paper_steps]
    t0 = time.perf_counter()
    with get_context("spawn").Pool(max(1, args.processes)) as pool:
        rows = pool.map(_case, jobs, chunksize=1)
    cases = [Case(**r) for r in rows]
    goals = summarise(cases, {}, {}, DEFAULT_SEED)["goals"]
    if not paper_steps:
        goals = {k: v for k, v in goals.items() if not k.startswith(("paper", "better"))}
    goals["wall_s"] = round(time.perf_counter() - t0, 1)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1, default=float))
    if args.json:
        print(json.dumps(goals, indent=2, default=float))
        return 0
    for k, v in goals.items():
        print(f"{k:<44}{v:.4g}" if isinstance(v, float) else f"{k:<44}{v}")
    print("\ncases not arrived or > 15 % above an envelope (heading-free / flyable):")
    for c in cases:
        if c.preset == "skytether" and (not c.ok or c.envelope_gap > ENVELOPE_TOL
                                        or c.flyable_gap > ENVELOPE_TOL):
            m = c.metrics
            print(f"  seed {c.seed:3d} {c.wind:14s} step {c.step}: reached {m['reached']}, "
                  f"flight {m['flight_time_s']:.1f} s, disconnection "
                  f"{m['disconnection_time_s']:.1f} s, envelope {c.envelope_disconnection_s:.1f} s"
                  f" ({c.envelope_gap:+.0%}) / {c.flyable_disconnection_s:.1f} s "
                  f"({c.flyable_gap:+.0%}), fallbacks {m['fallbacks']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
