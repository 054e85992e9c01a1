"""Planner speed on the default mission at Step 1: build, cold and warm solves.

    .venv/bin/python benchmarks/planner.py [--json] [--preset skytether|paper]
        [--solver ipopt|fatrop|sqpmethod:qrqp|sqpmethod:osqp] [--builds 3]

Prints a table, or with --json {"warm_ms": {"p50", "p99", "max"}, "cold_ms", "build_s" (a fresh
process), "build_new_map_s" (a new map, the NLP already built), "wall_over_flight", ...}. Solve
times are CasADi's t_wall_total of each solve; "warm" are all solves of one flown mission after
the first; wall_over_flight is the wall time of the whole offline mission (planner + 100 Hz
vehicle, build excluded) over its flight time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planners import guidance, heading_lattice
from planners.metrics import percentiles
from planners.scenarios import default_mission
from planners.trajectory import MissionPlanner, fly_offline, horizon_nlp
from planners.trajectory.options import NlpOptions, SkytetherOptions, default_options
from simulator.lateral import start_state


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--preset", default="skytether", choices=("skytether", "paper"))
    ap.add_argument("--solver", default="ipopt", help="skytether preset only")
    ap.add_argument("--builds", type=int, default=3)
    ap.add_argument("--budget", type=float, default=None, help="solve budget (s)")
    args = ap.parse_args()
    req = default_mission()
    req.planner.preset = args.preset
    options = (SkytetherOptions(nlp=NlpOptions(solver=args.solver)) if args.preset == "skytether"
               else default_options("paper"))
    if args.budget is not None:
        req.planner.solve_budget_s = args.budget
    builds, map_builds, shared_builds, colds = [], [], [], []
    planner = None
    try:
        for _ in range(max(1, args.builds)):
            horizon_nlp.NLPS.clear()  # a fresh process: NLP and lattices built
            guidance.LATTICES.clear()
            heading_lattice.HEADING_LATTICES.clear()
            t0 = time.perf_counter()
            planner = MissionPlanner(req, options)
            builds.append(time.perf_counter() - t0)
            guidance.LATTICES.clear()  # a map never seen: the lattices built, the NLP shared
            heading_lattice.HEADING_LATTICES.clear()
            t0 = time.perf_counter()
            planner = MissionPlanner(req, options)
            map_builds.append(time.perf_counter() - t0)
            t0 = time.perf_counter()  # another mission on the same map: all shared
            planner = MissionPlanner(req, options)
            shared_builds.append(time.perf_counter() - t0)
            s = start_state(req.start)
            out = planner.plan(s, 0.0)
            colds.append(out.stats.solve_ms)
        assert planner is not None
        planner = MissionPlanner(req, options)
        t0 = time.perf_counter()
        run = fly_offline(req, planner=planner)
        wall = time.perf_counter() - t0
    except Exception as exc:  # report a solver that cannot handle the problem
        doc = {"preset": args.preset, "solver": args.solver, "error": str(exc).splitlines()[0]}
        print(json.dumps(doc, indent=2) if args.json else f"{args.solver}: {doc['error']}")
        return 1
    warm = [st.solve_ms for st in run.solves[1:]]
    m = run.metrics
    doc = {
        "preset": args.preset,
        "solver": args.solver,
        "warm_ms": {k: v for k, v in percentiles(warm).items() if k in ("p50", "p99", "max")},
        "warm_p90_ms": percentiles(warm).get("p90"),
        "cold_ms": statistics.median(colds),
        "build_s": statistics.median(builds),
        "build_new_map_s": statistics.median(map_builds),
        "build_shared_s": statistics.median(shared_builds),
        "wall_over_flight": wall / max(m.flight_time_s, 1e-9),
        "wall_s": wall,
        "solves": m.solves,
        "fallbacks": m.fallbacks,
        "deadline_misses": planner.deadline_misses_total,
        "reached": m.reached,
        "flight_time_s": m.flight_time_s,
        "disconnection_time_s": m.disconnection_time_s,
        "nfz_incursions": m.nfz_incursions,
        "stations": len(req.map.base_stations),
        "zones": len(req.map.no_fly_zones),
    }
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"{'preset / solver':<26}{args.preset} / {args.solver}")
        print(f"{'build (median)':<26}{doc['build_s']:.2f} s (a new map, NLP built: "
              f"{doc['build_new_map_s']:.2f} s; same map again: "
              f"{doc['build_shared_s'] * 1e3:.0f} ms)")
        print(f"{'cold solve (median)':<26}{doc['cold_ms']:.1f} ms")
        w = doc["warm_ms"]
        print(f"{'warm p50 / p99 / max':<26}{w['p50']:.1f} / {w['p99']:.1f} / {w['max']:.1f} ms")
        print(f"{'wall / flight time':<26}{doc['wall_over_flight']:.3f}")
        print(f"{'solves / fallbacks':<26}{m.solves} / {m.fallbacks}")
        print(f"{'reached / incursions':<26}{m.reached} / {m.nfz_incursions}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
