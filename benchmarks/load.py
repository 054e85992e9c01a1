"""Load benchmark: K concurrent missions with N planners on this machine.

    python benchmarks/load.py [--missions 5,10,20,40] [--planners 1,2] [--json] [--speed 1]
    python benchmarks/load.py --fill [--speed 4]   # as many as the planner admits

For each (N, K): missions admitted and completed (the others got ``busy``), replan deadline
misses (from the plans' SolveStats), the plan age at the vehicle (each flying telemetry sample:
its mission time less the ``valid_from_s`` of the plan it flies, p50/p99/max, also in replan
periods), plan latency p50/p99 (telemetry that triggered a replan → the plan arriving at a bus
client), CPU seconds and peak resident memory of each service (the planner counted with its
worker processes), and next to them the wake-up jitter of a bare loop (a separate process
sleeping 5 ms at a time, its lateness p50/p99/max): what this machine's scheduler does to any
timer in the same minutes. The K missions fly the default map from starts spread along the
south-west, to targets spread along the north-east, so the aircraft do not share one path.
With ``--fill`` K is as many as the planner admits, submitted one a second until the first
``busy``: the planner's own admitted capacity.

With ``--record DIR`` every run's MCAP is kept; with ``--console`` the web console runs too and
its CPU and memory are reported. The router's CPU and memory are reported beside the services':
the figures behind the containers' resource requests.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _stack import cpu_seconds, peak_rss_mb, percentile, start_stack, stop_stack

from planners.escape import check_start_escape
from planners.scenarios import default_mission
from schemas import MissionRequest, Plan, Telemetry
from services.bus import keys
from services.bus.codec import decode, payload_bytes
from services.bus.session import open_client
from services.client import MissionFollower, fetch_record, submit_request


def missions(k: int, tag: str) -> list[MissionRequest]:
    base = default_mission()
    out = []
    for i in range(k):
        doc = base.model_dump()
        f = i / max(1, k - 1)
        doc["mission_id"], doc["vehicle_id"] = f"{tag}-{i}", f"uav-{tag}-{i}"
        doc["start"] = {
            "x_m": 50.0 + 250.0 * f,
            "y_m": -650.0 + 30.0 * ((i * 7) % 5),
            "heading_deg": 45.0,
        }
        doc["target"] = {"x_m": 950.0 - 250.0 * f, "y_m": 250.0 - 30.0 * ((i * 3) % 5)}
        try:
            req: MissionRequest | None = MissionRequest.model_validate(doc)
        except ValueError:  # a start or target in a zone
            req = None
        if req is None or check_start_escape(req) is not None:  # or heading into one: defaults
            doc["start"], doc["target"] = base.start.model_dump(), base.target.model_dump()
            req = MissionRequest.model_validate(doc)
        out.append(req)
    return out


def _offline(req_json: str) -> tuple[str, float, float]:
    """One mission flown offline (``skytether plan``'s flight): (id, flight s, disconnection s)."""
    from planners.trajectory.offline import fly_offline

    req = MissionRequest.model_validate_json(req_json)
    m = fly_offline(req).metrics
    return req.mission_id, m.flight_time_s, m.disconnection_time_s


def offline_flights(reqs: list[MissionRequest], processes: int) -> dict[str, tuple[float, float]]:
    """Every mission's offline flight and disconnection time, over ``processes`` processes;
    identical requests (all but the id) are flown once."""
    key = {r.mission_id: r.model_copy(update={"mission_id": "x", "vehicle_id": "x"})
           .model_dump_json() for r in reqs}
    unique = sorted(set(key.values()))
    with mp.get_context("spawn").Pool(processes) as pool:
        flown = {j: (f, d) for j, (_i, f, d) in zip(unique, pool.map(_offline, unique),
                                                    strict=True)}
    return {mid: flown[j] for mid, j in key.items()}


def against_offline(finals: dict[str, tuple[float, float, float]],
                    offline: dict[str, tuple[float, float]]) -> dict[str, object]:
    """Completed missions' flight and disconnection time against their offline flights."""
    flight, disc, within = [], [], 0
    for mid, (f, d, _out) in finals.items():
        of, od = offline[mid]
        df = 100.0 * (f - of) / of
        dd = 100.0 * (d - od) / max(od, 1e-9)
        flight.append(df)
        disc.append(d - od)
        within += abs(df) <= 2.0 and (abs(dd) <= 2.0 or abs(d - od) <= 0.25)
    if not flight:
        return {"missions": 0}
    return {"missions": len(flight),
            "flight_pct": {"median": round(percentile(flight, 50), 2),
                           "max_abs": round(max(abs(x) for x in flight), 2)},
            "disconnection_s": {"median": round(percentile(disc, 50), 2),
                                "max_abs": round(max(abs(x) for x in disc), 2)},
            "within_2pct": within}


FILL_GAP_S = 1.0
"""``--fill``: wall seconds between submissions."""


def _jitter(stop: object, out: object, period_s: float = 0.005) -> None:
    """Sleep ``period_s`` at a time until ``stop`` is set (the lateness of each wake-up, ms);
    every 20th wake-up also spin 5 ms of CPU and note the CPU share it got (CPU / wall)."""
    late, share = [], []
    k = 0
    while not stop.is_set():  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        time.sleep(period_s)
        late.append((time.perf_counter() - t0 - period_s) * 1e3)
        k += 1
        if k % 20 == 0:
            w0, c0 = time.perf_counter(), time.process_time()
            while time.process_time() - c0 < 0.005:
                pass
            share.append(0.005 / max(1e-9, time.perf_counter() - w0))
    out.put((late, share))  # type: ignore[attr-defined]


class JitterReference:
    """The bare-loop wake-up jitter in a process of its own, for the length of a run."""

    def __enter__(self) -> JitterReference:
        ctx = mp.get_context("spawn")
        self._stop, self._out = ctx.Event(), ctx.Queue()
        self._proc = ctx.Process(target=_jitter, args=(self._stop, self._out), daemon=True)
        self._proc.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        late, share = self._out.get(timeout=30)
        self._proc.join(timeout=10)
        self.figures = {"p50": round(percentile(late, 50), 2),
                        "p99": round(percentile(late, 99), 2),
                        "max": round(max(late), 2) if late else 0.0, "samples": len(late),
                        "cpu_share_p50": round(percentile(share, 50), 2),
                        "cpu_share_p10": round(percentile(share, 10), 2)}


def run(n: int, k: int, speed: float, tmp: Path, record: Path | None = None,
        fill: bool = False, console: bool = False,
        offline: Callable[[list[MissionRequest]], dict[str, tuple[float, float]]] | None = None,
        ) -> dict[str, object]:
    state = tmp / f"n{n}-k{k}"
    stack = start_stack(state, planners=n, speed=speed, model="gtm", recorder=record is not None,
                        out_dir=None if record is None else record / f"n{n}-k{k}",
                        console=console)
    pids = {p.instance: p.pid for p in stack["processes"]}
    session = open_client(stack["endpoint"])
    lock = threading.Lock()
    tel_wall: dict[tuple[str, float], float] = {}
    latency: list[float] = []
    last_misses: dict[str, int] = {}
    miss_times: list[float] = []  # mission time of each plan that reported a new miss
    avoid: dict[str, int] = {}  # telemetry samples in which the vehicle's geofence acted
    valid_from: dict[tuple[str, int], float] = {}
    flown: list[tuple[str, int | None, float, str]] = []  # (mission, plan seq, t_s, mode)

    def on_tel(s: object) -> None:
        t = decode(payload_bytes(s.payload), Telemetry)  # type: ignore[attr-defined]
        with lock:
            tel_wall[(t.mission_id, round(t.t_s, 6))] = time.perf_counter()
            if t.mode == "avoid":
                avoid[t.mission_id] = avoid.get(t.mission_id, 0) + 1
            if t.mode in ("tracking", "loiter", "avoid"):
                flown.append((t.mission_id, t.plan_sequence, t.t_s, t.mode))

    def on_plan(s: object) -> None:
        now = time.perf_counter()
        p = decode(payload_bytes(s.payload), Plan)  # type: ignore[attr-defined]
        with lock:
            valid_from[(p.mission_id, p.sequence)] = p.valid_from_s
            t0 = tel_wall.get((p.mission_id, round(p.valid_from_s, 6)))
            if t0 is not None and p.valid_from_s > 0:
                latency.append((now - t0) * 1e3)
            new = p.solve.deadline_misses_total - last_misses.get(p.mission_id, 0)
            if new > 0:
                last_misses[p.mission_id] = p.solve.deadline_misses_total
                miss_times.extend([p.valid_from_s] * new)

    subs = [
        session.declare_subscriber(keys.TELEMETRY_ANY, on_tel),
        session.declare_subscriber(keys.PLAN_ANY, on_plan),
    ]
    cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
    try:
        reqs = missions(k, f"n{n}k{k}")
        followers = [MissionFollower(session, r) for r in reqs]
        t0 = time.perf_counter()
        busy = 0
        for f, r in zip(followers, reqs, strict=True):
            if fill and busy:
                f.done.set()
                continue
            try:
                f.feed(submit_request(session, r))
            except Exception:
                busy += 1
                f.done.set()
            if fill:  # one at a time: the planner prices each on what the others measured
                time.sleep(FILL_GAP_S)
        for f in followers:
            f.done.wait(600 / speed)
        wall = time.perf_counter() - t0
        completed = sum(1 for f in followers if f.final and f.final.state == "completed")
        outcomes: dict[str, int] = {}
        for f in followers:
            if f.final is not None and f.final.state not in ("completed", "rejected"):
                why = f"{f.final.state}: {(f.final.reason or '')[:90]}"
                outcomes[why] = outcomes.get(why, 0) + 1
        misses = solves = 0
        incursions = 0
        finals: dict[str, tuple[float, float, float]] = {}
        unsafe: list[str] = []
        for f, r in zip(followers, reqs, strict=True):
            if f.final is None or f.final.state == "rejected":
                continue
            rec = fetch_record(session, r.mission_id)
            if rec.last_plan is not None:
                misses += rec.last_plan.solve.deadline_misses_total
            if f.final.metrics is not None:
                if f.final.state == "completed":
                    fm = f.final.metrics
                    finals[r.mission_id] = (fm.flight_time_s, fm.disconnection_time_s,
                                            fm.outside_area_s)
                solves += f.final.metrics.solves
                incursions += f.final.metrics.nfz_incursions
                if f.final.metrics.nfz_incursions:
                    unsafe.append(r.mission_id)
        usage = {
            name: {
                "cpu_s": round(cpu_seconds(pid) - cpu0[name], 1),
                "peak_rss_mb": round(peak_rss_mb(pid), 1),
            }
            for name, pid in pids.items()
        }
        for f in followers:
            f.close()
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        stop_stack(state)
    ages = sorted(t - valid_from[(mid, seq)] for mid, seq, t, _m in flown
                  if seq is not None and (mid, seq) in valid_from)
    period = reqs[0].planner.replan_period_s
    admitted = sum(1 for f in followers
                   if any(st.state == "accepted" for st in f.statuses))
    flown_s = sum(f for f, _d, _o in finals.values())
    cpu = {role: sum(u["cpu_s"] for name, u in usage.items() if name.startswith(role))
           for role in ("planner", "vehicle")}
    return {
        "planners": n,
        "missions": k,
        "mission_seconds": round(flown_s, 1),
        "cpu_per_mission_s": {role: round(c / flown_s, 4) if flown_s else None
                              for role, c in cpu.items()},
        "outside_area_s": round(sum(o for _f, _d, o in finals.values()), 2),
        "vs_offline": against_offline(finals, offline(reqs)) if offline else None,
        "admitted": admitted,
        "completed": completed,
        "not_completed": outcomes,
        "busy": busy,
        "plan_age_s": {"p50": round(percentile(ages, 50), 3),
                       "p99": round(percentile(ages, 99), 3),
                       "max": round(ages[-1], 3) if ages else None,
                       "p99_periods": round(percentile(ages, 99) / period, 2),
                       "samples": len(ages)},
        "loiter_samples": sum(1 for f in flown if f[3] == "loiter"),
        "deadline_misses": misses,
        "solves": solves,
        "incursions": incursions,
        "missions_with_incursions": unsafe,
        "geofence_avoid_samples": dict(sorted(avoid.items())),
        "plan_latency_ms": {
            "p50": round(percentile(latency, 50), 1),
            "p99": round(percentile(latency, 99), 1),
        },
        "wall_s": round(wall, 1),
        "miss_mission_times_s": sorted(round(t, 2) for t in miss_times),
        "services": usage,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fill", action="store_true",
                    help="submit (up to the largest --missions) until the planner says busy")
    ap.add_argument("--missions", default="5,10,20,40")
    ap.add_argument("--planners", default="1,2")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--record", type=Path, default=None,
                    help="also run the recorder, MCAP logs into DIR/nN-kK/ (for skytether audit)")
    ap.add_argument("--console", action="store_true",
                    help="also run the web console (its CPU and memory in the table)")
    ap.add_argument("--logs", type=Path, default=None,
                    help="keep each run's service logs in DIR/nN-kK/logs/ (default: discarded)")
    ap.add_argument("--no-offline", action="store_true",
                    help="skip flying each completed mission offline for comparison")
    ap.add_argument("--processes", type=int, default=2,
                    help="processes for the offline flights (after each run)")
    ap.add_argument("--png", type=Path, default=None,
                    help="write the curve (completed, CPU per mission-second, plan age) here")
    args = ap.parse_args()
    compare = None if args.no_offline else (lambda reqs: offline_flights(reqs, args.processes))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = str(args.logs) if args.logs is not None else tmp
        counts = [int(x) for x in args.missions.split(",")]
        if args.fill:
            counts = [max(counts)]
        for n in [int(x) for x in args.planners.split(",")]:
            for k in counts:
                with JitterReference() as jit:
                    row = run(n, k, args.speed, Path(d), args.record, fill=args.fill,
                              console=args.console, offline=compare)
                row["bare_loop_late_ms"] = jit.figures
                rows.append(row)
                if not args.json:
                    age, jf = row["plan_age_s"], row["bare_loop_late_ms"]
                    print(
                        f"N={n} K={k:3d}: admitted {row['admitted']}, completed "
                        f"{row['completed']} (busy {row['busy']}), deadline misses "
                        f"{row['deadline_misses']} of {row['solves']} solves, plan latency p50 "
                        f"{row['plan_latency_ms']['p50']} ms p99 "  # type: ignore[index]
                        f"{row['plan_latency_ms']['p99']} ms, {row['wall_s']} s wall",
                        flush=True,
                    )
                    print(f"      plan age at the vehicle p50 {age['p50']} s p99 "  # type: ignore[index]
                          f"{age['p99']} s ({age['p99_periods']} periods) max "  # type: ignore[index]
                          f"{age['max']} s; bare-loop wake-up late p50 {jf['p50']} ms p99 "  # type: ignore[index]
                          f"{jf['p99']} ms max {jf['max']} ms, CPU share p50 "  # type: ignore[index]
                          f"{jf['cpu_share_p50']} p10 {jf['cpu_share_p10']}",  # type: ignore[index]
                          flush=True)
                    if row["not_completed"]:
                        print(f"      admitted, not completed: {row['not_completed']}", flush=True)
                    cpm, vo = row["cpu_per_mission_s"], row["vs_offline"]
                    print(f"      CPU per mission-second: planner {cpm['planner']} vehicle "  # type: ignore[index]
                          f"{cpm['vehicle']} core; {row['mission_seconds']} mission-s flown; "  # type: ignore[index]
                          f"outside the area {row['outside_area_s']} s", flush=True)
                    if vo:
                        print(f"      against offline: {vo}", flush=True)
                    if row["missions_with_incursions"] or row["geofence_avoid_samples"]:
                        print(f"      incursions in {row['missions_with_incursions']}, geofence "
                              f"acted (samples) {row['geofence_avoid_samples']}")
                    times = row["miss_mission_times_s"]
                    if times:
                        more = f" … ({len(times)} in all)" if len(times) > 12 else ""
                        print(f"      misses at mission times {times[:12]}{more}")
                    for name, u in row["services"].items():  # type: ignore[attr-defined]
                        print(
                            f"      {name:12s} cpu {u['cpu_s']:7.1f} s  peak RSS "
                            f"{u['peak_rss_mb']:7.1f} MB",
                            flush=True,
                        )
    if args.png is not None:
        plot(rows, args.png)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def plot(rows: list[dict[str, object]], path: Path) -> None:
    """Completed and admitted missions, CPU per mission-second and plan age p99 against K."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for n in sorted({int(r["planners"]) for r in rows}):  # type: ignore[call-overload]
        rs = sorted((r for r in rows if r["planners"] == n), key=lambda r: r["missions"])  # type: ignore[arg-type,return-value]
        k = [r["missions"] for r in rs]
        axes[0].plot(k, [r["completed"] for r in rs], "o-", label=f"completed, N={n}")
        axes[0].plot(k, [r["admitted"] for r in rs], "x--", label=f"admitted, N={n}")
        for role, mark in (("planner", "o-"), ("vehicle", "s--")):
            axes[1].plot(k, [r["cpu_per_mission_s"][role] for r in rs], mark,  # type: ignore[index]
                         label=f"{role}, N={n}")
        axes[2].plot(k, [r["plan_age_s"]["p99_periods"] for r in rs], "o-",  # type: ignore[index]
                     label=f"N={n}")
    axes[0].plot([0, max(int(r["missions"]) for r in rows)], [0, max(int(r["missions"])  # type: ignore[call-overload]
                 for r in rows)], ":", color="grey", label="submitted")  # type: ignore[call-overload]
    axes[0].set(xlabel="missions submitted K", ylabel="missions", title="admitted and completed")
    axes[1].set(xlabel="missions submitted K", ylabel="core-s per mission-s",
                title="CPU per mission-second")
    axes[2].axhline(2.0, color="grey", ls=":")
    axes[2].set(xlabel="missions submitted K", ylabel="replan periods",
                title="plan age at the vehicle, p99")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
