"""Table 3/4 equivalents and the sweep's goals (docs/benchmarks.md) from flown cases (pure:
no I/O)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

TREND_TOL_S = 0.05
ENVELOPE_TOL = 0.15
SHORTEST_TOL = 0.02


@dataclass
class Case:
    seed: int
    wind: str
    preset: str
    step: int
    w_target: float
    metrics: dict[str, Any]
    envelope_disconnection_s: float
    envelope_shortest_s: float
    undefined_commands: int = 0
    flyable_disconnection_s: float = math.nan
    """The flyable envelope (heading lattice, turn radii built in) at the same flight time."""
    flyable_shortest_s: float = math.nan

    @property
    def ok(self) -> bool:
        return bool(self.metrics["reached"]) and self.metrics["nfz_incursions"] == 0

    @property
    def envelope_gap(self) -> float:
        """(disconnection − envelope at the same flight time) / envelope (≤ 0 is on or below)."""
        return _gap(float(self.metrics["disconnection_time_s"]), self.envelope_disconnection_s)

    @property
    def flyable_gap(self) -> float:
        """The same gap against the flyable envelope (NaN when it was not computed)."""
        if math.isnan(self.flyable_disconnection_s):
            return math.nan
        return _gap(float(self.metrics["disconnection_time_s"]), self.flyable_disconnection_s)


def _gap(d: float, env: float) -> float:
    if not math.isfinite(env):
        return math.inf if d > 0 else 0.0
    return (d - env) / max(env, 1e-9)


def _by(cases: list[Case], **kw: Any) -> list[Case]:
    return [c for c in cases if all(getattr(c, k) == v for k, v in kw.items())]


def _frac(n: int, d: int) -> float | None:
    return None if d == 0 else n / d


def summarise(cases: list[Case], paper3: Mapping[str, Sequence[float]],
              paper4: Mapping[str, Sequence[float]], default_seed: int) -> dict[str, Any]:
    tables: dict[str, Any] = {}
    for name, wind, paper in (("table3", "no_wind", paper3), ("table4", "wind_10_at_60", paper4)):
        t: dict[str, Any] = {"yildiz_keskin": {k: list(v) for k, v in paper.items()}}
        for preset in sorted({c.preset for c in cases}):
            rows = sorted(_by(cases, seed=default_seed, wind=wind, preset=preset),
                          key=lambda c: c.step)
            t[preset] = {
                "disconnection_s": [c.metrics["disconnection_time_s"] for c in rows],
                "flight_s": [c.metrics["flight_time_s"] for c in rows],
                "reached": [c.metrics["reached"] for c in rows],
                "incursions": [c.metrics["nfz_incursions"] for c in rows],
                "envelope_disconnection_s": [c.envelope_disconnection_s for c in rows],
                "flyable_disconnection_s": [c.flyable_disconnection_s for c in rows],
            }
        tables[name] = t
    sky = _by(cases, preset="skytether")
    pairs = sorted({(c.seed, c.wind) for c in sky})
    trend_ok = 0
    trend_n = 0
    for seed, wind in pairs:
        by_step = {c.step: c for c in _by(sky, seed=seed, wind=wind)}
        if 1 in by_step and 3 in by_step and by_step[1].ok and by_step[3].ok:
            trend_n += 1
            m1, m3 = by_step[1].metrics, by_step[3].metrics
            if (m1["disconnection_time_s"] < m3["disconnection_time_s"]
                    and m1["flight_time_s"] > m3["flight_time_s"] - TREND_TOL_S):
                trend_ok += 1
    gaps = [c.envelope_gap for c in sky if c.ok]
    fgaps = [c.flyable_gap for c in sky if c.ok and not math.isnan(c.flyable_gap)]
    step3 = [c for c in sky if c.step == 3 and c.ok]
    short = [c.metrics["flight_time_s"] / c.envelope_shortest_s - 1 for c in step3]
    fshort = [c.metrics["flight_time_s"] / c.flyable_shortest_s - 1 for c in step3
              if not math.isnan(c.flyable_shortest_s)]
    better = better_n = 0
    for c in sky:
        other = _by(cases, seed=c.seed, wind=c.wind, preset="paper", step=c.step)
        if other and c.ok and other[0].ok:
            better_n += 1
            mp = other[0].metrics
            if (c.metrics["disconnection_time_s"] < mp["disconnection_time_s"]
                    and c.metrics["flight_time_s"] <= mp["flight_time_s"] + TREND_TOL_S):
                better += 1
    paper_default = _by(cases, preset="paper", seed=default_seed)
    goals = {
        "skytether_cases": len(sky),
        "skytether_arrival_rate": _frac(sum(1 for c in sky if c.metrics["reached"]), len(sky)),
        "skytether_incursions": sum(c.metrics["nfz_incursions"] for c in sky),
        "skytether_cases_outside_area": sum(
            1 for c in sky if c.metrics.get("outside_area_s", 0.0) > 0.0),
        "skytether_undefined_commands": sum(c.undefined_commands for c in sky),
        "skytether_fallbacks": sum(c.metrics["fallbacks"] for c in sky),
        "trend_holds_fraction": _frac(trend_ok, trend_n),
        "trend_pairs": trend_n,
        "within_15pct_of_envelope_fraction": _frac(sum(1 for g in gaps if g <= ENVELOPE_TOL),
                                                   len(gaps)),
        "envelope_gap_max": max(gaps) if gaps else None,
        "envelope_gap_median": sorted(gaps)[len(gaps) // 2] if gaps else None,
        "step3_within_2pct_of_shortest_fraction": _frac(
            sum(1 for s in short if s <= SHORTEST_TOL), len(short)),
        "step3_excess_over_shortest_max": max(short) if short else None,
        "within_15pct_of_flyable_envelope_fraction": _frac(
            sum(1 for g in fgaps if g <= ENVELOPE_TOL), len(fgaps)),
        "flyable_envelope_gap_max": max(fgaps) if fgaps else None,
        "flyable_envelope_gap_median": sorted(fgaps)[len(fgaps) // 2] if fgaps else None,
        "step3_within_2pct_of_flyable_shortest_fraction": _frac(
            sum(1 for s in fshort if s <= SHORTEST_TOL), len(fshort)),
        "step3_excess_over_flyable_shortest_max": max(fshort) if fshort else None,
        "better_than_paper_fraction": _frac(better, better_n),
        "better_than_paper_cases": better_n,
        "paper_default_map_arrivals": sum(1 for c in paper_default if c.metrics["reached"]),
        "paper_default_map_cases": len(paper_default),
        "paper_incursions": sum(c.metrics["nfz_incursions"] for c in _by(cases, preset="paper")),
    }
    return {"tables": tables, "goals": goals, "cases": [asdict(c) for c in cases]}


def _f(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "∞" if not math.isfinite(x) else f"{x:.2f}"
    return str(x)


def table_markdown(summary: dict[str, Any]) -> str:
    lines: list[str] = []
    titles = {"table3": "Table 3 equivalent: no wind (default map)",
              "table4": "Table 4 equivalent: 10 m/s wind at 60° (default map)"}
    for name, t in summary["tables"].items():
        lines += [f"## {titles[name]}", "", "| | Step 1 | Step 2 | Step 3 |", "|---|---|---|---|"]
        lines.append("| Yildiz & Keskin: disconnection (s) | " + " | ".join(
            _f(x) for x in t["yildiz_keskin"]["disconnection_s"]) + " |")
        lines.append("| Yildiz & Keskin: flight (s) | " + " | ".join(
            _f(x) for x in t["yildiz_keskin"]["flight_s"]) + " |")
        for preset in (k for k in t if k != "yildiz_keskin"):
            r = t[preset]
            lines.append(f"| {preset}: disconnection (s) | " + " | ".join(
                _f(x) for x in r["disconnection_s"]) + " |")
            lines.append(f"| {preset}: flight (s) | " + " | ".join(
                _f(x) for x in r["flight_s"]) + " |")
            lines.append(f"| {preset}: reached | " + " | ".join(
                _f(x) for x in r["reached"]) + " |")
            lines.append(f"| {preset}: heading-free envelope at that flight time (s) | "
                         + " | ".join(_f(x) for x in r["envelope_disconnection_s"]) + " |")
            lines.append(f"| {preset}: flyable envelope at that flight time (s) | "
                         + " | ".join(_f(x) for x in r["flyable_disconnection_s"]) + " |")
        lines.append("")
    lines += ["## Goals", "", "| goal | measured |", "|---|---|"]
    for k, v in summary["goals"].items():
        lines.append(f"| {k} | {_f(v)} |")
    lines.append("")
    return "\n".join(lines)
