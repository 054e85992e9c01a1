"""The flyable envelope's shortest end: lattice route against the least-time flight.

    python benchmarks/envelope.py [--maps 20] [--processes 2] [--json]

For the sweep's map/wind pairs (the default map and ``--maps`` seeded maps × {no wind, 10 m/s at
60°}): the lattice's shortest route and the continuous least-time flight (planners/min_time.py)
with their disconnection, and the least-time solve's wall time. Prints a table, or JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _pair(job: tuple[int, str]) -> dict[str, Any]:
    from planners.heading_lattice import flyable_envelope, least_time_flight
    from planners.scenarios import default_mission
    from schemas.mission import WindSpec
    from services.cli.plan_cmd import PAPER_WIND, STEPS, _with

    seed, wname = job
    wind = WindSpec() if wname == "no_wind" else PAPER_WIND
    req = _with(default_mission(seed), weights=STEPS[2], wind=wind, preset="skytether")
    lattice = flyable_envelope(req, least_time=False)  # also builds the cached lattice
    first = min(lattice.points, key=lambda p: p.flight_time_s)
    t0 = time.perf_counter()
    best = least_time_flight(req)
    solve_s = time.perf_counter() - t0
    row: dict[str, Any] = {
        "seed": seed, "wind": wname,
        "lattice_shortest_s": first.flight_time_s,
        "lattice_shortest_disconnection_s": first.disconnection_time_s,
        "least_time_s": None, "least_time_disconnection_s": None,
        "least_time_min_clearance_m": None, "least_time_solve_s": solve_s,
    }
    if best is not None:
        row.update(least_time_s=best.metrics.flight_time_s,
                   least_time_disconnection_s=best.metrics.disconnection_time_s,
                   least_time_min_clearance_m=best.metrics.min_nfz_clearance_m)
    return row


def main() -> int:
    from planners.scenarios import DEFAULT_SEED

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=20, help="seeded maps besides the default map")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = [DEFAULT_SEED, *[s for s in range(1, args.maps + 2) if s != DEFAULT_SEED][:args.maps]]
    jobs = [(s, w) for s in seeds for w in ("no_wind", "wind_10_at_60")]
    with get_context("spawn").Pool(max(1, args.processes)) as pool:
        rows = pool.map(_pair, jobs, chunksize=1)
    solved = [r for r in rows if r["least_time_s"] is not None]
    gain = [r["lattice_shortest_s"] - r["least_time_s"] for r in solved]
    summary = {
        "pairs": len(rows), "least_time_solved": len(solved),
        "faster_than_lattice_s": {"min": min(gain, default=None), "median":
                                  statistics.median(gain) if gain else None,
                                  "max": max(gain, default=None)},
        "least_time_solve_s": {"median": statistics.median(r["least_time_solve_s"] for r in rows),
                               "max": max(r["least_time_solve_s"] for r in rows)},
        "min_clearance_m": min((r["least_time_min_clearance_m"] for r in solved), default=None),
        "rows": rows,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{'seed':>4} {'wind':14} {'lattice s':>9} {'D s':>6} {'least s':>8} {'D s':>6} "
          f"{'solve s':>7}")
    for r in rows:
        lt = f"{r['least_time_s']:8.2f} {r['least_time_disconnection_s']:6.2f}" if (
            r["least_time_s"] is not None) else f"{'failed':>8} {'':6}"
        print(f"{r['seed']:4d} {r['wind']:14} {r['lattice_shortest_s']:9.2f} "
              f"{r['lattice_shortest_disconnection_s']:6.2f} {lt} {r['least_time_solve_s']:7.2f}")
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
