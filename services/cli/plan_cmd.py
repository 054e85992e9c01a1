"""``skytether plan`` / ``skytether pareto`` / ``skytether reproduce tables``.

One mission flown offline (the planner plus the kinematic vehicle of simulator/, in-process,
no bus), its metrics, the trade-off against the graph lower envelope, and the paper's Steps 1–3.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from planners.ahp import resolve_weights
from planners.guidance import Envelope, GuidanceInfeasible, lower_envelope
from planners.scenarios import DEFAULT_SEED, default_mission
from planners.trajectory import MissionPlanner, OfflineRun, fly_offline
from planners.trajectory.options import PresetOptions, offline_options
from schemas.mission import AhpJudgment, MissionRequest, ObjectiveWeights, WindSpec
from services.cli.common import CliError, describe, handles_errors, load_model, print_json

STEPS: tuple[tuple[float, float], ...] = ((0.1, 0.9), (0.3, 0.7), (0.99, 0.01))
"""The paper's Table 2 (W_o1, W_o2)."""
STEP_STYLES = (("tab:blue", "-."), ("hotpink", "--"), ("black", "-"))
"""Table 2 line types: blue dash-dot, pink dashed, black solid."""
PAPER_TABLE3 = {"disconnection_s": (13.9, 27.25, 32.6), "flight_s": (59.1, 57.6, 57.2)}
PAPER_TABLE4 = {"disconnection_s": (23.9, 30.5, 31.25), "flight_s": (70.6, 69.0, 68.7)}
PAPER_WIND = WindSpec(speed_m_s=10.0, towards_deg=60.0)
JSON_KEYS = ("reached", "flight_time_s", "disconnection_time_s", "longest_outage_s",
             "path_length_m", "min_nfz_clearance_m", "nfz_incursions", "outside_area_s", "solves",
             "solve_ms", "fallbacks")


# -- argument parsing -------------------------------------------------------------------------
def parse_weights(text: str) -> ObjectiveWeights:
    parts = text.split(",")
    try:
        a, b = (float(p) for p in parts)
    except ValueError:
        raise CliError(f"--weights: expected W_O1,W_O2 such as 0.1,0.9, got {text!r}") from None
    try:
        return ObjectiveWeights(w_target=a, w_connectivity=b)
    except ValidationError as exc:
        raise CliError(f"--weights: {describe(exc)}") from None


def parse_wind(text: str) -> WindSpec:
    try:
        speed, _, towards = text.partition("@")
        spec = {"speed_m_s": float(speed), "towards_deg": float(towards or 0.0)}
    except ValueError:
        raise CliError(f"--wind: expected SPEED@DEG such as 10@60, got {text!r}") from None
    try:
        return WindSpec(**spec)
    except ValidationError as exc:
        raise CliError(f"--wind: {describe(exc)}") from None


def request_from_args(args: argparse.Namespace) -> MissionRequest:
    """The mission of ``args``: a file or the default mission, with the overrides applied."""
    if getattr(args, "mission", None):
        if args.seed is not None:
            raise CliError("--seed: only applies to the built-in default mission (no MISSION.json)")
        req = load_model(args.mission, MissionRequest)
    else:
        req = default_mission(DEFAULT_SEED if args.seed is None else args.seed)
    data = req.model_dump()
    if getattr(args, "weights", None) and getattr(args, "ahp", None) is not None:
        raise CliError("--ahp: give either --weights or --ahp, not both")
    if getattr(args, "weights", None):
        data["weights"] = parse_weights(args.weights).model_dump()
        data["ahp"] = None
    if getattr(args, "ahp", None) is not None:
        try:
            data["ahp"] = AhpJudgment(dh_over_bsh=args.ahp).model_dump()
        except ValidationError as exc:
            raise CliError(f"--ahp: {describe(exc)}") from None
        data["weights"] = None
    if getattr(args, "wind", None):
        data["wind"] = parse_wind(args.wind).model_dump()
    if getattr(args, "preset", None):
        data["planner"]["preset"] = args.preset
    if getattr(args, "max_outage", None) is not None:
        data["planner"]["max_outage_s"] = args.max_outage
    try:
        return MissionRequest.model_validate(data)
    except ValidationError as exc:
        raise CliError(describe(exc)) from None


# -- running ----------------------------------------------------------------------------------
def run_mission(req: MissionRequest, *, bar: bool = True, desc: str = "flying",
                options: PresetOptions | None = None) -> OfflineRun:
    """Fly one mission with a tqdm bar over the distance to the target (the preset's default
    options unless ``options``)."""
    from tqdm import tqdm

    d0 = math.hypot(req.target.x_m - req.start.x_m, req.target.y_m - req.start.y_m)
    try:
        planner = MissionPlanner(req, options if options is not None
                                 else offline_options(req.planner.preset))
    except GuidanceInfeasible as exc:
        raise CliError(str(exc)) from None
    with tqdm(total=round(d0), desc=desc, unit="m", disable=not bar, leave=False) as pbar:
        def progress(t_s: float, remaining_m: float) -> None:
            pbar.n = max(0, min(round(d0), round(d0 - remaining_m)))
            pbar.set_postfix_str(f"t={t_s:.1f}s", refresh=False)
            pbar.refresh()

        return fly_offline(req, progress, planner=planner)


def metrics_json(run: OfflineRun) -> dict[str, Any]:
    m = run.metrics.model_dump()
    return {k: m[k] for k in JSON_KEYS}


def _fmt_metrics(m: dict[str, Any]) -> str:
    clear = m["min_nfz_clearance_m"]
    sm = m["solve_ms"]
    rows = [
        ("reached", str(m["reached"])),
        ("flight time", f"{m['flight_time_s']:.2f} s"),
        ("disconnection time", f"{m['disconnection_time_s']:.2f} s"),
        ("longest outage", f"{m['longest_outage_s']:.2f} s"),
        ("path length", f"{m['path_length_m']:.1f} m"),
        ("min NFZ clearance", "-" if clear is None else f"{clear:.2f} m"),
        ("NFZ incursions", str(m["nfz_incursions"])),
        ("outside the area", f"{m['outside_area_s']:.2f} s"),
        ("solves", str(m["solves"])),
        ("solve ms p50/p90/p99/max", "/".join(f"{sm.get(k, 0):.1f}"
                                              for k in ("p50", "p90", "p99", "max"))),
        ("fallbacks", str(m["fallbacks"])),
    ]
    return "\n".join(f"{k:<26}{v}" for k, v in rows)


# -- plots ------------------------------------------------------------------------------------
def _axes_map(ax: Any, req: MissionRequest) -> None:
    from matplotlib.patches import Circle

    for s in req.map.base_stations:
        ax.add_patch(Circle((s.x_m, s.y_m), s.coverage_radius_m, color="tab:green", alpha=0.18,
                            lw=0))
        ax.add_patch(Circle((s.x_m, s.y_m), s.coverage_radius_m, fill=False, color="tab:green",
                            lw=0.6))
    for z in req.map.no_fly_zones:
        ax.add_patch(Circle((z.x_m, z.y_m), z.radius_m, color="tab:red", alpha=0.55, lw=0))
    ax.plot(req.start.x_m, req.start.y_m, "k^", ms=7)
    ax.plot(req.target.x_m, req.target.y_m, "r*", ms=12)
    b = req.map.bounds
    ax.set_xlim(b.x_min_m - 20, b.x_max_m + 20)
    ax.set_ylim(b.y_min_m - 20, b.y_max_m + 20)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, East)")
    ax.set_ylabel("y (m, North)")
    if req.wind.speed_m_s > 0:
        w = math.radians(req.wind.towards_deg)
        L = 8.0 * req.wind.speed_m_s
        ax.annotate("", xy=(b.x_min_m + 60 + L * math.cos(w), b.y_max_m - 60 + L * math.sin(w)),
                    xytext=(b.x_min_m + 60, b.y_max_m - 60),
                    arrowprops={"arrowstyle": "->", "lw": 2, "color": "tab:blue"})
        ax.text(b.x_min_m + 40, b.y_max_m - 30, f"wind {req.wind.speed_m_s:g} m/s")


def plot_runs(path: Path, req: MissionRequest, runs: list[tuple[str, OfflineRun, str, str]],
              title: str, route: Any = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    _axes_map(ax, req)
    if route is not None:
        ax.plot(route[0], route[1], color="0.5", lw=0.8, ls=":", label="guidance route")
    for label, run, color, ls in runs:
        ax.plot(run.x, run.y, color=color, ls=ls, lw=1.6, label=label)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


# -- plan -------------------------------------------------------------------------------------
@handles_errors
def cmd_plan(args: argparse.Namespace) -> int:
    req = request_from_args(args)
    w = resolve_weights(req)
    run = run_mission(req, bar=not args.json)
    out = metrics_json(run)
    if args.plot:
        route = None
        if req.planner.preset == "skytether":  # the flyable route the terminal cost follows
            from planners.trajectory.planner import flyable_field

            route = flyable_field(req, w, keep_route=True).route_xy()
        plot_runs(Path(args.plot), req, [("flown", run, "tab:blue", "-")],
                  f"{req.mission_id}: W_o1={w.w_target:.2f}, W_o2={w.w_connectivity:.2f}, "
                  f"preset {req.planner.preset}", route)
    if args.json:
        print_json(out)
    else:
        print(_fmt_metrics(out))
        if args.plot:
            print(f"plot: {args.plot}")
    return 0 if run.metrics.reached and run.metrics.nfz_incursions == 0 else 2


# -- pareto -----------------------------------------------------------------------------------
def _with(req: MissionRequest, *, weights: tuple[float, float] | None = None,
          wind: WindSpec | None = None, preset: str | None = None) -> MissionRequest:
    data = req.model_dump()
    if weights is not None:
        data["weights"] = {"w_target": weights[0], "w_connectivity": weights[1]}
        data["ahp"] = None
    if wind is not None:
        data["wind"] = wind.model_dump()
    if preset is not None:
        data["planner"]["preset"] = preset
    return MissionRequest.model_validate(data)


def parse_presets(text: str) -> list[str]:
    """``--presets`` as a list; an unknown name is a CliError naming it."""
    presets = [p.strip() for p in text.split(",") if p.strip()]
    for p in presets:
        if p not in ("skytether", "paper"):
            raise CliError(f"--presets: unknown preset {p!r} (skytether, paper)")
    return presets


def envelope_for(req: MissionRequest) -> Envelope:
    try:
        return lower_envelope(req)
    except GuidanceInfeasible as exc:
        raise CliError(str(exc)) from None


def flyable_envelope_for(req: MissionRequest) -> Envelope:
    """The flyable envelope (heading lattice from the start state, planners/heading_lattice)."""
    from planners.heading_lattice import flyable_envelope

    try:
        return flyable_envelope(req)
    except GuidanceInfeasible as exc:
        raise CliError(str(exc)) from None


@handles_errors
def cmd_pareto(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    req = request_from_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = max(11, args.weights_count)
    ws = [round(0.01 + 0.98 * i / (n - 1), 4) for i in range(n)]
    presets = parse_presets(args.presets)
    env = envelope_for(req)
    fly = flyable_envelope_for(req)
    results: dict[str, list[dict[str, Any]]] = {p: [] for p in presets}
    jobs = [(p, w) for p in presets for w in ws]
    for p, w in tqdm(jobs, desc="pareto", disable=args.json):
        one = _with(req, weights=(w, round(1 - w, 12)), preset=p)
        if p == "paper":
            one.planner.solve_budget_s = max(one.planner.solve_budget_s, PAPER_BUDGET_S)
            one.planner.time_limit_s = min(one.planner.time_limit_s, PAPER_TIME_LIMIT_S)
        r = run_mission(one, bar=False)
        results[p].append({"w_target": w, **metrics_json(r)})
    doc = {
        "envelope": {"flight_time_s": env.hull_t.tolist(),
                     "disconnection_time_s": env.hull_d.tolist(),
                     "points": [vars(pt) for pt in env.points]},
        "flyable_envelope": {"flight_time_s": fly.hull_t.tolist(),
                             "disconnection_time_s": fly.hull_d.tolist(),
                             "points": [vars(pt) for pt in fly.points]},
        "runs": results,
    }
    (out / "pareto.json").write_text(json.dumps(doc, indent=2, default=float))
    _plot_pareto(out / "pareto.png", env, results, fly)
    if args.json:
        print_json(doc)
    else:
        for p, rows in results.items():
            print(f"{p}:")
            for row in rows:
                print(f"  W_o1={row['w_target']:.2f}  flight {row['flight_time_s']:6.2f} s  "
                      f"disconnection {row['disconnection_time_s']:6.2f} s  "
                      f"reached {row['reached']}")
        for name, e in (("heading-free envelope", env), ("flyable envelope", fly)):
            print(f"{name}: {len(e.hull_t)} hull points; shortest flight "
                  f"{e.shortest_flight_s:.2f} s; least disconnection {e.hull_d.min():.2f} s")
        print(f"wrote {out / 'pareto.png'} and {out / 'pareto.json'}")
    return 0


def _plot_pareto(path: Path, env: Envelope, results: dict[str, list[dict[str, Any]]],
                 fly: Envelope) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(env.hull_t, env.hull_d, "k:", lw=1.2, label="heading-free lattice envelope")
    ax.plot([p.flight_time_s for p in env.points], [p.disconnection_time_s for p in env.points],
            "k.", ms=3)
    ax.plot(fly.hull_t, fly.hull_d, "k-", lw=1.5, label="flyable envelope (turn radius)")
    least = [p for p in fly.points if p.source == "least_time"]
    if least:
        ax.plot([least[0].flight_time_s], [least[0].disconnection_time_s], "k*", ms=10,
                label="least-time flight")
    marks = {"skytether": ("tab:blue", "o"), "paper": ("tab:orange", "s")}
    for p, rows in results.items():
        ok = [r for r in rows if r["reached"]]
        c, m = marks.get(p, ("tab:gray", "x"))
        ax.scatter([r["flight_time_s"] for r in ok], [r["disconnection_time_s"] for r in ok],
                   c=c, marker=m, label=f"{p} ({len(ok)}/{len(rows)} arrived)")
    ax.set_xlabel("flight time (s)")
    ax.set_ylabel("disconnection time (s)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


# -- reproduce tables -------------------------------------------------------------------------
PAPER_PRESET_MAPS = 1
"""The slow ``paper`` preset runs on the default map and this many seeded maps."""
PAPER_TIME_LIMIT_S = 100.0
"""Flight-time limit of the ``paper`` preset in the reproduction (~1.7× the straight line)."""
PAPER_BUDGET_S = 1.0
"""Solve budget of the ``paper`` preset in the reproduction: its faithful NLP (720 variables,
3,600 zone constraints) needs ~100–300 ms per warm solve here, so the default 0.2 s budget would
measure the machine, not the formulation."""


def reproduce_tables(args: argparse.Namespace) -> int:
    return int(_reproduce_tables(args) or 0)


@handles_errors
def _reproduce_tables(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from planners.trajectory.tables import Case, summarise, table_markdown

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_maps = max(0, int(args.maps))
    seeds = [DEFAULT_SEED, *[s for s in range(1, n_maps + 2) if s != DEFAULT_SEED][:n_maps]]
    winds = (("no_wind", WindSpec()), ("wind_10_at_60", PAPER_WIND))
    presets = parse_presets(args.presets)
    if not presets:
        raise CliError("--presets: name at least one preset (skytether, paper)")
    jobs = []
    for preset in ("skytether", "paper"):  # the fast preset first
        if preset not in presets:
            continue
        for mi, seed in enumerate(seeds):
            if preset == "paper" and mi > PAPER_PRESET_MAPS:
                continue
            for wname, wind in winds:
                for si, w in enumerate(STEPS):
                    jobs.append((seed, wname, wind, preset, si, w))
    envelopes: dict[tuple[int, str], tuple[Envelope, Envelope]] = {}
    cases: list[Case] = []
    figure_runs: dict[tuple[str, str], list[tuple[str, OfflineRun, str, str]]] = {}
    for seed, wname, wind, preset, si, w in tqdm(jobs, desc="tables", disable=args.json):
        req = _with(default_mission(seed), weights=w, wind=wind, preset=preset)
        if preset == "paper":
            req.planner.solve_budget_s = PAPER_BUDGET_S
            req.planner.time_limit_s = PAPER_TIME_LIMIT_S
        if (seed, wname) not in envelopes:
            envelopes[(seed, wname)] = (envelope_for(req), flyable_envelope_for(req))
        env, fly = envelopes[(seed, wname)]
        run = run_mission(req, bar=False)
        m = run.metrics
        cases.append(Case(seed=seed, wind=wname, preset=preset, step=si + 1, w_target=w[0],
                          metrics=m.model_dump(), envelope_disconnection_s=(
                              env.disconnection_at(m.flight_time_s)),
                          envelope_shortest_s=env.shortest_flight_s,
                          flyable_disconnection_s=fly.disconnection_at(m.flight_time_s),
                          flyable_shortest_s=fly.shortest_flight_s,
                          undefined_commands=int(sum(1 for c in run.roll_cmd
                                                     if not math.isfinite(float(c))))))
        # partial results survive an interrupted run
        (out / "cases.partial.json").write_text(json.dumps(
            [vars(c) for c in cases], indent=1, default=float))
        if seed == DEFAULT_SEED:
            color, ls = STEP_STYLES[si]
            figure_runs.setdefault((preset, wname), []).append(
                (f"Step {si + 1} ({w[0]}, {w[1]})", run, color, ls))
    for (preset, wname), runs in figure_runs.items():
        fig = "figure2" if wname == "no_wind" else "figure3"
        req = _with(default_mission(DEFAULT_SEED), wind=dict(winds)[wname])
        plot_runs(out / f"{fig}_{preset}.png", req, runs,
                  f"{fig.capitalize()} equivalent ({preset} preset, "
                  f"{'no wind' if wname == 'no_wind' else '10 m/s at 60°'})")
    summary = summarise(cases, PAPER_TABLE3, PAPER_TABLE4, DEFAULT_SEED)
    (out / "tables.json").write_text(json.dumps(summary, indent=2, default=float))
    md = table_markdown(summary)
    (out / "tables.md").write_text(md)
    if args.json:
        print_json(summary)
    else:
        print(md)
        print(f"wrote {out / 'tables.md'}, {out / 'tables.json'} and the figure PNGs in {out}")
    return 0


# -- registration -----------------------------------------------------------------------------
def _mission_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", nargs="?", help="MissionRequest JSON (default: the built-in mission)")
    p.add_argument("--seed", type=int, help="map seed of the built-in mission (default 7)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--weights", help="W_o1,W_o2 summing to 1, e.g. 0.1,0.9 (eq. 37)")
    g.add_argument("--ahp", type=float, help="AHP judgment DH over BSH on Saaty's scale (Table 1)")
    p.add_argument("--wind", help="steady wind SPEED@DEG (m/s, towards, CCW from East), e.g. 10@60")
    p.add_argument("--preset", choices=("skytether", "paper"), help="planner preset")
    p.add_argument("--max-outage", type=float, dest="max_outage",
                   help="hard bound on the longest single outage (s)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")


def register(sub: Any) -> None:
    p = sub.add_parser("plan", help="fly one mission offline (planner + kinematic vehicle)")
    _mission_args(p)
    p.add_argument("--plot", help="write a PNG of the map and the flown trajectory")
    p.set_defaults(func=cmd_plan)
    q = sub.add_parser("pareto", help="flight time vs disconnection: weights, presets, envelope")
    _mission_args(q)
    q.add_argument("--out", default="out/pareto", help="output folder (default out/pareto)")
    q.add_argument("--weights-count", type=int, default=11, dest="weights_count",
                   help="number of weights W_o1 in [0.01, 0.99] (at least 11)")
    q.add_argument("--presets", default="skytether,paper", help="comma-separated presets")
    q.set_defaults(func=cmd_pareto)
