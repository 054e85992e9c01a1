"""services.planner.workers: real worker processes, deadline order, placement, replacement."""

from __future__ import annotations

import json
import math
import threading

import pytest

from services.planner.workers import SolverPool

from conftest import quick_mission


@pytest.fixture()
def pool():
    p = SolverPool(1)
    p.warm()
    yield p
    p.shutdown()


def test_first_solves_are_paced_so_a_flying_mission_is_not_stuck_behind_a_burst(pool):
    """Three new missions arrive while one is flying on the same worker: their first solves
    (each builds a planner) go in one at a time, so the flying mission's replan runs second,
    not fourth; every mission still gets its plan."""
    done: list[str] = []
    lock = threading.Lock()

    def record(name):
        def cb(_f):
            with lock:
                done.append(name)
        return cb

    flying = quick_mission("m-fly", "v-fly")
    start = (flying.start.x_m, flying.start.y_m, math.radians(flying.start.heading_deg), 0.0)
    pool.solve("m-fly", flying.model_dump_json(), start, 0.0, first=True).result(timeout=60)

    futures = []
    for i in range(3):
        req = quick_mission(f"m-new{i}", f"v-new{i}", target=(420.0, -250.0))
        f = pool.solve(req.mission_id, req.model_dump_json(), start, 0.0, first=True)
        f.add_done_callback(record(req.mission_id))
        futures.append(f)
    replan = pool.solve("m-fly", flying.model_dump_json(), start, 0.25)
    replan.add_done_callback(record("m-fly"))
    results = [f.result(timeout=60) for f in [*futures, replan]]
    assert done.index("m-fly") == 1, done
    assert done[0] == "m-new0" and set(done) == {"m-fly", "m-new0", "m-new1", "m-new2"}
    for r in results:
        assert len(r["horizon"]) > 2 and not r["stats"]["fallback"]


def test_a_failing_first_solve_does_not_stall_the_ones_behind_it(pool):
    bad = quick_mission("m-bad", "v-bad").model_dump_json()
    good = quick_mission("m-good", "v-good")
    s = (good.start.x_m, good.start.y_m, 0.0, 0.0)
    f_bad = pool.solve("m-bad", bad[:-10], s, 0.0, first=True)  # truncated: fails in the worker
    f_good = pool.solve("m-good", good.model_dump_json(), s, 0.0, first=True)
    with pytest.raises(ValueError):
        f_bad.result(timeout=60)
    assert len(f_good.result(timeout=60)["horizon"]) > 2


def _start(req):
    return (req.start.x_m, req.start.y_m, math.radians(req.start.heading_deg), 0.0)


def test_waiting_replans_run_earliest_deadline_first():
    """While the worker builds a new mission's planner, three replans queue up; they run in
    the order of their deadlines, not of their arrival."""
    import time

    from services.planner.workers import PoolSettings

    p = SolverPool(PoolSettings(workers=1, spares=0))
    try:
        p.warm()
        reqs = [quick_mission(f"m{i}", f"v{i}") for i in range(3)]
        for r in reqs:
            p.solve(r.mission_id, r.model_dump_json(), _start(r), 0.0, first=True).result(60)
        done: list[str] = []
        lock = threading.Lock()

        def record(name):
            def cb(_f):
                with lock:
                    done.append(name)
            return cb

        new = quick_mission("m-new", "v-new", target=(420.0, -250.0))
        busy = p.solve("m-new", new.model_dump_json(), _start(new), 0.0, first=True)
        now = time.monotonic()
        futures = [busy]
        for r, dl in zip(reqs, (0.3, 0.5, 0.1), strict=True):
            f = p.solve(r.mission_id, r.model_dump_json(), _start(r), 0.25, deadline=now + dl)
            f.add_done_callback(record(r.mission_id))
            futures.append(f)
        for f in futures:
            f.result(60)
        assert done == ["m2", "m0", "m1"]
    finally:
        p.shutdown()


def test_a_new_map_is_built_on_an_idle_worker_and_a_dead_worker_is_replaced():
    import os
    import signal

    from schemas import MissionRequest
    from services.planner.workers import PoolSettings

    p = SolverPool(PoolSettings(workers=1, spares=1))
    try:
        p.warm()
        a = quick_mission("a", "va")
        doc = json.loads(quick_mission("b", "vb").model_dump_json())
        doc["map"]["base_stations"] = []
        b = MissionRequest.model_validate(doc)
        c = quick_mission("c", "vc", target=(420.0, -250.0))
        for r in (a, b, c):
            p.solve(r.mission_id, r.model_dump_json(), _start(r), 0.0, first=True).result(60)
        assert p.worker_of("a") == p.worker_of("c") != p.worker_of("b")
        # kill a's worker process: the next solve runs in a new process, rebuilt from the request
        victim = p.solve("a", a.model_dump_json(), _start(a), 0.25).result(60)["pid"]
        os.kill(victim, signal.SIGKILL)
        again = None
        for _ in range(3):  # the job in flight when the process died fails; then a new one
            try:
                again = p.solve("a", a.model_dump_json(), _start(a), 0.5).result(60)
                break
            except Exception:
                continue
        assert again is not None and again["pid"] != victim and len(again["horizon"]) > 2
        assert p.counters["replaced"] >= 1
    finally:
        p.shutdown()


def test_a_target_the_flyable_lattice_cannot_reach_in_time_is_refused_at_build(pool):
    """The closed-form reach bound (54.3 s) lets a 55.5 s time limit through; the lattice's
    shortest flight round a 250 m zone on the straight line (59.8 s) does not."""
    from planners.guidance import GuidanceInfeasible
    from planners.scenarios import default_mission
    from schemas import MissionRequest

    d = json.loads(default_mission(mission_id="wall", vehicle_id="vw").model_dump_json())
    s, t = d["start"], d["target"]
    mx, my = (s["x_m"] + t["x_m"]) / 2, (s["y_m"] + t["y_m"]) / 2
    d["map"]["no_fly_zones"] = [
        z for z in d["map"]["no_fly_zones"] if math.hypot(z["x_m"] - mx, z["y_m"] - my) > 400
    ] + [{"id": "wall", "x_m": mx, "y_m": my, "radius_m": 250.0}]
    d["planner"]["time_limit_s"] = 55.5
    req = MissionRequest.model_validate(d)
    with pytest.raises(GuidanceInfeasible, match=r"^planner\.time_limit_s: .* 59\.8 s"):
        pool.solve("wall", req.model_dump_json(), _start(req), 0.0, first=True).result(60)
