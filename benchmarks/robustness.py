"""Robustness of the `skytether` planner on missions no tuning has seen (planners/robustness.py).

    python benchmarks/robustness.py [--flights 500] [--first 0] [--processes 2] [--json]
                                    [--out DIR] [--worst 10] [--seeds 3,17,...]
                                    [--set GROUP.FIELD=VALUE ...]

Each seed draws a mission (any area, stations, zone field, start pose, target placement, wind,
weights or AHP judgment, outage bound), which is either refused at admission (the reason is
kept) or flown offline (planner + kinematic vehicle, in-process, as `skytether plan`) and judged
against its own reference, the flyable envelope's objective at the flight's weights. Prints the
goals (arrival, incursions, time outside the area, loops, objective gap distribution), the worst
flights with their seeds, and writes ``DIR/robustness.json`` and a PNG of each worst flight over
its map (``DIR/worst_NN_seed_S.png``). The development seeds start at 0; the held-out set is
``--first 1000000`` (look at it only to judge).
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



def _fly(job: tuple[int, list[str]]) -> dict[str, Any]:
    from planners.ahp import resolve_weights
    from planners.guidance import GuidanceInfeasible
    from planners.robustness import judge, random_mission, reference, refusal_failures
    from planners.trajectory import MissionPlanner, fly_offline
    from planners.trajectory.options import SkytetherOptions, offline_options, with_overrides

    seed, settings = job
    base = offline_options("skytether")
    assert isinstance(base, SkytetherOptions)
    options = with_overrides(base, settings)
    drawn = random_mission(seed)
    req = drawn.request
    w = resolve_weights(req)
    row: dict[str, Any] = {"seed": seed, "tags": list(drawn.tags),
                           "w_target": w.w_target, "request": req.model_dump(mode="json")}
    t0 = time.perf_counter()
    try:
        ref = reference(req)
        row["reference"] = vars(ref)
    except GuidanceInfeasible as exc:
        ref = None
        row["reference"] = None
        row["reference_error"] = str(exc)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        planner = MissionPlanner(req, options)
    except GuidanceInfeasible as exc:
        row.update(outcome="refused", reason=str(exc), ref_s=t_ref,
                   fly_s=time.perf_counter() - t0,
                   failures=list(refusal_failures(str(exc), ref)))
        return row
    run = fly_offline(req, planner=planner)
    m = run.metrics
    j = judge(req, m, run.psi, run.t, ref)
    row.update(
        outcome="flown", metrics=m.model_dump(), gap=j.gap, turn_excess_rad=j.turn_excess_rad,
        failures=list(j.failures), ref_s=t_ref, fly_s=time.perf_counter() - t0,
        captures={"nlp": planner.captures_nlp, "flown": planner.captures_flown},
        track=[[round(float(x), 1), round(float(y), 1)] for x, y in
               zip(run.x[::10], run.y[::10], strict=True)],
    )
    return row


def failures(row: dict[str, Any]) -> list[str]:
    """What is wrong with one row (empty: a good outcome)."""
    return list(row.get("failures", []))


def badness(row: dict[str, Any]) -> tuple[int, float]:
    gap = row.get("gap", 0.0)
    return (len(failures(row)), gap if math.isfinite(gap) else 0.0)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    import numpy as np

    from planners.robustness import GAP_ALL, GAP_GOAL, LOOP_RAD

    flown = [r for r in rows if r["outcome"] == "flown"]
    refused = [r for r in rows if r["outcome"] == "refused"]
    gaps = np.array([r["gap"] for r in flown if math.isfinite(r["gap"])])
    judged = max(1, gaps.size)
    return {
        "flights": len(rows),
        "flown": len(flown),
        "refused": len(refused),
        "refused_although_feasible": sum(1 for r in refused if failures(r)),
        "arrived": sum(1 for r in flown if r["metrics"]["reached"]),
        "incursions": sum(r["metrics"]["nfz_incursions"] for r in flown),
        "flights_outside_area": sum(1 for r in flown if r["metrics"]["outside_area_s"] > 0),
        "outside_area_s": round(sum(r["metrics"]["outside_area_s"] for r in flown), 2),
        "loops": sum(1 for r in flown if math.isfinite(r["turn_excess_rad"])
                     and r["turn_excess_rad"] > LOOP_RAD),
        "fallbacks": sum(r["metrics"]["fallbacks"] for r in flown),
        "judged": int(gaps.size),
        "within_15pct": round(float((gaps <= GAP_GOAL).sum()) / judged, 4),
        "within_30pct": round(float((gaps <= GAP_ALL).sum()) / judged, 4),
        "gap_p50": round(float(np.median(gaps)), 4) if gaps.size else None,
        "gap_p90": round(float(np.percentile(gaps, 90)), 4) if gaps.size else None,
        "gap_p99": round(float(np.percentile(gaps, 99)), 4) if gaps.size else None,
        "gap_max": round(float(gaps.max()), 4) if gaps.size else None,
        "no_reference": sum(1 for r in flown if r.get("reference") is None),
    }


def plot_flight(path: Path, row: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from schemas.mission import MissionRequest
    from services.cli.plan_cmd import _axes_map

    req = MissionRequest.model_validate(row["request"])
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    _axes_map(ax, req)
    b = req.map.bounds
    ax.plot([b.x_min_m, b.x_max_m, b.x_max_m, b.x_min_m, b.x_min_m],
            [b.y_min_m, b.y_min_m, b.y_max_m, b.y_max_m, b.y_min_m], "k-", lw=0.8)
    h = math.radians(req.start.heading_deg)
    ax.annotate("", xy=(req.start.x_m + 60 * math.cos(h), req.start.y_m + 60 * math.sin(h)),
                xytext=(req.start.x_m, req.start.y_m), arrowprops={"arrowstyle": "->"})
    if row.get("track"):
        tr = np.array(row["track"])
        ax.plot(tr[:, 0], tr[:, 1], "tab:blue", lw=1.4)
    ref = row.get("reference") or {}
    what = "; ".join(failures(row)) or "ok"
    gap = row.get("gap", math.nan)
    ax.set_title(f"seed {row['seed']}: {row['outcome']}, {what}\nW_o1={row['w_target']:.2f}, "
                 f"gap {gap:+.1%}, ref {ref.get('objective_s', math.nan):.1f} s "
                 f"({ref.get('source', '-')})\n{' '.join(row['tags'])}", fontsize=8)
    pad = 150
    xs = [b.x_min_m, b.x_max_m] + ([float(np.min(tr[:, 0])), float(np.max(tr[:, 0]))]
                                   if row.get("track") else [])
    ys = [b.y_min_m, b.y_max_m] + ([float(np.min(tr[:, 1])), float(np.max(tr[:, 1]))]
                                   if row.get("track") else [])
    ax.set_xlim(min(xs) - pad / 3, max(xs) + pad / 3)
    ax.set_ylim(min(ys) - pad / 3, max(ys) + pad / 3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)


def main() -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=500)
    ap.add_argument("--first", type=int, default=0, help="first seed (held-out set: 1000000)")
    ap.add_argument("--seeds", help="comma-separated seeds instead of --first/--flights")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.FIELD=VALUE",
                    help="a skytether planner setting (planners/trajectory/options.py); "
                         "repeatable")
    ap.add_argument("--worst", type=int, default=10)
    ap.add_argument("--out", default="out/robustness")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = ([int(s) for s in args.seeds.split(",")] if args.seeds
             else list(range(args.first, args.first + args.flights)))
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    with get_context("spawn").Pool(max(1, args.processes)) as pool:
        for row in tqdm(pool.imap_unordered(_fly, [(s, args.set) for s in seeds], chunksize=1),
                        total=len(seeds),
                        desc="robustness"):
            rows.append(row)
    rows.sort(key=lambda r: r["seed"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    goals = summary(rows)
    goals["wall_s"] = round(time.perf_counter() - t0, 1)
    worst = sorted(rows, key=badness, reverse=True)[: args.worst]
    for p in out.glob("worst_*.png"):
        p.unlink()
    for i, r in enumerate(worst):
        plot_flight(out / f"worst_{i:02d}_seed_{r['seed']}.png", r)
    goals["worst"] = [{"seed": r["seed"], "outcome": r["outcome"], "failures": failures(r),
                       "gap": r.get("gap"), "tags": r["tags"]} for r in worst]
    (out / "robustness.json").write_text(json.dumps(
        {"goals": goals, "rows": [{k: v for k, v in r.items() if k != "track"} for r in rows]},
        indent=1, default=float))
    if args.json:
        print(json.dumps(goals, indent=2, default=float))
        return 0
    for k, v in goals.items():
        if k != "worst":
            print(f"{k:<28}{v}")
    print(f"\nworst {len(worst)} (PNGs in {out}):")
    for r in worst:
        gap = r.get("gap", math.nan)
        print(f"  seed {r['seed']:>7}  {r['outcome']:<8} gap {gap:+7.1%}  "
              f"{'; '.join(failures(r)) or 'ok':<40} {' '.join(r['tags'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
