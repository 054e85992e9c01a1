"""Fleet simulator cost: CPU seconds per simulated aircraft-second at 20 Hz, the per-aircraft
loop next to the batched fleet, measured in one run. Prints a table, or one JSON object with
--json.

1. **Simulator**: N aircraft stepped 0.05 s at a time, either one ``simulator.aircraft.Aircraft``
   after another (what the vehicle service did before) or all at once by one
   ``simulator.fleet.Fleet.step``; the same aircraft and commands for both. Workload: the
   paper's 23.15 m/s (Froude-scaled GTM) at 243.84 m with the MPC (the service's defaults);
   aircraft i has a wind of (i·37 mod 9) m/s towards (i·53 mod 360)°, turbulence none / light /
   moderate in turn (seed i) and flies ±30° S-turns of period 40 s from its own phase.
   Reported per N and per implementation: CPU s per aircraft-second (process CPU time, median
   of the repeats, the two implementations alternating), the share of a core at 20 Hz, the
   wall time of one batched tick (p50 / p99), and memory: peak Python + numpy allocations
   (tracemalloc) and resident-set growth while building and flying N aircraft.
2. **Service tick** (``--service``, on by default): ``VehicleService._tick`` without the bus's
   subscribers — plan tracking, the geofence, the aircraft and the telemetry message encoded
   and ``put`` on a local Zenoh session — for K aircraft flying the default mission's offline
   plan (replanned every 0.25 s of mission time, as the planner does), with
   ``LoopFleet(GtmAircraft)`` (before) and ``GtmFleet`` (now); of which the aircraft step.

    .venv/bin/python benchmarks/fleet.py [--sizes 1,10,40,100,160] [--seconds 20] [--repeat 2]
        [--service-sizes 1,10,40,100] [--no-service] [--json]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tqdm import tqdm  # noqa: E402

from simulator.aircraft import Aircraft  # noqa: E402
from simulator.fleet import AircraftSpec, Fleet  # noqa: E402
from simulator.lateral import LateralState  # noqa: E402

TICK_S = 0.05
TURBULENCE = (None, "light", "moderate")


def spec(i: int) -> AircraftSpec:
    w, towards = float((i * 37) % 9), math.radians((i * 53) % 360)
    return AircraftSpec(
        wind=(w * math.cos(towards), w * math.sin(towards)),
        turbulence=TURBULENCE[i % 3],  # type: ignore[arg-type]
        seed=i,
        start=LateralState(0.0, 0.0, math.radians((i * 29) % 360)),
        altitude_m=243.84,
    )


def command(i: int, k: int) -> float:
    t = k * TICK_S + 2.9 * i
    return math.radians(30.0) * math.copysign(1.0, math.sin(2.0 * math.pi * t / 40.0))


class Loop:
    """The per-aircraft loop: one ``Aircraft`` after another."""

    def __init__(self, n: int) -> None:
        self.aircraft = []
        for i in range(n):
            s = spec(i)
            self.aircraft.append(Aircraft(wind=s.wind, turbulence=s.turbulence, seed=s.seed,
                                          start=s.start, altitude_m=s.altitude_m))  # fmt: skip

    def step(self, k: int) -> None:
        for i, ac in enumerate(self.aircraft):
            ac.step(command(i, k), TICK_S)


class Batched:
    """The batched fleet: one ``Fleet.step`` for all aircraft."""

    def __init__(self, n: int) -> None:
        self.fleet = Fleet()
        for i in range(n):
            self.fleet.add(i, spec(i))
        self.n = n

    def step(self, k: int) -> None:
        self.fleet.step({i: command(i, k) for i in range(self.n)}, TICK_S)


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def simulate(kind: Callable[[int], Any], n: int, ticks: int) -> dict[str, float]:
    """CPU and wall time of ``ticks`` steps after a 1 s warm-up; each tick's wall time."""
    sim = kind(n)
    warm = round(1.0 / TICK_S)
    for k in range(warm):
        sim.step(k)
    gc.collect()
    walls = []
    c0, w0 = time.process_time(), time.perf_counter()
    for k in range(warm, warm + ticks):
        t0 = time.perf_counter()
        sim.step(k)
        walls.append(time.perf_counter() - t0)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    aircraft_s = n * ticks * TICK_S
    return {"cpu_s": cpu, "wall_s": wall, "cpu_per_aircraft_s": cpu / aircraft_s,
            "tick_p50_ms": float(np.percentile(walls, 50)) * 1e3,
            "tick_p99_ms": float(np.percentile(walls, 99)) * 1e3}  # fmt: skip


def memory(kind: Callable[[int], Any], n: int) -> dict[str, float]:
    """Peak traced allocations (Python + numpy) and RSS growth building and flying 1 s."""
    gc.collect()
    r0 = rss_mb()
    tracemalloc.start()
    sim = kind(n)
    for k in range(round(1.0 / TICK_S)):
        sim.step(k)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out = {"traced_peak_mb": peak / 2**20, "rss_growth_mb": rss_mb() - r0}
    del sim
    gc.collect()
    return out


def simulator_rows(sizes: list[int], seconds: float, repeat: int, quiet: bool
                   ) -> list[dict[str, Any]]:  # fmt: skip
    ticks = round(seconds / TICK_S)
    rows = []
    jobs = [(n, r) for n in sizes for r in range(repeat)]
    runs: dict[tuple[int, str], list[dict[str, float]]] = {}
    for n, r in tqdm(jobs, desc="simulator", disable=quiet):
        order = [("loop", Loop), ("fleet", Batched)]
        for name, kind in order if r % 2 == 0 else order[::-1]:
            runs.setdefault((n, name), []).append(simulate(kind, n, ticks))
    for n in sizes:
        row: dict[str, Any] = {"n": n, "seconds": seconds, "repeats": repeat}
        for name, kind in (("loop", Loop), ("fleet", Batched)):
            rs = runs[(n, name)]
            per = float(np.median([x["cpu_per_aircraft_s"] for x in rs]))
            row[name] = {
                "cpu_per_aircraft_s": per,
                "cpu_per_aircraft_s_all": [x["cpu_per_aircraft_s"] for x in rs],
                "core_share_at_20hz": per * n,
                "tick_p50_ms": float(np.median([x["tick_p50_ms"] for x in rs])),
                "tick_p99_ms": float(np.median([x["tick_p99_ms"] for x in rs])),
                **memory(kind, n),
            }
        row["speedup"] = row["loop"]["cpu_per_aircraft_s"] / row["fleet"]["cpu_per_aircraft_s"]
        rows.append(row)
    return rows


# ---------------------------------------------------------------------- the service tick


class TimedFleet:
    """A vehicle fleet whose ``step`` CPU time is added up."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.cpu_s = 0.0

    def build(self, request: Any) -> object:
        return self.inner.build(request)

    def add(self, mission_id: str, built: object) -> Any:
        return self.inner.add(mission_id, built)

    def remove(self, mission_id: str) -> None:
        self.inner.remove(mission_id)

    def step(self, commands: Mapping[str, float], dt_s: float) -> None:
        c0 = time.process_time()
        self.inner.step(commands, dt_s)
        self.cpu_s += time.process_time() - c0


def offline_plans(seconds: float) -> tuple[Any, list[Any]]:
    """The default mission and, every 0.25 s of mission time, a 6 s plan of 0.05 s nodes cut
    from its offline flight (``skytether plan``'s receding-horizon loop)."""
    from planners.scenarios import default_mission
    from planners.trajectory.offline import fly_offline
    from schemas import HorizonState, Plan, SolveStats

    req = default_mission()
    run = fly_offline(req)
    every = round(TICK_S / 0.01)
    t, x, y = run.t[::every], run.x[::every], run.y[::every]
    psi, phi, cmd = run.psi[::every], run.phi[::every], run.roll_cmd[::every]
    plans = []
    for j in range(int(seconds / 0.25) + 1):
        k0 = j * 5
        nodes = [
            HorizonState(t_s=float(t[k]), x_m=float(x[k]), y_m=float(y[k]),
                         heading_deg=math.degrees(psi[k]), roll_deg=math.degrees(phi[k]),
                         roll_cmd_deg=math.degrees(cmd[k]))
            for k in range(k0, min(k0 + 120, len(t)))
        ]
        if not nodes:
            break
        plans.append(Plan(mission_id=req.mission_id, planner_id="bench", sequence=j,
                          valid_from_s=float(t[k0]), step_s=TICK_S, horizon=nodes,
                          solve=SolveStats(status="bench", solve_ms=0.0)))  # fmt: skip
    return req, plans


def service_tick(k_missions: int, kind: str, req: Any, plans: list[Any], ticks: int,
                 session: Any) -> dict[str, float]:  # fmt: skip
    from planners.geofence import Geofence
    from services.bus import keys
    from services.bus.codec import JSON
    from services.vehicle.fleet import GtmFleet, LoopFleet
    from services.vehicle.models import make_aircraft
    from services.vehicle.service import SimVehicle, VehicleService, VehicleSettings

    inner = GtmFleet() if kind == "fleet" else LoopFleet(lambda r: make_aircraft(r, "gtm"))
    fleet = TimedFleet(inner)
    svc = VehicleService(session, f"bench-{kind}", VehicleSettings(model="gtm"), fleet=fleet)
    for i in range(k_missions):
        mid = f"{kind}-{i}"
        r = req.model_copy(update={"mission_id": mid, "vehicle_id": f"uav-{mid}"})
        aircraft = fleet.add(mid, fleet.build(r))
        svc._publishers[mid] = session.declare_publisher(keys.telemetry(r.vehicle_id),
                                                         encoding=JSON)  # fmt: skip
        svc.vehicles[mid] = SimVehicle(request=r, aircraft=aircraft, geofence=Geofence(r),
                                       plan=plans[0])  # fmt: skip
    warm = round(1.0 / TICK_S)

    def tick(k: int) -> None:
        plan = plans[min(k // 5, len(plans) - 1)]  # a new plan every 0.25 s
        for v in svc.vehicles.values():
            v.plan = plan
        svc._tick()
        svc.counters["ticks"] += 1

    for k in range(warm):
        tick(k)
    gc.collect()
    fleet.cpu_s = 0.0
    c0 = time.process_time()
    for k in range(warm, warm + ticks):
        tick(k)
    cpu = time.process_time() - c0
    for p in svc._publishers.values():
        p.undeclare()
    aircraft_s = k_missions * ticks * TICK_S
    return {"cpu_per_aircraft_s": cpu / aircraft_s,
            "step_cpu_per_aircraft_s": fleet.cpu_s / aircraft_s,
            "core_share_at_20hz": cpu / (ticks * TICK_S),
            "avoid_ticks": svc.counters["avoid_ticks"],
            "loiter_ticks": svc.counters["loiter_ticks"]}  # fmt: skip


def service_rows(sizes: list[int], seconds: float, repeat: int, quiet: bool
                 ) -> list[dict[str, Any]]:  # fmt: skip
    import zenoh

    req, plans = offline_plans(seconds + 2.0)
    ticks = min(round(seconds / TICK_S), 5 * (len(plans) - 1) - round(1.0 / TICK_S))
    conf = zenoh.Config()  # a lone peer: puts are encoded and sent, no router CPU counted
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    rows = []
    try:
        runs: dict[tuple[int, str], list[dict[str, float]]] = {}
        jobs = [(k, r) for k in sizes for r in range(repeat)]
        for k, r in tqdm(jobs, desc="service tick", disable=quiet):
            order = ["loop", "fleet"] if r % 2 == 0 else ["fleet", "loop"]
            for name in order:
                runs.setdefault((k, name), []).append(
                    service_tick(k, name, req, plans, ticks, session))
        for k in sizes:
            row: dict[str, Any] = {"k": k, "seconds": ticks * TICK_S}
            for name in ("loop", "fleet"):
                rs = runs[(k, name)]
                row[name] = {key: float(np.median([x[key] for x in rs])) for key in rs[0]}
            rows.append(row)
    finally:
        session.close()
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,10,40,100,160", help="fleet sizes N")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=2, help="runs per size and implementation")
    ap.add_argument("--service-sizes", default="1,10,40,100", help="missions K (service tick)")
    ap.add_argument("--no-service", action="store_true", help="skip the service-tick part")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    res: dict[str, Any] = {"simulator": simulator_rows(sizes, args.seconds, args.repeat,
                                                       args.json)}  # fmt: skip
    if not args.no_service:
        ks = [int(x) for x in args.service_sizes.split(",")]
        res["service_tick"] = service_rows(ks, args.seconds, args.repeat, args.json)
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print("\nSimulator: CPU per simulated aircraft-second (ms), share of a core at 20 Hz, "
          "tick wall p50/p99, memory")  # fmt: skip
    print(f"{'N':>4} | {'loop ms/s':>9} {'core':>6} | {'fleet ms/s':>10} {'core':>6} "
          f"{'tick p50':>8} {'p99':>6} | {'speedup':>7} | {'loop MB':>8} {'fleet MB':>8}")
    for r in res["simulator"]:
        lo, fl = r["loop"], r["fleet"]
        print(f"{r['n']:>4} | {lo['cpu_per_aircraft_s'] * 1e3:>9.2f} "
              f"{lo['core_share_at_20hz']:>6.3f} | {fl['cpu_per_aircraft_s'] * 1e3:>10.2f} "
              f"{fl['core_share_at_20hz']:>6.3f} {fl['tick_p50_ms']:>6.2f}ms "
              f"{fl['tick_p99_ms']:>4.1f}ms | {r['speedup']:>6.1f}x | "
              f"{lo['traced_peak_mb']:>8.1f} {fl['traced_peak_mb']:>8.1f}")  # fmt: skip
    if "service_tick" in res:
        print("\nService tick (tracking + geofence + aircraft + telemetry put): CPU per "
              "aircraft-second (ms), of which the aircraft step")  # fmt: skip
        print(f"{'K':>4} | {'loop':>7} {'step':>6} {'core':>6} | {'fleet':>7} {'step':>6} "
              f"{'core':>6}")  # fmt: skip
        for r in res["service_tick"]:
            lo, fl = r["loop"], r["fleet"]
            print(f"{r['k']:>4} | {lo['cpu_per_aircraft_s'] * 1e3:>7.2f} "
                  f"{lo['step_cpu_per_aircraft_s'] * 1e3:>6.2f} {lo['core_share_at_20hz']:>6.3f}"
                  f" | {fl['cpu_per_aircraft_s'] * 1e3:>7.2f} "
                  f"{fl['step_cpu_per_aircraft_s'] * 1e3:>6.2f} "
                  f"{fl['core_share_at_20hz']:>6.3f}")  # fmt: skip
    print(f"\npeak RSS of this process: {res['peak_rss_mb']:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
