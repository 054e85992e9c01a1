"""Mesh benchmark: one router against a line of three, and placement under uneven load.

    python benchmarks/mesh.py [--part latency|load|all] [--missions 40] [--json]

latency: two topologies up side by side, submissions alternating between them: one router with
the client, two planners and the fleet; a line of routers A–B–C with the client at A, a planner
at B, a planner and the fleet at C. For each submission: the accepted reply (a get round trip
through the mesh) and the first plan at the client, p50/p99/max per topology. Each mission is
aborted at its first plan: this measures the bus and the first solve, not flights.

load: two planners with room for ``--capacity`` missions each; missions of uneven length (a
short hop or a long crossing, in a fixed random order) submitted every ``--every`` s. A
submission is refused ``busy`` either because every planner is full or while the total of
missions in flight is below the total capacity: the second kind is the goal's count (0).
Balanced placement (rendezvous hashing with bounded loads) against the rendezvous owner alone,
one after the other on the same schedule.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _stack import percentile
from load import missions as spread_missions

from planners.escape import check_start_escape
from schemas import MissionRequest, MissionStatus, Plan
from services.bus import keys
from services.bus.codec import decode, payload_bytes
from services.bus.mesh import mesh, nearest_first, write_config
from services.bus.session import open_client
from services.client import SubmitError, abort, submit_request
from services.stack import Proc, free_port, spawn, stop_pids, wait_alive, wait_for_port

ENDED = {"completed", "failed", "aborted"}


def _routers(specs: list[Any], logs: Path, tag: str) -> list[Proc]:
    procs = []
    for s in specs:
        args = ["router", "--listen", s.endpoint]
        if s.peers:
            args += ["--connect", ",".join(s.peers), "--config",
                     str(write_config(s, logs / f"{tag}-mesh"))]
        procs.append(spawn("router", f"{tag}-{s.name}", args, logs))
    for s in specs:
        wait_for_port(int(s.endpoint.rsplit(":", 1)[1]))
    return procs


def _service(role: str, name: str, connect: str, logs: Path, *extra: str) -> Proc:
    return spawn(role, name, ["serve", role, "--connect", connect, "--instance", name, *extra],
                 logs)


class Watch:
    """Statuses and plans of every mission, stamped on arrival."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.first_plan: dict[str, float] = {}
        self.states: dict[str, list[str]] = {}
        self.changed = threading.Event()

        def on_plan(s: Any) -> None:
            p = decode(payload_bytes(s.payload), Plan)
            with self.lock:
                self.first_plan.setdefault(p.mission_id, time.perf_counter())
            self.changed.set()

        def on_status(s: Any) -> None:
            st = decode(payload_bytes(s.payload), MissionStatus)
            with self.lock:
                self.states.setdefault(st.mission_id, []).append(st.state)
            self.changed.set()

        self._subs = [session.declare_subscriber(keys.PLAN_ANY, on_plan),
                      session.declare_subscriber(keys.STATUS_ANY, on_status)]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def latency(n: int, logs: Path) -> dict[str, Any]:
    one = mesh([f"tcp/127.0.0.1:{free_port()}"], layout="full")
    line = mesh([f"tcp/127.0.0.1:{free_port()}" for _ in range(3)], layout="line")
    procs = _routers(one, logs, "one") + _routers(line, logs, "line")
    single = one[0].endpoint
    at = [",".join(nearest_first(line, i)) for i in range(3)]
    procs += [
        _service("planner", "one-p0", single, logs, "--workers", "1"),
        _service("planner", "one-p1", single, logs, "--workers", "1"),
        _service("planner", "line-pB", at[1], logs, "--workers", "1"),
        _service("planner", "line-pC", at[2], logs, "--workers", "1"),
    ]
    out: dict[str, Any] = {}
    sessions = {}
    try:
        wait_alive(single, {"planner": 2})
        wait_alive(at[0], {"planner": 2})
        sessions = {"one router": open_client(single), "line of three": open_client(at[0])}
        watches = {name: Watch(s) for name, s in sessions.items()}
        reqs = spread_missions(n, "lat")
        times: dict[str, dict[str, list[float]]] = {
            name: {"accepted_ms": [], "first_plan_ms": []} for name in sessions}
        warm = 2  # the first missions build each planner's NLP: not counted
        for i, req in enumerate(reqs):
            for name, session in sessions.items():
                r = req.model_copy(update={"mission_id": f"{name[:4].strip()}-{req.mission_id}"})
                t0 = time.perf_counter()
                submit_request(session, r)
                t1 = time.perf_counter()
                w = watches[name]
                deadline = time.monotonic() + 30
                while r.mission_id not in w.first_plan and time.monotonic() < deadline:
                    w.changed.wait(0.05)
                    w.changed.clear()
                with w.lock:
                    t2 = w.first_plan.get(r.mission_id)
                abort(session, r.mission_id)
                if i >= warm and t2 is not None:
                    times[name]["accepted_ms"].append((t1 - t0) * 1e3)
                    times[name]["first_plan_ms"].append((t2 - t0) * 1e3)
        for name, t in times.items():
            out[name] = {k: {"p50": round(percentile(v, 50), 2), "p99": round(percentile(v, 99), 2),
                             "max": round(max(v), 2) if v else None, "n": len(v)}
                         for k, v in t.items()}
        base = out["one router"]["first_plan_ms"]["p99"]
        out["first_plan_p99_ratio"] = round(out["line of three"]["first_plan_ms"]["p99"] / base, 3)
        for w in watches.values():
            w.close()
    finally:
        for s in sessions.values():
            s.close()
        stop_pids([p.pid for p in procs if p.role != "router"])
        stop_pids([p.pid for p in procs if p.role == "router"])
    return out


def uneven(n: int, seed: int) -> list[MissionRequest]:
    """Missions alternating at random between a short hop and a long crossing."""
    rng = random.Random(seed)
    out = []
    for i, req in enumerate(spread_missions(n, f"ld{seed}")):
        if rng.random() < 0.5:  # short: 250 m ahead of the start, along its heading
            doc = req.model_dump()
            doc["target"] = {"x_m": req.start.x_m + 177.0, "y_m": req.start.y_m + 177.0}
            doc["mission_id"] = f"short-{i}"
            try:
                short = MissionRequest.model_validate(doc)
                if check_start_escape(short) is None:
                    req = short
            except ValueError:
                pass
        out.append(req)
    return out


def load(n: int, capacity: int, every_s: float, placement: str, logs: Path,
         seed: int) -> dict[str, Any]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs = _routers(mesh([ep], layout="full"), logs, f"load-{placement}")
    extra = ("--workers", "1", "--max-missions", str(capacity), "--placement", placement)
    procs += [_service("planner", f"{placement}-p{i}", ep, logs, *extra) for i in range(2)]
    procs.append(_service("vehicle", f"{placement}-v", ep, logs, "--model", "kinematic"))
    session = None
    try:
        wait_alive(ep, {"planner": 2, "vehicle": 1})
        session = open_client(ep)
        watch = Watch(session)
        accepted: list[str] = []
        busy_full = busy_with_room = 0
        in_flight_at_submit: list[int] = []
        for req in uneven(n, seed):
            with watch.lock:
                flying = sum(1 for m in accepted if not ENDED & set(watch.states.get(m, [])))
            in_flight_at_submit.append(flying)
            try:
                submit_request(session, req)
                accepted.append(req.mission_id)
            except SubmitError as exc:
                if exc.reply.code != "busy":
                    raise
                if flying < 2 * capacity:
                    busy_with_room += 1
                else:
                    busy_full += 1
            time.sleep(every_s)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            with watch.lock:
                ended = [m for m in accepted if ENDED & set(watch.states.get(m, []))]
            if len(ended) == len(accepted):
                break
            time.sleep(0.2)
        with watch.lock:
            completed = sum(1 for m in accepted if "completed" in watch.states.get(m, []))
        watch.close()
    finally:
        if session is not None:
            session.close()
        stop_pids([p.pid for p in procs if p.role != "router"])
        stop_pids([p.pid for p in procs if p.role == "router"])
    return {
        "placement": placement,
        "submitted": n,
        "accepted": len(accepted),
        "completed": completed,
        "busy_below_capacity": busy_with_room,
        "busy_all_full": busy_full,
        "mean_in_flight_at_submit": round(sum(in_flight_at_submit) / n, 2),
        "capacity_total": 2 * capacity,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("latency", "load", "all"), default="all")
    ap.add_argument("--missions", type=int, default=40, help="latency: submissions per topology")
    ap.add_argument("--load-missions", type=int, default=24, help="load: submissions")
    ap.add_argument("--capacity", type=int, default=3, help="load: missions per planner")
    ap.add_argument("--every", type=float, default=6.0, help="load: seconds between submissions")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp)
        if args.part in ("latency", "all"):
            result["latency"] = latency(args.missions, logs)
        if args.part in ("load", "all"):
            result["load"] = [load(args.load_missions, args.capacity, args.every, p, logs,
                                   args.seed) for p in ("balanced", "primary")]
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    if "latency" in result:
        lat = result["latency"]
        print("| topology | accepted p50 / p99 / max | first plan p50 / p99 / max | n |")
        print("|---|---|---|---|")
        for name in ("one router", "line of three"):
            a, f = lat[name]["accepted_ms"], lat[name]["first_plan_ms"]
            print(f"| {name} | {a['p50']} / {a['p99']} / {a['max']} ms | {f['p50']} / {f['p99']} "
                  f"/ {f['max']} ms | {f['n']} |")
        print(f"first plan p99, line / one: {lat['first_plan_p99_ratio']}")
    for row in result.get("load", []):
        print(f"{row['placement']:9s}: {row['accepted']}/{row['submitted']} accepted, "
              f"{row['completed']} completed, busy below capacity {row['busy_below_capacity']}, "
              f"busy all full {row['busy_all_full']} (mean in flight at submission "
              f"{row['mean_in_flight_at_submit']} of {row['capacity_total']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
