"""Recorder and audit speed (docs/recorder.md, "Figures"). Prints a table and, last, one JSON line.

1. Bare mcap writer and the Recorder without a bus, on the same telemetry payloads.
2. The recorder process on a real bus: a Python router-mode session on a free loopback port,
   a publisher process sending 20 Hz telemetry for V vehicles (each in its own mission, plus
   4 Hz plans per 50 vehicles), the recorder in its own process. Drops = published − written;
   lag = last receive time in the log − the publisher's end, i.e. whether it kept up live.
3. ``skytether audit`` of a 1-hour, 20 Hz log (72,000 telemetry, 14,400 plans of 120 nodes).

    .venv/bin/python benchmarks/recorder.py [--quick] [--vehicles 500,1000,1500] [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mcap.writer import Writer  # noqa: E402
from tqdm import tqdm  # noqa: E402

from planners.scenarios import default_mission  # noqa: E402
from schemas import (  # noqa: E402
    HorizonState,
    MissionRecord,
    MissionStatus,
    Plan,
    SolveStats,
    Telemetry,
)
from services.bus import keys  # noqa: E402
from services.bus.session import open_router  # noqa: E402
from services.recorder.core import Recorder  # noqa: E402

TELEMETRY_HZ = 20.0


def _telemetry(vid: str, mid: str, seq: int, t: float) -> bytes:
    return Telemetry(
        vehicle_id=vid, mission_id=mid, seq=seq, t_s=t, x_m=500 + 300 * math.cos(t / 13),
        y_m=-200 + 300 * math.sin(t / 13), heading_deg=(t * 4.4) % 360, roll_deg=12.0,
        airspeed_m_s=23.1, airspeed_ref_m_s=23.15, pitch_deg=1.1, pitch_ref_deg=1.0,
        connected=True, serving_station="bs01", plan_sequence=seq // 5,
    ).model_dump_json().encode()


def _plan(mid: str, seq: int, t: float, nodes: int = 120) -> bytes:
    hz = [HorizonState(t_s=t + 0.05 * k, x_m=500 + 300 * math.cos((t + 0.05 * k) / 13),
                       y_m=-200 + 300 * math.sin((t + 0.05 * k) / 13), heading_deg=10.0,
                       roll_deg=12.0, roll_cmd_deg=12.5) for k in range(nodes)]
    return Plan(mission_id=mid, planner_id="p1", sequence=seq, valid_from_s=t, step_s=0.05,
                horizon=hz, solve=SolveStats(status="Solve_Succeeded", solve_ms=30.0 + seq % 17)
                ).model_dump_json().encode()


def bench_offline(n: int = 30_000) -> dict[str, float]:
    payloads = [_telemetry("uav1", "m1", i, i / TELEMETRY_HZ) for i in range(2000)]
    with tempfile.TemporaryDirectory() as d:
        with open(Path(d) / "bare.mcap", "wb") as fh:
            w = Writer(fh)
            w.start()
            sid = w.register_schema("skytether.Telemetry", "jsonschema", b"{}")
            cid = w.register_channel("t", "json", sid)
            t0 = time.perf_counter()
            for i in range(n):
                w.add_message(cid, i, payloads[i % 2000], i)
            w.finish()
            bare = n / (time.perf_counter() - t0)
        rec = Recorder(Path(d) / "rec", 512.0, "bench")
        rec.learn_request(default_mission(mission_id="m1"))
        key = keys.telemetry("uav1")
        t0 = time.perf_counter()
        for i in range(n):
            rec.on_sample(key, payloads[i % 2000], time.time_ns())
        rec.tick()
        rec.close()
        offline = n / (time.perf_counter() - t0)
    return {"bare_writer_msg_s": bare, "recorder_no_bus_msg_s": offline}


PUBLISHER = r"""
import json, math, sys, time
sys.path.insert(0, sys.argv[1])
from services.bus.session import open_client
from services.bus import keys
from benchmarks.recorder import _telemetry, _plan
import zenoh
endpoint, vehicles, seconds = sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
cc = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}[sys.argv[5]]
s = open_client(endpoint)
pubs = [s.declare_publisher(keys.telemetry(f"v{i:04d}"), congestion_control=cc)
        for i in range(vehicles)]
# pre-built payloads (one per vehicle per step would cost the publisher more than the recorder)
steps = int(seconds * 20)
tmpl = [[_telemetry(f"v{i:04d}", f"bm{i:04d}", k, k / 20) for k in range(20)]
        for i in range(min(vehicles, 50))]
plan_payload = _plan("bm0000", 0, 0.0)
time.sleep(0.5)
sent = 0
t0 = time.monotonic()
start_ns = time.time_ns()
for k in range(steps):
    for i, p in enumerate(pubs):
        p.put(tmpl[i % len(tmpl)][k % 20].replace(b'"bm%04d"' % (i % len(tmpl)), b'"bm%04d"' % i, 1)
              if i >= len(tmpl) else tmpl[i][k % 20])
        sent += 1
    if k % 5 == 0:
        for m in range(0, vehicles, 50):
            s.put(keys.plan(f"bm{m:04d}"), plan_payload, congestion_control=cc)
            sent += 1
    lag = t0 + (k + 1) / 20 - time.monotonic()
    if lag > 0:
        time.sleep(lag)
elapsed = time.monotonic() - t0
print(json.dumps({"sent": sent, "elapsed_s": elapsed, "end_ns": time.time_ns(),
                  "start_ns": start_ns}))
s.close()
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def bench_bus(vehicles: int, seconds: float, split: str, congestion: str = "block"
              ) -> dict[str, float | int | str]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router(endpoint)
    req0 = default_mission()

    def on_query(q):
        mid = str(q.key_expr).rsplit("/", 1)[-1]
        req = req0.model_copy(update={"mission_id": mid})
        q.reply(q.key_expr, MissionRecord(request=req, status=MissionStatus(
            mission_id=mid, state="flying")).model_dump_json())

    qbl = router.declare_queryable(keys.mission("*"), on_query)
    with tempfile.TemporaryDirectory() as d:
        rec = subprocess.Popen(
            [sys.executable, "-m", "services.cli.main", "serve", "recorder", "--json",
             "--connect", endpoint, "--out", d, "--instance", "bench", "--split", split],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                if any(r.ok for r in router.liveliness().get(keys.alive("recorder", "bench"),
                                                           timeout=1.0)):
                    break
                time.sleep(0.05)
            pub = subprocess.run(
                [sys.executable, "-c", PUBLISHER, str(REPO), endpoint, str(vehicles), str(seconds),
                 congestion],
                cwd=REPO, capture_output=True, text=True, timeout=seconds * 4 + 60)
            if pub.returncode != 0:
                raise RuntimeError(pub.stderr[-2000:])
            p = json.loads(pub.stdout.strip().splitlines()[-1])
            time.sleep(1.0)
            cpu = _cpu_s(rec.pid)
        finally:
            os.kill(rec.pid, signal.SIGTERM)
            out, _ = rec.communicate(timeout=120)
        stats = json.loads(out.strip().splitlines()[-1])
        last_log_ns = _last_log_time(Path(d))
    qbl.undeclare()
    router.close()
    return {
        "vehicles": vehicles, "split": split, "seconds": seconds, "congestion": congestion,
        "offered_msg_s": p["sent"] / p["elapsed_s"], "published": p["sent"],
        "received": stats["received"], "written": stats["written"],
        "drops": p["sent"] - stats["written"],
        "lag_s": (last_log_ns - p["end_ns"]) / 1e9,
        "recorder_cpu_s": cpu, "files": len(stats["files"]),
    }


def _last_log_time(folder: Path) -> int:
    """Receive time of the last telemetry message written (the recorder stamps log time when
    it takes a sample off the bus, so this shows how far behind it ran)."""
    from mcap.reader import make_reader

    last = 0
    for f in folder.glob("*.mcap"):
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            topics = [c.topic for c in summary.channels.values() if c.topic.endswith("/telemetry")]
            for _, _, msg in reader.iter_messages(topics=topics, log_time_order=False):
                last = max(last, msg.log_time)
    return last


def make_hour_log(folder: Path, hours: float = 1.0) -> Path:
    """A 1-hour, 20 Hz log of one mission, written by the real Recorder (no bus)."""
    req = default_mission(mission_id="hour")
    rec = Recorder(folder, 4096.0, "bench")
    rec.learn_request(req)
    t0 = time.time_ns()
    n = int(hours * 3600 * TELEMETRY_HZ)
    rec.on_sample(keys.status("hour"), MissionStatus(mission_id="hour", state="flying"
                                                     ).model_dump_json().encode(), t0)
    for k in tqdm(range(n), desc="1-hour log", unit="msg", mininterval=1.0):
        t = k / TELEMETRY_HZ
        if k % 5 == 0:
            rec.on_sample(keys.plan("hour"), _plan("hour", k // 5, t), t0 + int(t * 1e9))
        rec.on_sample(keys.telemetry("uav1"), _telemetry("uav1", "hour", k, t), t0 + int(t * 1e9))
        if k % 2000 == 0:
            rec.tick()
    stats = rec.close()
    return Path(stats.files[0])


def bench_audit(path: Path) -> dict[str, float]:
    from services.audit import audit_logs

    t0 = time.perf_counter()
    _, [a] = audit_logs([path])
    in_process = time.perf_counter() - t0
    t0 = time.perf_counter()
    proc = subprocess.run([str(REPO / ".venv/bin/skytether"), "audit", str(path), "--json"],
                          capture_output=True, text=True)
    cli = time.perf_counter() - t0
    return {"audit_in_process_s": in_process, "audit_cli_s": cli, "audit_exit": proc.returncode,
            "log_mb": path.stat().st_size / 1e6, "telemetry_samples":
            a.report["telemetry"]["samples"], "plans": a.report["plans"]["count"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", default="1000,1250,1500,2000")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="fewer, shorter runs")
    args = ap.parse_args()
    counts = [int(v) for v in args.vehicles.split(",")]
    if args.quick:
        counts, args.seconds = [500, 1000], 5.0
    result: dict[str, object] = {"offline": bench_offline(), "load_avg_start": os.getloadavg()}
    runs = []
    plan = [(v, split) for split in ("none", "mission") for v in counts]
    plan.append((1000, "mission-drop"))
    for v, split in tqdm(plan, desc="bus runs"):
        if split == "mission-drop":
            runs.append(bench_bus(v, args.seconds, "mission", congestion="drop"))
        else:
            runs.append(bench_bus(v, args.seconds, split))
    result["bus"] = runs

    def highest(split: str) -> float:
        ok = [r["offered_msg_s"] for r in runs if r["split"] == split
              and r["congestion"] == "block" and r["drops"] == 0 and float(r["lag_s"]) < 1.0
              and float(r["offered_msg_s"]) >= 0.97 * int(r["vehicles"]) * 20.0]
        return float(max(ok, default=0.0))

    result["highest_rate_0_drops_msg_s"] = {"none": highest("none"),
                                            "mission": highest("mission")}
    with tempfile.TemporaryDirectory() as d:
        result["audit_1h"] = bench_audit(make_hour_log(Path(d)))

    off = result["offline"]
    print(f"bare mcap writer            {off['bare_writer_msg_s']:>10,.0f} msg/s")
    print(f"Recorder, no bus            {off['recorder_no_bus_msg_s']:>10,.0f} msg/s")
    print(f"{'vehicles':>8} {'split':>8} {'cc':>5} {'offered/s':>10} {'published':>10} "
          f"{'written':>10} {'drops':>6} {'lag s':>6} {'cpu s':>6} {'files':>5}")
    for r in runs:
        print(f"{r['vehicles']:>8} {r['split']:>8} {r['congestion']:>5} "
              f"{r['offered_msg_s']:>10,.0f} {r['published']:>10} {r['written']:>10} "
              f"{r['drops']:>6} {r['lag_s']:>6.2f} {r['recorder_cpu_s']:>6.1f} {r['files']:>5}")
    hi = result["highest_rate_0_drops_msg_s"]
    print(f"highest offered rate with 0 drops and < 1 s lag: {hi['none']:,.0f} msg/s "
          f"(--split none), {hi['mission']:,.0f} msg/s (--split mission)")
    result["load_avg_end"] = os.getloadavg()
    au = result["audit_1h"]
    print(f"audit of a 1-hour 20 Hz log ({au['log_mb']:.1f} MB): {au['audit_in_process_s']:.2f} s "
          f"in process, {au['audit_cli_s']:.2f} s as `skytether audit` (exit {au['audit_exit']})")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
