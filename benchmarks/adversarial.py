"""Adversarial burst: ordinary missions in flight, then expensive and strange (schema-valid or
not) ones, on one stack; every recorded log judged by the audit.

    python benchmarks/adversarial.py [--speeds 1,4] [--json] [--keep DIR]

Per speed: ``skytether up --speed K`` (one planner, 2 workers, GTM vehicles, the recorder), the
ordinary missions submitted first, the strange ones within the next seconds, every one followed
to its end. Then each MCAP log is audited (``services.audit``, what ``skytether audit`` runs)
and each ordinary mission compared with its offline flight (``skytether plan``).

Goals (each row of the table says whether it is met):
* every ordinary mission completes, flight and disconnection time within 5 % of its offline
  flight (disconnection: within 5 % or 1 s);
* 0 no-fly incursions and 0 samples outside the area in every log;
* every strange mission refused at admission naming the field, or ended ``failed`` with a
  reason within 10 s of its submission (or flown safely to completion);
* no replan deadline missed while the planner admitted missions (it answers ``busy`` first).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _stack import start_stack, stop_stack
from load import missions as load_missions

from planners.scenarios import default_mission
from planners.trajectory.offline import fly_offline
from schemas import MissionRequest, MissionStatus, Plan
from services.audit.report import AuditError, audit_logs
from services.bus import keys
from services.bus.codec import decode, payload_bytes
from services.bus.session import open_client
from services.client import MissionFollower, SubmitError, submit

TOLERANCE = 0.05
ORDINARY_GAP_S = 2.0
"""Wall seconds between the ordinary submissions."""
STRANGE_DEADLINE_S = 10.0


@dataclass
class Case:
    name: str
    kind: str  # "ordinary" or "strange"
    payload: bytes
    request: MissionRequest | None
    outcome: str = ""
    code: str | None = None
    err_field: str | None = None
    reason: str | None = None
    submitted_wall: float = 0.0
    ended_wall: float | None = None
    follower: MissionFollower | None = None
    audit: dict[str, Any] = field(default_factory=dict)
    offline: dict[str, float] = field(default_factory=dict)


def _doc(mid: str) -> dict[str, Any]:
    d = default_mission(mission_id=mid, vehicle_id=f"uav-{mid}").model_dump()
    return json.loads(json.dumps(d))


def _dense_zones(doc: dict[str, Any], n: int, radius: float, seed: int) -> None:
    """n zones of ``radius`` over the area, none within 60 m of the start or the target."""
    rng = np.random.default_rng(seed)
    b = doc["map"]["bounds"]
    zones = list(doc["map"]["no_fly_zones"])
    s, t = doc["start"], doc["target"]
    while len(zones) < n:
        x = float(rng.uniform(b["x_min_m"], b["x_max_m"]))
        y = float(rng.uniform(b["y_min_m"], b["y_max_m"]))
        if min(np.hypot(x - s["x_m"], y - s["y_m"]), np.hypot(x - t["x_m"], y - t["y_m"])) < 60:
            continue
        zones.append({"id": f"d{len(zones)}", "x_m": round(x, 2), "y_m": round(y, 2),
                      "radius_m": radius})
    doc["map"]["no_fly_zones"] = zones


def cases(tag: str) -> list[Case]:
    out = []
    for r in load_missions(3, f"{tag}-ord"):
        out.append(Case(r.mission_id, "ordinary", r.model_dump_json().encode(), r))

    def strange(name: str, doc: dict[str, Any]) -> None:
        raw = json.dumps(doc).encode()
        try:
            req: MissionRequest | None = MissionRequest.model_validate(doc)
        except ValueError:
            req = None
        out.append(Case(name, "strange", raw, req))

    d = _doc(f"{tag}-zones5000")
    _dense_zones(d, 5000, 1.0, 1)
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-nostations")
    d["map"]["base_stations"] = []
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-wind22")
    d["wind"] = {"speed_m_s": 22.0, "towards_deg": 225.0}  # from the target towards the start
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-fast")
    d["vehicle"]["airspeed_m_s"] = 1e6
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-replan")
    d["planner"]["replan_period_s"] = 0.0001
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-horizon")
    d["planner"]["horizon_steps"] = 400  # 20 s: 80 nodes, the planner's limit; expensive
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-bank")
    d["vehicle"]["bank_limit_deg"] = 2.0
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-late")
    d["planner"]["time_limit_s"] = 45.0  # the flight takes ~61 s
    strange(d["mission_id"], d)
    d = _doc(f"{tag}-huge")
    d["map"]["bounds"] = {"x_min_m": -2000.0, "x_max_m": 3000.0, "y_min_m": -3000.0,
                          "y_max_m": 2000.0}
    strange(d["mission_id"], d)
    for i in range(4):  # more ordinary-looking load on top: the planner must say busy, not fly late
        d = _doc(f"{tag}-extra{i}")
        d["start"] = {"x_m": 60.0 + 40 * i, "y_m": -640.0, "heading_deg": 45.0}
        strange(d["mission_id"], d)
    return out


def _ended(c: Case) -> Any:
    def on_status(st: MissionStatus) -> None:
        if st.state in ("completed", "failed", "aborted", "rejected") and c.ended_wall is None:
            c.ended_wall = time.monotonic()
    return on_status


def offline_figures(req: MissionRequest) -> dict[str, float]:
    run = fly_offline(req)
    return {"flight_time_s": run.metrics.flight_time_s,
            "disconnection_time_s": run.metrics.disconnection_time_s,
            "reached": float(run.metrics.reached)}


def run_speed(speed: float, tmp: Path, offline: dict[str, dict[str, float]]) -> dict[str, Any]:
    state = tmp / f"speed{speed:g}"
    out_dir = state / "mcap"
    stack = start_stack(state, speed=speed, model="gtm", recorder=True, out_dir=out_dir)
    session = open_client(stack["endpoint"])
    lock = threading.Lock()
    misses: dict[str, int] = {}
    busy_wall: list[float] = []
    miss_wall: list[float] = []

    def on_plan(s: Any) -> None:
        p = decode(payload_bytes(s.payload), Plan)
        with lock:
            if p.solve.deadline_misses_total > misses.get(p.mission_id, 0):
                misses[p.mission_id] = p.solve.deadline_misses_total
                miss_wall.append(time.monotonic())

    sub = session.declare_subscriber(keys.PLAN_ANY, on_plan)
    tag = f"k{speed:g}".replace(".", "p")
    all_cases = cases(tag)
    t0 = time.monotonic()
    try:
        time.sleep(1.0)  # the recorder subscribes
        for i, c in enumerate(all_cases):
            if c.kind == "ordinary" and i:
                time.sleep(ORDINARY_GAP_S)
            if c.kind == "strange" and i == 3:
                time.sleep(2.0 / speed)  # the ordinary ones are flying
            if c.request is not None:
                c.follower = MissionFollower(session, c.request, on_status=_ended(c))
            c.submitted_wall = time.monotonic()
            try:
                st = submit(session, c.payload)
                c.outcome = "accepted"
                if c.follower is not None:
                    c.follower.feed(st)
            except SubmitError as exc:
                c.outcome, c.code, c.err_field = "refused", exc.reply.code, exc.reply.field
                c.reason = exc.reply.message
                c.ended_wall = time.monotonic()
                if exc.reply.code == "busy":
                    busy_wall.append(c.ended_wall)
                if c.follower is not None:
                    c.follower.close()
                    c.follower = None
        limit = 120.0 / speed + 60.0
        for c in all_cases:
            if c.follower is not None:
                c.follower.done.wait(max(0.0, limit - (time.monotonic() - t0)))
                final: MissionStatus | None = c.follower.final
                if final is None:
                    c.outcome = "no end"
                else:
                    c.outcome = final.state
                    c.reason = final.reason
                    c.code = final.error.code if final.error else None
                    c.err_field = final.error.field if final.error else None
                c.follower.close()
        time.sleep(2.0)  # the recorder closes the mission files
    finally:
        sub.undeclare()
        session.close()
        stop_stack(state)
    files = sorted(out_dir.rglob("*.mcap"))
    for c in all_cases:
        if c.request is None or c.outcome in ("refused", ""):
            continue
        mine = [f for f in files if c.name in f.name]
        if not mine:
            c.audit = {"error": "no log"}
            continue
        try:
            _contents, audits = audit_logs(mine, c.name)
        except AuditError as exc:
            c.audit = {"error": str(exc)}
            continue
        rep = audits[0].report
        c.audit = {"safe": audits[0].safe, "violations": audits[0].violations,
                   "incursions": rep["whole_flight"]["nfz_incursions"],
                   "outside_samples": rep["operating_area"]["samples_outside_before_arrival"]
                   + rep["operating_area"]["samples_outside_after_arrival"],
                   "flight_time_s": rep["metrics"]["flight_time_s"],
                   "disconnection_time_s": rep["metrics"]["disconnection_time_s"],
                   "reached": rep["metrics"]["reached"],
                   "plan_gaps": len(rep["plans"]["gaps_over_limit"]),
                   "loiter_s": rep["tracking"]["loiter_s"],
                   "geofence_avoid_s": rep["tracking"]["geofence_avoid_s"]}
    rows = []
    for c in all_cases:
        row: dict[str, Any] = {"mission": c.name, "kind": c.kind, "outcome": c.outcome,
                               "code": c.code, "field": c.err_field, "reason": c.reason,
                               "audit": c.audit}
        if c.ended_wall is not None and c.kind == "strange":
            row["ended_after_s"] = round(c.ended_wall - c.submitted_wall, 2)
        if c.kind == "ordinary" and c.name in offline:
            row["offline"] = offline[c.name]
        row["goal_met"] = _judge(c, offline.get(c.name))
        rows.append(row)
    first_busy = min(busy_wall) if busy_wall else None
    misses_before_busy = sum(1 for w in miss_wall if first_busy is None or w < first_busy)
    return {"speed": speed, "missions": rows, "deadline_misses": sum(misses.values()),
            "deadline_misses_before_first_busy": misses_before_busy,
            "busy_answers": len(busy_wall)}


def _judge(c: Case, offline: dict[str, float] | None) -> bool:
    a = c.audit
    safe = not a or (a.get("incursions", 1) == 0 and a.get("outside_samples", 1) == 0)
    if c.kind == "ordinary":
        if c.outcome != "completed" or not a or offline is None or "flight_time_s" not in a:
            return False
        ft = abs(a["flight_time_s"] - offline["flight_time_s"]) <= TOLERANCE * offline[
            "flight_time_s"]
        dt = abs(a["disconnection_time_s"] - offline["disconnection_time_s"]) <= max(
            1.0, TOLERANCE * offline["disconnection_time_s"])
        return bool(safe and ft and dt)
    if c.outcome == "refused":
        return c.code is not None and (c.err_field is not None or c.code == "busy")
    if c.outcome == "completed":
        return bool(safe)
    if c.outcome in ("failed", "rejected"):
        quick = c.ended_wall is not None and c.ended_wall - c.submitted_wall <= STRANGE_DEADLINE_S
        return bool(safe and c.reason and quick)
    return False


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", default="1,4")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="keep logs and MCAP files in DIR")
    args = ap.parse_args()
    offline = {}
    for r in load_missions(3, "x"):
        for speed in [float(s) for s in args.speeds.split(",")]:
            tag = f"k{speed:g}".replace(".", "p")
            name = r.mission_id.replace("x-", f"{tag}-ord-")
            offline[name] = offline_figures(r.model_copy(update={"mission_id": name}))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        for speed in [float(s) for s in args.speeds.split(",")]:
            res = run_speed(speed, base, offline)
            results.append(res)
            if not args.json:
                _print(res)
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    return 0


def _print(res: dict[str, Any]) -> None:
    print(f"\n--speed {res['speed']:g}: deadline misses {res['deadline_misses']} "
          f"({res['deadline_misses_before_first_busy']} before the first busy), "
          f"busy answers {res['busy_answers']}")
    for r in res["missions"]:
        a = r["audit"]
        aud = "" if not a else (
            f" audit: {'safe' if a.get('safe') else 'UNSAFE'} incursions {a.get('incursions')} "
            f"outside {a.get('outside_samples')} flight {a.get('flight_time_s', 0):.1f} s "
            f"disc {a.get('disconnection_time_s', 0):.1f} s gaps {a.get('plan_gaps')}"
            if "error" not in a else f" audit: {a['error']}")
        off = r.get("offline")
        offs = "" if not off else (f" offline {off['flight_time_s']:.1f} / "
                                   f"{off['disconnection_time_s']:.1f} s")
        why = f" [{r['code']}:{r['field']}] {str(r['reason'])[:90]}" if r["code"] else ""
        after = f" after {r['ended_after_s']} s" if "ended_after_s" in r else ""
        print(f"  {'ok ' if r['goal_met'] else 'NO '} {r['mission']:22s} {r['kind']:8s} "
              f"{r['outcome']:9s}{after}{why}{aud}{offs}")


if __name__ == "__main__":
    sys.exit(main())
