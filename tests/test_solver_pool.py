"""services.planner.workers: real worker processes, paced first solves (issue 8 §3)."""

from __future__ import annotations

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
