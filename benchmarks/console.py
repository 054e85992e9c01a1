"""Console benchmark: telemetry → drawn on the page latency, and the console's CPU and memory
with N live aircraft.

    python benchmarks/console.py [--json] [--aircraft 20] [--seconds 30] [--warmup 10]

A router and a console run as processes (``skytether router``, ``skytether serve console``);
this process plays the fleet: N aircraft publishing Telemetry at 20 Hz of wall time, a Plan
(120-node horizon) per aircraft at 4 Hz, statuses, and a MissionRecord queryable so the console
learns each request (and computes its guidance route, as with a real planner). Headless Chromium
opens the page with ``?bench``: the page stamps every telemetry sample with the time of the
animation frame that drew it. Latency = that stamp − the put() time (one clock: same machine).
Two runs side by side: the page alone, and the page plus a Foxglove client subscribed to every
channel. CPU = the console process's user+system seconds over the window; RSS = its peak.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _stack import cpu_seconds, peak_rss_mb, percentile

from planners.scenarios import default_mission
from schemas import (
    HorizonState,
    MissionRecord,
    MissionRequest,
    MissionStatus,
    Plan,
    SolveStats,
    Telemetry,
)
from services.bus import keys
from services.bus.codec import JSON, encode
from services.bus.session import open_client
from services.stack import free_port, spawn, stop_pids, wait_for_port

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


class Fleet:
    """N fake aircraft on circles over the default map, published from one thread."""

    def __init__(self, session: Any, n: int) -> None:
        self.session = session
        base = default_mission()
        self.requests: list[MissionRequest] = [
            base.model_copy(update={"mission_id": f"bench-{i:02d}", "vehicle_id": f"uav-{i:02d}"})
            for i in range(n)]
        self.sent: dict[tuple[str, int], float] = {}
        self.stop = threading.Event()
        self.records = {r.mission_id: r for r in self.requests}
        self.queryable = session.declare_queryable(keys.MISSION_ANY, self._record)

    def _record(self, query: Any) -> None:
        mid = keys.mission_id_of(str(query.key_expr))
        req = self.records.get(mid or "")
        if req is not None:
            rec = MissionRecord(request=req, status=MissionStatus(
                mission_id=req.mission_id, state="flying", planner_id="bench"))
            query.reply(keys.mission(req.mission_id), encode(rec), encoding=JSON)

    def run(self) -> None:
        for r in self.requests:
            self.session.put(keys.status(r.mission_id), encode(MissionStatus(
                mission_id=r.mission_id, state="flying", planner_id="bench")), encoding=JSON)
        seq = 0
        t0 = time.monotonic()
        while not self.stop.is_set():
            seq += 1
            t = seq * 0.05
            for i, r in enumerate(self.requests):
                a = 0.05 * t + i * 2 * math.pi / len(self.requests)
                x, y = 500 + 300 * math.cos(a), -200 + 300 * math.sin(a)
                tel = Telemetry(vehicle_id=r.vehicle_id, mission_id=r.mission_id, seq=seq,
                                t_s=t, x_m=x, y_m=y, heading_deg=math.degrees(a) + 90,
                                roll_deg=10.0, airspeed_m_s=23.15,
                                connected=(seq // 40 + i) % 3 != 0)
                payload = encode(tel)
                self.sent[(r.vehicle_id, seq)] = time.time() * 1e3
                self.session.put(keys.telemetry(r.vehicle_id), payload, encoding=JSON)
                if seq % 5 == i % 5:
                    self.session.put(keys.plan(r.mission_id), encode(self._plan(r, seq, x, y, a)),
                                     encoding=JSON)
            delay = t0 + seq * 0.05 - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    @staticmethod
    def _plan(r: MissionRequest, seq: int, x: float, y: float, a: float) -> Plan:
        horizon = [HorizonState(t_s=seq * 0.05 + 0.05 * k, x_m=x - 1.1 * k * math.sin(a),
                                y_m=y + 1.1 * k * math.cos(a), heading_deg=0.0, roll_deg=0.0,
                                roll_cmd_deg=0.0) for k in range(120)]
        return Plan(mission_id=r.mission_id, planner_id="bench", sequence=seq,
                    valid_from_s=seq * 0.05, step_s=0.05, horizon=horizon,
                    solve=SolveStats(status="Solve_Succeeded", solve_ms=30.0))


async def foxglove_client(url: str, stop: threading.Event, counts: dict[str, int]) -> None:
    import aiohttp

    async with aiohttp.ClientSession() as http, http.ws_connect(
            url, protocols=["foxglove.sdk.v1"]) as ws:
        subscribed: set[int] = set()
        while not stop.is_set():
            try:
                msg = await ws.receive(timeout=0.5)
            except TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.TEXT:
                doc = json.loads(msg.data)
                if doc["op"] == "advertise":
                    new = [c["id"] for c in doc["channels"] if c["id"] not in subscribed]
                    subscribed.update(new)
                    await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c, "channelId": c} for c in new]}))
            elif msg.type == aiohttp.WSMsgType.BINARY:
                counts["messages"] = counts.get("messages", 0) + 1
            else:
                return


def one_run(n: int, seconds: float, warmup: float, with_foxglove: bool) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="skytether-console-bench-"))
    ports: set[int] = set()
    while len(ports) < 3:  # free_port() may hand out one number twice before anything binds
        ports.add(free_port())
    router_port, port, fox_port = sorted(ports)
    endpoint = f"tcp/127.0.0.1:{router_port}"
    router = spawn("router", "router", ["router", "--listen", endpoint], tmp)
    procs = [router.pid]
    sessions: list[Any] = []
    fox_counts: dict[str, int] = {}
    try:
        wait_for_port(int(endpoint.rsplit(":", 1)[1]))
        console = spawn("console", "console", [
            "serve", "console", "--connect", endpoint, "--instance", "console-bench",
            "--listen", f"127.0.0.1:{port}", "--foxglove", f"127.0.0.1:{fox_port}"], tmp)
        procs.insert(0, console.pid)
        wait_for_port(port)
        session = open_client(endpoint)
        sessions.append(session)
        fleet = Fleet(session, n)
        feeder = threading.Thread(target=fleet.run, daemon=True)
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                str(tmp / "chromium"), executable_path="/usr/bin/chromium", headless=True,
                args=CHROMIUM_FLAGS, viewport={"width": 1400, "height": 850})
            page = ctx.new_page()
            page.goto(f"http://127.0.0.1:{port}/?bench")
            page.wait_for_function("document.getElementById('conn').dataset.state === 'open'")
            feeder.start()
            fox_stop = threading.Event()
            fox_thread = None
            if with_foxglove:
                fox_thread = threading.Thread(target=lambda: asyncio.run(foxglove_client(
                    f"ws://127.0.0.1:{fox_port}", fox_stop, fox_counts)), daemon=True)
                fox_thread.start()
            time.sleep(warmup)
            page.evaluate("window.skytether.store.missions.size")
            t_start_ms = time.time() * 1e3
            cpu0, w0 = cpu_seconds(console.pid), time.monotonic()
            time.sleep(seconds)
            cpu1, w1 = cpu_seconds(console.pid), time.monotonic()
            t_end_ms = time.time() * 1e3
            drawn = page.evaluate("window.skytether.drawLog")
            draw_ms = page.evaluate("window.skytether.view.drawMs")
            aircraft_shown = page.evaluate(
                "[...window.skytether.store.missions.values()].length")
            fleet.stop.set()
            fox_stop.set()
            ctx.close()
        feeder.join(5)
        if fox_thread is not None:
            fox_thread.join(5)
        fleet.queryable.undeclare()
        rss = peak_rss_mb(console.pid)
    finally:
        for s in sessions:  # an open session keeps this process alive
            s.close()
        stop_pids(procs)
    lat = [d[2] - fleet.sent[(d[0], d[1])] for d in drawn
           if (d[0], d[1]) in fleet.sent and t_start_ms <= fleet.sent[(d[0], d[1])] <= t_end_ms]
    recv = [d[3] - fleet.sent[(d[0], d[1])] for d in drawn
            if (d[0], d[1]) in fleet.sent and t_start_ms <= fleet.sent[(d[0], d[1])] <= t_end_ms]
    published = sum(1 for v in fleet.sent.values() if t_start_ms <= v <= t_end_ms)
    return {
        "aircraft": n, "foxglove_client": with_foxglove, "window_s": round(w1 - w0, 1),
        "samples_published": published, "samples_drawn": len(lat),
        "missions_on_page": aircraft_shown,
        "latency_ms": {"p50": round(percentile(lat, 50), 1), "p99": round(percentile(lat, 99), 1),
                       "max": round(max(lat), 1) if lat else None},
        "received_ms": {"p50": round(percentile(recv, 50), 1),
                        "p99": round(percentile(recv, 99), 1)},
        "draw_ms": {"p50": round(percentile(draw_ms, 50), 1),
                    "p99": round(percentile(draw_ms, 99), 1)},
        "console_cpu_pct": round(100 * (cpu1 - cpu0) / (w1 - w0), 1),
        "console_peak_rss_mb": round(rss, 1),
        "foxglove_messages": fox_counts.get("messages") if with_foxglove else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--aircraft", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--warmup", type=float, default=10.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = [one_run(args.aircraft, args.seconds, args.warmup, fox) for fox in (False, True)]
    if args.json:
        print(json.dumps({"runs": runs}, indent=2))
        return 0
    print(f"{'run':24s} {'drawn/published':>16s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} "
          f"{'CPU %':>6s} {'peak MB':>8s}")
    for r in runs:
        name = f"{r['aircraft']} aircraft" + (" + Foxglove" if r["foxglove_client"] else "")
        lat = r["latency_ms"]
        print(f"{name:24s} {r['samples_drawn']:>7d}/{r['samples_published']:<8d} "
              f"{lat['p50']:>7.1f} {lat['p99']:>7.1f} {lat['max'] or 0:>7.1f} "
              f"{r['console_cpu_pct']:>6.1f} {r['console_peak_rss_mb']:>8.1f}")
    print(json.dumps({"runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
