"""Bus benchmark: plan publish → vehicle receive latency, and concurrent missions sustained.

    python benchmarks/bus.py [--json] [--messages 2000] [--missions 5,10,20] [--speed 1]

Latency: a planner-side session puts real-size Plans (a 25-node horizon, as the planner
publishes) through a router process; a vehicle-side session decodes each into the pydantic
model. Reported from put() to decoded, p50/p99. Load: K missions submitted at once to a stack
of 1 planner + the vehicle fleet (GTM + MPC); per K: missions completed, replan deadline misses,
plan latency is not re-measured there (see benchmarks/load.py for the full sweep).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _stack import percentile, start_stack, stop_stack

from schemas import HorizonState, Plan, SolveStats, Waypoint
from services.bus import keys
from services.bus.codec import JSON, decode, encode, payload_bytes
from services.bus.session import open_client
from services.stack import free_port, spawn, stop_pids, wait_for_port


def sample_plan(seq: int, nodes: int = 25) -> Plan:
    horizon = [
        HorizonState(
            t_s=0.25 * k,
            x_m=10.0 * k,
            y_m=5.0 * k,
            heading_deg=30.0,
            roll_deg=10.0,
            roll_cmd_deg=15.0,
        )
        for k in range(nodes)
    ]
    return Plan(
        mission_id="bench",
        planner_id="p0",
        sequence=seq,
        valid_from_s=0.0,
        step_s=0.25,
        waypoints=[Waypoint(x_m=h.x_m, y_m=h.y_m) for h in horizon[::10]],
        horizon=horizon,
        solve=SolveStats(status="Solve_Succeeded", solve_ms=10.0),
    )


WAKEUP_PROBE = """
import json, time
late = []
end = time.perf_counter() + {seconds}
while time.perf_counter() < end:
    t0 = time.perf_counter()
    time.sleep(0.001)
    late.append((time.perf_counter() - t0 - 0.001) * 1e3)
late.sort()
n = len(late)
print(json.dumps({{"wakeups": n, "p50_ms": late[n // 2], "p99_ms": late[int(0.99 * n)],
                  "max_ms": late[-1], "over_2ms": sum(1 for x in late if x > 2.0) / n}}))
"""
"""A process that sleeps 1 ms at a time and records how late it wakes: what the machine adds to
any message delivery (a receiving thread wakes the same way), measured beside the latency run."""


def wakeup_probe(seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", WAKEUP_PROBE.format(seconds=seconds)],
                            stdout=subprocess.PIPE, text=True)


def plan_latency(n: int, tmp: Path) -> dict[str, Any]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = spawn("router", "router", ["router", "--listen", endpoint], tmp / "logs")
    try:
        wait_for_port(port)
        pub_s, sub_s = open_client(endpoint), open_client(endpoint)
        sent: dict[int, float] = {}
        lat: list[float] = []
        done = threading.Event()

        def on_plan(sample: object) -> None:
            plan = decode(payload_bytes(sample.payload), Plan)  # type: ignore[attr-defined]
            t = time.perf_counter()
            if plan.sequence in sent:
                lat.append((t - sent[plan.sequence]) * 1e3)
            if len(lat) >= n:
                done.set()

        sub = sub_s.declare_subscriber(keys.plan("bench"), on_plan)
        pub = pub_s.declare_publisher(keys.plan("bench"), encoding=JSON)
        time.sleep(0.5)
        payloads = [encode(sample_plan(i)) for i in range(n + 50)]
        size = len(payloads[0])
        for i in range(50):  # warm-up, not counted
            pub.put(payloads[i])
        time.sleep(0.3)
        lat.clear()
        probe = wakeup_probe(n * 0.0022)
        for i in range(50, n + 50):
            sent[i] = time.perf_counter()
            pub.put(payloads[i])
            time.sleep(0.002)  # 500 plans/s: 20 missions replanning at 4 Hz is 80/s
        done.wait(10)
        out, _ = probe.communicate(timeout=60)
        wakeup = json.loads(out)
        sub.undeclare()
        pub.undeclare()
        pub_s.close()
        sub_s.close()
    finally:
        stop_pids([router.pid])
    return {
        "messages": len(lat),
        "payload_bytes": size,
        "p50_ms": percentile(lat, 50),
        "p99_ms": percentile(lat, 99),
        "max_ms": max(lat) if lat else math.nan,
        "machine_wakeup_late_ms": wakeup,
    }


def concurrent_missions(k: int, speed: float, tmp: Path) -> dict[str, float]:
    from planners.scenarios import DEFAULT_START, default_mission
    from services.client import MissionFollower, fetch_record, submit_request

    state = tmp / f"stack-{k}"
    stack = start_stack(state, speed=speed)
    session = open_client(stack["endpoint"])
    try:
        reqs = []
        base = default_mission()
        for i in range(k):
            doc = base.model_dump()
            doc["mission_id"], doc["vehicle_id"] = f"load-{k}-{i}", f"uav-{k}-{i}"
            # spread the starts along the south edge so the aircraft do not share a path
            doc["start"] = {
                "x_m": DEFAULT_START.x_m + 3.0 * i,
                "y_m": DEFAULT_START.y_m,
                "heading_deg": DEFAULT_START.heading_deg,
            }
            reqs.append(type(base).model_validate(doc))
        followers = [MissionFollower(session, r) for r in reqs]
        t0 = time.perf_counter()
        for f, r in zip(followers, reqs, strict=True):
            f.feed(submit_request(session, r))
        for f in followers:
            f.done.wait(400 / speed)
        wall = time.perf_counter() - t0
        completed = sum(1 for f in followers if f.final and f.final.state == "completed")
        misses = 0
        for r in reqs:
            rec = fetch_record(session, r.mission_id)
            if rec.last_plan is not None:
                misses += rec.last_plan.solve.deadline_misses_total
        for f in followers:
            f.close()
    finally:
        session.close()
        stop_stack(state)
    return {
        "missions": k,
        "completed": completed,
        "deadline_misses": misses,
        "wall_s": round(wall, 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--messages", type=int, default=2000)
    ap.add_argument("--missions", default="", help="comma list of K, e.g. 5,10,20 (slow)")
    ap.add_argument("--speed", type=float, default=1.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        result: dict[str, object] = {"plan_latency": plan_latency(args.messages, tmp)}
        loads = [
            concurrent_missions(int(k), args.speed, tmp)
            for k in args.missions.split(",")
            if k.strip()
        ]
        if loads:
            result["concurrent"] = loads
            ok = [
                x["missions"]
                for x in loads
                if x["completed"] == x["missions"] and x["deadline_misses"] == 0
            ]
            result["max_missions_no_miss"] = max(ok) if ok else 0
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        lat = result["plan_latency"]
        print("plan publish -> vehicle decoded (through a router process)")
        print(
            f"  {lat['messages']} plans of {lat['payload_bytes']} B: p50 {lat['p50_ms']:.3f} ms"
            f"  p99 {lat['p99_ms']:.3f} ms  max {lat['max_ms']:.3f} ms"
        )
        w = lat["machine_wakeup_late_ms"]
        print(
            f"  meanwhile a 1 ms sleep woke late by p50 {w['p50_ms']:.3f} ms, p99 "
            f"{w['p99_ms']:.3f} ms, max {w['max_ms']:.1f} ms; {100 * w['over_2ms']:.2f} % "
            f"of {w['wakeups']} wake-ups over 2 ms late (the machine's share of the p99)"
        )
        for x in result.get("concurrent", []):  # type: ignore[attr-defined]
            print(
                f"  K={x['missions']:3d}: completed {x['completed']}, deadline misses "
                f"{x['deadline_misses']}, {x['wall_s']} s wall"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
