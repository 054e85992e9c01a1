"""``skytether longitudinal trim`` and ``skytether longitudinal --scenario ...``: the GTM T-2
models, LQR vs MPC on the plant model, and ``skytether reproduce figure4`` (paper Figure 4)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from services.cli.common import CliError, handles_errors, print_json
from simulator.atmosphere import FT_M, density_kg_m3
from simulator.control.experiments import (
    SCENARIOS,
    STEP_THETA_RAD,
    STEP_TIME_S,
    STEP_V_M_S,
    Trace,
    experiment,
    metrics,
)
from simulator.control.model import (
    CONTROL_PERIOD_S,
    TRIM_AIRSPEED_M_S,
    TRIM_ALTITUDE_M,
    linearize,
    trim,
)
from simulator.gtm import GtmParams, design_coefficients

PAPER_FIGURE4 = {
    "mpc": {"V_settling_s": 1.75, "V_overshoot_pct": 0.0, "theta_overshoot_pct": 1.04,
            "theta_peak_s": 1.465, "theta_settling_s": 4.274},
    "lqr": {"V_settling_s": 7.852, "theta_settling_s": 10.519},
}  # fmt: skip
CHANNEL_KEYS = ("rise_s", "settling_s", "overshoot_pct", "reverse_peak_pct",
                "steady_state_error", "rms_error", "phase_lag_deg")  # fmt: skip


def _trim_report(airspeed: float, altitude_m: float) -> dict[str, Any]:
    p = GtmParams()
    out: dict[str, Any] = {
        "airspeed_m_s": airspeed,
        "altitude_m": altitude_m,
        "density_kg_m3": float(density_kg_m3(altitude_m)),
        "control_period_s": CONTROL_PERIOD_S,
    }
    for model in ("design", "plant"):
        tp = trim(p, model, airspeed, altitude_m)
        a, _ = linearize(p, tp)
        eig = np.linalg.eigvals(a[:5, :5])
        eig = eig[np.argsort(eig.real)]
        out[model] = {
            "alpha_deg": math.degrees(tp.x[1]),
            "theta_deg": math.degrees(tp.x[3]),
            "elevator_deg": math.degrees(tp.u[0]),
            "throttle_pct": 100.0 * tp.u[1],
            "thrust_n": float(tp.x[4]),
            "residual": tp.residual,
            "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
        }
    c = design_coefficients(p)
    out["design_coefficients"] = {k: getattr(c, k) for k in c.__dataclass_fields__}
    return out


@handles_errors
def _trim(args: argparse.Namespace) -> int:
    if not 30.0 <= args.airspeed <= 60.0:
        raise CliError(f"--airspeed: {args.airspeed:g} m/s is outside the GTM fits' 30–60 m/s")
    if not 0.0 <= args.altitude_ft <= 10_000.0:
        raise CliError(f"--altitude-ft: {args.altitude_ft:g} ft is outside 0–10,000 ft")
    rep = _trim_report(args.airspeed, args.altitude_ft * FT_M)
    if args.json:
        print_json(rep)
        return 0
    print(f"trim: straight and level, V = {rep['airspeed_m_s']:.3f} m/s, "
          f"h = {rep['altitude_m']:.1f} m, ρ = {rep['density_kg_m3']:.4f} kg/m³")  # fmt: skip
    print(f"{'model':<8}{'α °':>9}{'θ °':>9}{'δe °':>9}{'δt %':>9}{'T N':>9}{'residual':>11}")
    for m in ("design", "plant"):
        r = rep[m]
        print(f"{m:<8}{r['alpha_deg']:>9.4f}{r['theta_deg']:>9.4f}{r['elevator_deg']:>9.4f}"
              f"{r['throttle_pct']:>9.3f}{r['thrust_n']:>9.3f}{r['residual']:>11.1e}")  # fmt: skip
    for m in ("design", "plant"):
        eig = ", ".join(f"{re:.4f}{im:+.4f}i" for re, im in rep[m]["eigenvalues"])
        print(f"eigenvalues ({m}, [V α q θ T]): {eig}")
    c = rep["design_coefficients"]
    print("design coefficients: " + ", ".join(f"{k}={v:.4g}" for k, v in c.items()))
    return 0


def _rounded(m: dict[str, Any]) -> dict[str, Any]:
    def r(v: Any) -> Any:
        if isinstance(v, float):
            return round(v, 6)
        if isinstance(v, dict):
            return {k: r(x) for k, x in v.items()}
        return v

    return r(m)


def _table(scenario: str, ms: dict[str, dict[str, Any]]) -> str:
    lines = [f"scenario {scenario}: plant model, control period {CONTROL_PERIOD_S} s "
             "(θ errors in degrees, V in m/s)"]  # fmt: skip
    head = f"{'controller':<11}{'channel':<8}" + "".join(f"{k:>19}" for k in CHANNEL_KEYS)
    lines.append(head)
    for c, m in ms.items():
        for ch in ("V", "theta"):
            cells = "".join(
                f"{'—' if m[ch][k] is None else format(m[ch][k], '.3f'):>19}" for k in CHANNEL_KEYS
            )
            lines.append(f"{c:<11}{ch:<8}{cells}")
    for c, m in ms.items():
        us = m["step_us_median"]
        lines.append(
            f"{c}: constraint violations {m['constraint_violations']} "
            f"(input {m['input_violations']}, output {m['output_violations']}), "
            f"peak |δe| {m['peak_elevator_deg']:.2f}°, peak δt {m['peak_throttle_pct']:.1f} %, "
            f"median step {us:.1f} µs"
        )
    return "\n".join(lines)


def plot_traces(traces: dict[str, Trace], path: Path, title: str) -> None:
    """Figure-4-like plot: V and θ against time with the reference, then δe and δt."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    styles = {"mpc": ("tab:blue", "-"), "lqr": ("tab:red", "--")}
    first = next(iter(traces.values()))
    ax[0, 0].plot(first.t, first.ref[:, 0], "k:", lw=1.2, label="reference")
    ax[0, 1].plot(first.t, np.degrees(first.ref[:, 1]), "k:", lw=1.2, label="reference")
    for name, tr in traces.items():
        col, ls = styles.get(name, ("tab:green", "-"))
        lab = name.upper()
        ax[0, 0].plot(tr.t, tr.y[:, 0], color=col, ls=ls, label=lab)
        ax[0, 1].plot(tr.t, np.degrees(tr.y[:, 1]), color=col, ls=ls, label=lab)
        ax[1, 0].plot(tr.t, np.degrees(tr.u[:, 0]), color=col, ls=ls, label=lab)
        ax[1, 1].plot(tr.t, 100 * tr.u[:, 1], color=col, ls=ls, label=lab)
    for a, yl in zip(ax.ravel(), ("speed V (m/s)", "pitch θ (deg)", "elevator δe (deg)",
                                  "throttle δt (%)"), strict=True):  # fmt: skip
        a.set_ylabel(yl)
        a.grid(alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("time (s)")
    ax[0, 0].legend(loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise CliError(f"--plot: cannot write {path}: {exc.strerror}") from None
    finally:
        plt.close(fig)


def _controllers(choice: str) -> tuple[Any, ...]:
    return ("mpc", "lqr") if choice == "both" else (choice,)


@handles_errors
def _run(args: argparse.Namespace) -> int:
    if args.scenario is None:
        raise CliError("--scenario: required (step, sine, wind or gust), or use `trim`")
    if not 1 <= args.horizon <= 200:
        raise CliError(f"--horizon: {args.horizon} is not in 1–200")
    traces = experiment(
        args.scenario, _controllers(args.controller), horizon=args.horizon,
        design_model=args.design_model, intensity=args.intensity, seed=args.seed,
        clock=time.perf_counter, disturbance_model=args.disturbance_model,
    )  # fmt: skip
    ms = {c: _rounded(metrics(tr)) for c, tr in traces.items()}
    if args.plot:
        plot_traces(traces, Path(args.plot), f"GTM T-2 plant, scenario {args.scenario}")
    if args.json:
        print_json({"scenario": args.scenario, **ms})
    else:
        print(_table(args.scenario, ms))
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def _peak_time(tr: Trace, ch: int) -> float:
    after = tr.t >= STEP_TIME_S
    return float(tr.t[after][np.argmax(tr.y[after, ch])] - STEP_TIME_S)


def figure4_rows(traces: dict[str, Trace]) -> list[tuple[str, str, str]]:
    """(figure, paper, ours) rows of the Figure 4 comparison."""
    m = {c: metrics(tr) for c, tr in traces.items()}

    def f(v: Any, unit: str = "") -> str:
        return "did not settle" if v is None else f"{v:.3f}{unit}"

    P = PAPER_FIGURE4
    return [
        ("MPC V settling time (2 %)", f"{P['mpc']['V_settling_s']} s",
         f(m["mpc"]["V"]["settling_s"], " s")),
        ("MPC V overshoot", "none", f(m["mpc"]["V"]["overshoot_pct"], " %")),
        ("MPC θ overshoot", f"{P['mpc']['theta_overshoot_pct']} %",
         f(m["mpc"]["theta"]["overshoot_pct"], " %")),
        ("MPC θ peak time (after the step)", f"{P['mpc']['theta_peak_s']} s",
         f(_peak_time(traces["mpc"], 1), " s")),
        ("MPC θ settling time (2 %)", f"{P['mpc']['theta_settling_s']} s",
         f(m["mpc"]["theta"]["settling_s"], " s")),
        ("LQR V settling time (2 %)", f"{P['lqr']['V_settling_s']} s",
         f(m["lqr"]["V"]["settling_s"], " s")),
        ("LQR V reverse peak", "yes (size not given)", f(m["lqr"]["V"]["reverse_peak_pct"], " %")),
        ("LQR θ settling time (2 %)", f"{P['lqr']['theta_settling_s']} s",
         f(m["lqr"]["theta"]["settling_s"], " s")),
        ("LQR θ reverse peak", "yes (size not given)",
         f(m["lqr"]["theta"]["reverse_peak_pct"], " %")),
        ("MPC compute per step", "3–5 ms (MATLAB/CasADi, Np = 10)",
         f(m["mpc"]["step_us_median"], " µs")),
    ]  # fmt: skip


@handles_errors
def reproduce_figure4(args: argparse.Namespace) -> int:
    """``skytether reproduce figure4 --out DIR [--json]``: plot, Markdown table, JSON."""
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--out: cannot create {out}: {exc.strerror}") from None
    traces = experiment("step", ("mpc", "lqr"), clock=time.perf_counter)
    png = out / "figure4.png"
    plot_traces(traces, png, f"Figure 4: +{STEP_V_M_S:g} m/s and "
                f"+{math.degrees(STEP_THETA_RAD):g}° steps at t = {STEP_TIME_S:g} s")  # fmt: skip
    rows = figure4_rows(traces)
    ms = {c: _rounded(metrics(tr)) for c, tr in traces.items()}
    md = [
        "# Figure 4: LQR vs MPC step responses (GTM T-2 plant model)",
        "",
        f"Steps of +{STEP_V_M_S:g} m/s on V and +{math.degrees(STEP_THETA_RAD):g}° on θ at "
        f"t = {STEP_TIME_S:g} s from trim at {TRIM_AIRSPEED_M_S:.3f} m/s (80 kt), "
        f"{TRIM_ALTITUDE_M:.2f} m (800 ft); control period {CONTROL_PERIOD_S} s, MPC Np = 10.",
        "",
        "| figure | paper | ours |",
        "|---|---|---|",
        *(f"| {a} | {b} | {c} |" for a, b, c in rows),
        "",
        "![Figure 4](figure4.png)",
        "",
    ]
    (out / "figure4.md").write_text("\n".join(md), encoding="utf-8")
    (out / "figure4.json").write_text(json.dumps({"scenario": "step", **ms}, indent=2) + "\n",
                                      encoding="utf-8")  # fmt: skip
    if args.json:
        files = [str(png), str(out / "figure4.md"), str(out / "figure4.json")]
        print_json({"scenario": "step", **ms, "paper": PAPER_FIGURE4, "files": files})
    else:
        w = max(len(r[0]) for r in rows)
        print(f"{'figure':<{w}}  {'paper':<32}  ours")
        for a, b, c in rows:
            print(f"{a:<{w}}  {b:<32}  {c}")
        print(f"wrote {png}, {out / 'figure4.md'}, {out / 'figure4.json'}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "longitudinal",
        help="GTM T-2 longitudinal control: trim, LQR vs MPC experiments on the plant model",
        description="Run `trim`, or a closed-loop scenario with --scenario.",
    )
    p.add_argument("--scenario", choices=SCENARIOS, help="closed-loop experiment to run")
    p.add_argument("--controller", choices=("lqr", "mpc", "both"), default="both")
    p.add_argument("--horizon", type=int, default=10, help="MPC prediction horizon Np")
    p.add_argument("--design-model", choices=("plant", "design"), default="plant",
                   help="model the controllers are linearized on (default plant)")  # fmt: skip
    p.add_argument("--disturbance-model", choices=("input", "state"), default="input",
                   help="MPC disturbance estimate: 2 input biases or 5 states")  # fmt: skip
    p.add_argument("--intensity", choices=("light", "moderate", "severe"), default="moderate",
                   help="Dryden intensity for --scenario gust")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="turbulence seed")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--plot", metavar="PNG", help="write a Figure-4-like plot")
    p.set_defaults(func=_run)
    lsub = p.add_subparsers(dest="longitudinal_command", metavar="ACTION")
    t = lsub.add_parser("trim", help="trim both models and print the eigenvalues")
    t.add_argument("--airspeed", type=float, default=TRIM_AIRSPEED_M_S, help="m/s (30–60)")
    t.add_argument("--altitude-ft", type=float, default=800.0, help="feet (default 800)")
    t.add_argument("--json", action="store_true", help="print as JSON")
    t.set_defaults(func=_trim)
