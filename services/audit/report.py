"""The audit of one mission from its log: figures recomputed from telemetry with the planner's
own metric code (planners.metrics), plus the checks only a log can give (plan gaps, telemetry
sequence gaps, tracking errors), and a safe / unsafe verdict."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planners.metrics import mission_metrics, percentiles
from schemas import TERMINAL_STATES, MissionRequest, Point2
from services.audit.reader import LogContents, MissionLog, read_logs

PLAN_GAP_LIMIT_S = 1.0
"""Longest time without a new plan while tracking (the vehicle loiters after 1 s)."""
BANK_EXCEEDED_TOLERANCE_DEG = 0.5
"""|φ| above φ_max (eq. 47) by more than this is a bound violation."""
FAR_TARGET_M = 1e9


class AuditError(Exception):
    """The log holds nothing that can be audited for the mission asked (exit code 2)."""


@dataclass
class MissionAudit:
    mission_id: str
    vehicle_id: str
    safe: bool
    violations: list[str]
    missing: list[str]
    report: dict[str, Any]
    t_s: np.ndarray = field(repr=False)
    x_m: np.ndarray = field(repr=False)
    y_m: np.ndarray = field(repr=False)
    request: MissionRequest = field(repr=False)


def _stats(err: np.ndarray) -> dict[str, float] | None:
    e = err[np.isfinite(err)]
    if e.size == 0:
        return None
    return {"rms": float(np.sqrt(np.mean(e * e))), "max_abs": float(np.max(np.abs(e))),
            "mean": float(np.mean(e)), "samples": int(e.size)}


def _seq_gaps(seq: np.ndarray) -> dict[str, int]:
    s = np.unique(seq[np.isfinite(seq)].astype(np.int64))
    if s.size < 2:
        return {"missing": 0, "gaps": 0}
    d = np.diff(s) - 1
    return {"missing": int(d[d > 0].sum()), "gaps": int(np.count_nonzero(d > 0))}


def _plan_gaps(times: list[float], start_s: float, end_s: float) -> list[dict[str, float]]:
    """Gaps longer than the limit between consecutive plans, and from the last plan to
    ``end_s``, in mission time, within the tracking window [start_s, end_s]."""
    pts = sorted(t for t in times if start_s - PLAN_GAP_LIMIT_S <= t <= end_s)
    edges = [*pts, end_s] if pts else [start_s, end_s]
    gaps = []
    for a, b in itertools.pairwise(edges):
        if b - a > PLAN_GAP_LIMIT_S + 1e-9:
            gaps.append({"from_s": a, "to_s": b, "gap_s": b - a})
    return gaps


COMPARED = ("reached", "flight_time_s", "disconnection_time_s", "longest_outage_s",
            "path_length_m", "min_nfz_clearance_m", "nfz_incursions", "solves", "fallbacks")
REPORTED_TOLERANCE = 0.02
"""Relative difference (and 0.1 absolute) above which a planner-reported figure is listed."""


def _differences(audited: dict[str, Any], reported: dict[str, Any] | None
                 ) -> list[dict[str, Any]]:
    """Figures of the final status (the planner's) that the telemetry does not bear out."""
    if not reported:
        return []
    out = []
    for k in COMPARED:
        a, r = audited.get(k), reported.get(k)
        if isinstance(a, bool) or isinstance(r, bool) or a is None or r is None:
            same = a == r
        else:
            same = abs(float(a) - float(r)) <= max(0.1, REPORTED_TOLERANCE * abs(float(r)))
        if not same:
            out.append({"field": k, "audited": a, "reported": r})
    return out


def audit_mission(contents: LogContents, m: MissionLog) -> MissionAudit:
    missing: list[str] = []
    violations: list[str] = []
    if m.request is None:
        raise AuditError(f"mission {m.mission_id}: the log holds no mission request "
                         "(metadata 'skytether.mission'): cannot check it against its map")
    req = m.request
    if not m.vehicles:
        raise AuditError(f"mission {m.mission_id}: no telemetry in the log")
    vid = req.vehicle_id if req.vehicle_id in m.vehicles else max(
        m.vehicles, key=lambda v: len(m.vehicles[v]))
    tel = m.telemetry(vid)
    flying = tel["mode"] != "waiting"
    if not flying.any():
        raise AuditError(f"mission {m.mission_id}: vehicle {vid} never left 'waiting'")
    t, x, y = tel["t_s"][flying], tel["x_m"][flying], tel["y_m"][flying]
    roll = tel["roll_deg"][flying]
    phi = np.radians(roll)

    # Plans: one entry per (planner, sequence); solve times and fallbacks from the plans.
    uniq: dict[tuple[str, int], Any] = {}
    for p in m.plans:
        uniq.setdefault((p.planner_id, p.sequence), p)
    plans = sorted(uniq.values(), key=lambda p: p.valid_from_s)
    solve_ms = [p.solve_ms for p in plans]
    fallbacks = sum(1 for p in plans if p.fallback)
    metrics = mission_metrics(t, x, y, phi, req, solve_ms=solve_ms, fallbacks=fallbacks)
    # Safety over the whole flight, after arrival too: the same metric code with a target it
    # can never reach, so nothing is cut at the arrival instant (unreached: the same thing).
    whole = metrics if not metrics.reached else mission_metrics(t, x, y, phi, req.model_copy(
        update={"target": Point2(x_m=FAR_TARGET_M, y_m=FAR_TARGET_M)}))
    t_end = float(t[0]) + metrics.flight_time_s

    bank_limit = req.vehicle.bank_limit_deg
    max_bank = float(np.nanmax(np.abs(roll)))
    b = req.map.bounds
    inside = (x >= b.x_min_m) & (x <= b.x_max_m) & (y >= b.y_min_m) & (y <= b.y_max_m)
    out_before = int(np.count_nonzero(~inside & (t <= t_end)))
    out_after = int(np.count_nonzero(~inside & (t > t_end)))
    loiter = tel["mode"][flying] == "loiter"
    avoid = tel["mode"][flying] == "avoid"  # the vehicle's geofence overrode the command
    gaps = _plan_gaps([p.valid_from_s for p in plans], float(t[0]), t_end)
    seq = _seq_gaps(tel["seq"])

    if whole.nfz_incursions:
        violations.append(f"{whole.nfz_incursions} no-fly zone incursion(s), min clearance "
                          f"{whole.min_nfz_clearance_m:.2f} m")
    if max_bank > bank_limit + BANK_EXCEEDED_TOLERANCE_DEG:
        violations.append(f"bank {max_bank:.2f}° exceeds the limit {bank_limit:g}° (eq. 47)")
    if out_before:
        violations.append(f"{out_before} telemetry samples outside the operating area (eq. 49)")
    if gaps:
        longest = max(g["gap_s"] for g in gaps)
        violations.append(f"{len(gaps)} plan gap(s) over {PLAN_GAP_LIMIT_S:g} s, longest "
                          f"{longest:.2f} s")
    cap = req.planner.max_outage_s
    if cap is not None and metrics.longest_outage_s > cap:
        violations.append(f"longest outage {metrics.longest_outage_s:.2f} s exceeds "
                          f"max_outage_s {cap:g} s")

    files = [f for f in contents.files]
    for f in files:
        if not f.complete:
            missing.append(f"{f.path}: truncated ({f.error or 'no footer'}); summary and "
                           "indexes missing, the data of the last open chunk is lost")
    if seq["missing"]:
        missing.append(f"{seq['missing']} telemetry messages missing ({seq['gaps']} seq gaps)")
    ordered = sorted(m.statuses, key=lambda s: s["_log_ns"])
    states = [s.get("state") for s in ordered]
    final = states[-1] if states else None
    reported = next((s["metrics"] for s in reversed(ordered) if s.get("metrics")), None)
    if final not in TERMINAL_STATES:
        missing.append(f"no terminal mission status (last: {final})")
    if not plans:
        missing.append("no plans in the log")

    report: dict[str, Any] = {
        "mission_id": m.mission_id,
        "vehicle_id": vid,
        "safe": not violations,
        "violations": violations,
        "missing": missing,
        "metrics": metrics.model_dump(),
        "whole_flight": {"min_nfz_clearance_m": whole.min_nfz_clearance_m,
                         "nfz_incursions": whole.nfz_incursions,
                         "flight_time_s": whole.flight_time_s,
                         "path_length_m": whole.path_length_m},
        "bank": {"max_abs_deg": max_bank, "limit_deg": bank_limit},
        "operating_area": {"samples_outside_before_arrival": out_before,
                           "samples_outside_after_arrival": out_after},
        "tracking": {
            "airspeed_error_m_s": _stats(tel["airspeed_m_s"][flying]
                                         - tel["airspeed_ref_m_s"][flying]),
            "pitch_error_deg": _stats(tel["pitch_deg"][flying] - tel["pitch_ref_deg"][flying]),
            "loiter_s": float(np.sum(np.diff(t)[loiter[:-1]])) if t.size > 1 else 0.0,
            "geofence_avoid_s": float(np.sum(np.diff(t)[avoid[:-1]])) if t.size > 1 else 0.0,
        },
        "plans": {"count": len(plans), "fallbacks": fallbacks, "solve_ms": percentiles(solve_ms),
                  "gaps_over_limit": gaps, "gap_limit_s": PLAN_GAP_LIMIT_S},
        "telemetry": {"samples": int(tel["t_s"].size), "flying_samples": int(t.size),
                      "seq_missing": seq["missing"], "seq_gaps": seq["gaps"],
                      "received_samples": len(m.vehicles[vid]),
                      "other_vehicles": sorted(v for v in m.vehicles if v != vid)},
        "status": {"final": final, "transitions": states},
        "planner_reported": {"metrics": reported,
                             "differences": _differences(metrics.model_dump(), reported)},
    }
    return MissionAudit(m.mission_id, vid, not violations, violations, missing, report,
                        t, x, y, req)


def audit_logs(paths: list[Path], mission_id: str | None = None,
               request: MissionRequest | None = None) -> tuple[LogContents, list[MissionAudit]]:
    """Audit one mission (``mission_id``) or every mission with telemetry in the logs.

    ``request`` stands in for the request of its mission when the log lacks it (a recorder
    killed before it learned it, or one that never could)."""
    contents = read_logs(paths)
    if request is not None:
        if request.mission_id not in contents.missions:
            known = ", ".join(sorted(contents.missions)) or "none"
            raise AuditError(f"--request: mission {request.mission_id!r} is not in the log "
                             f"(missions: {known})")
        m = contents.missions[request.mission_id]
        if m.request is None:
            m.request = request
    if mission_id is not None:
        if mission_id not in contents.missions:
            known = ", ".join(sorted(contents.missions)) or "none"
            raise AuditError(f"--mission: {mission_id!r} is not in the log (missions: {known})")
        chosen = [contents.missions[mission_id]]
    else:
        chosen = [m for m in contents.missions.values() if m.vehicles]
        if not chosen:
            raise AuditError("the log holds no telemetry")
    return contents, [audit_mission(contents, m) for m in chosen]


def log_summary(contents: LogContents) -> dict[str, Any]:
    return {
        "files": [{"path": f.path, "bytes": f.bytes, "messages": f.messages,
                   "complete": f.complete, "closed_by_recorder": f.closed_by_recorder,
                   "error": f.error} for f in contents.files],
        "topics": dict(sorted(contents.topics.items())),
        "invalid_messages": contents.invalid,
        "missions": sorted(contents.missions),
    }
