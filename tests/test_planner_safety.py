"""The planner service safe under odd input and load, with a real router, real workers and a
real vehicle fleet: refusals by name at admission, ``busy`` by cost, the fleet's clock speed
learnt from telemetry, and watchdogs that end every mission that would otherwise wait."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from schemas import ErrorReply, MissionRequest, MissionStatus, Telemetry
from services.bus import keys
from services.bus.codec import JSON, decode, encode, payload_bytes
from services.bus.session import open_client
from services.client import SubmitError, submit, submit_request
from services.planner.admission import AdmissionSettings
from services.planner.service import PlannerConfig, PlannerService, Watchdogs
from services.planner.workers import PoolSettings

from conftest import ServiceProcess, quick_mission, start, start_vehicle

pytestmark = pytest.mark.timeout(180)


class Statuses:
    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.items: list[MissionStatus] = []
        self.sub = session.declare_subscriber(keys.STATUS_ANY, self._add)

    def _add(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.items.append(decode(payload_bytes(sample.payload), MissionStatus))

    def final(self, mid: str, timeout_s: float) -> MissionStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                done = [s for s in self.items if s.mission_id == mid
                        and s.state in ("completed", "failed", "aborted", "rejected")]
            if done:
                return done[-1]
            time.sleep(0.05)
        raise TimeoutError(mid)


@contextmanager
def in_process(router_endpoint: str, cfg: PlannerConfig, instance: str = "p0"
               ) -> Iterator[tuple[PlannerService, zenoh.Session]]:
    """A planner in this process (its ledger, workers and watchdogs inspectable)."""
    session = open_client(router_endpoint)
    svc = PlannerService(session, instance, cfg)
    svc.start()
    try:
        yield svc, session
    finally:
        svc.stop()
        session.close()


@pytest.fixture
def planner_in_process(router_endpoint: str) -> Iterator[tuple[PlannerService, zenoh.Session]]:
    """An in-process planner with short watchdog bounds."""
    with in_process(router_endpoint, PlannerConfig(
            pool=PoolSettings(workers=1, spares=0),
            watchdogs=Watchdogs(first_telemetry_s=2.0, waiting_s=2.0))) as running:
        yield running


def test_strange_missions_are_refused_by_name_and_busy_is_by_cost(
        tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]) -> None:
    start(services, tmp_path, "serve", "planner", "--connect", router_endpoint, "--instance",
          "p0", "--workers", "1", "--capacity", "0.12")
    session = open_client(router_endpoint)
    try:
        base = json.loads(quick_mission("x", "vx").model_dump_json())
        against = math.degrees(math.atan2(base["start"]["y_m"] - base["target"]["y_m"],
                                          base["start"]["x_m"] - base["target"]["x_m"]))

        def with_(mid: str, **changes: object) -> bytes:
            d = json.loads(json.dumps(base)) | {"mission_id": mid, "vehicle_id": f"v-{mid}"}
            for path, value in changes.items():
                node = d
                *head, last = path.split("__")
                for k in head:
                    node = node[k]
                node[last] = value
            return json.dumps(d).encode()

        cases = [
            (with_("fast", vehicle__airspeed_m_s=1e6), "invalid_request", "vehicle.airspeed_m_s"),
            (with_("jitter", planner__replan_period_s=0.0001), "invalid_request",
             "planner.replan_period_s"),
            (with_("gale", wind={"speed_m_s": 22.0, "towards_deg": against}), "infeasible",
             "planner.time_limit_s"),
            (with_("huge", map__bounds={"x_min_m": -3000.0, "x_max_m": 3000.0,
                                        "y_min_m": -3000.0, "y_max_m": 3000.0}),
             "invalid_request", "map.bounds"),
            (with_("stiff", vehicle__bank_limit_deg=2.0), "infeasible",
             "vehicle.bank_limit_deg"),
        ]
        for payload, code, field in cases:
            with pytest.raises(SubmitError) as info:
                submit(session, payload)
            assert (info.value.reply.code, info.value.reply.field) == (code, field), info.value
        # a new default-horizon mission reserves ~0.105 solver-s/s: one fits in 0.12, two not
        assert submit_request(session, quick_mission("first", "v1")).state == "accepted"
        with pytest.raises(SubmitError) as info:
            submit_request(session, quick_mission("second", "v2"))
        reply = info.value.reply
        assert isinstance(reply, ErrorReply) and reply.code == "busy"
        assert "capacity is 0.12 solver-s/s" in reply.message
    finally:
        session.close()


def test_a_burst_of_busy_submissions_builds_nothing_in_the_workers(
        router_endpoint: str) -> None:
    """Refused missions get no warm copy: a burst of them must not fill the workers with
    builds while the admitted missions wait for their replans."""
    cfg = PlannerConfig(pool=PoolSettings(workers=1, spares=0),
                        admission=AdmissionSettings(workers=1, capacity_s_per_s=0.12))
    with in_process(router_endpoint, cfg) as (svc, session):
        assert submit_request(session, quick_mission("first", "v1")).state == "accepted"
        for k in range(6):
            with pytest.raises(SubmitError) as info:
                submit_request(session, quick_mission(f"burst-{k}", f"vb{k}"))
            assert info.value.reply.code == "busy"
        standby = [m for w in svc.pool._workers for m in w.standby]
        assert standby == [], standby
        assert svc.counters["busy"] == 6


def test_the_fleets_clock_speed_is_learnt_and_priced(
        tmp_path: Path, router_endpoint: str, services: list[ServiceProcess],
        planner_in_process: tuple[PlannerService, zenoh.Session]) -> None:
    svc, session = planner_in_process
    start_vehicle(services, tmp_path, router_endpoint, speed=4.0)
    statuses = Statuses(session)
    req = quick_mission("quick", "vq")
    submit_request(session, req)
    deadline = time.monotonic() + 30
    cost = None
    while time.monotonic() < deadline:
        cost = svc.admission.cost("quick")
        if cost is not None and cost.speed_measured:
            break
        time.sleep(0.1)
    assert cost is not None and cost.speed_measured
    assert 3.0 < cost.speed < 4.5, cost.speed  # ×4, less the wall-clock noise of the fleet
    assert svc.admission.fleet_speed() > 3.0
    final = statuses.final("quick", 60)
    assert final.state == "completed", final
    assert svc.admission.cost("quick") is None  # released


def test_a_vehicle_that_never_reports_or_never_takes_off_ends_the_mission(
        planner_in_process: tuple[PlannerService, zenoh.Session]) -> None:
    """No fleet at all: the first plan goes out and nobody answers; a fleet that only ever
    says ``waiting``: the mission ends too, each with its reason, within the bounds."""
    svc, session = planner_in_process
    statuses = Statuses(session)
    first_plan: list[float] = []
    plans = session.declare_subscriber(
        keys.plan("nobody"), lambda _s: first_plan.append(time.monotonic()))
    t0 = time.monotonic()
    submit_request(session, quick_mission("nobody", "v-nobody"))
    final = statuses.final("nobody", 40)
    ended = time.monotonic()
    plans.undeclare()
    assert final.state == "failed" and "never reported" in str(final.reason)
    # the stated bounds: a first plan within planning_s (30 s) of acceptance, then the end
    # first_telemetry_s (2 s here) after it, plus the watchdog's tick and the bus
    w = svc.config.watchdogs
    assert first_plan and first_plan[0] - t0 < w.planning_s
    assert ended - first_plan[0] < w.first_telemetry_s + 3.0, ended - first_plan[0]

    req = quick_mission("grounded", "v-grounded")
    submit_request(session, req)
    stop = threading.Event()

    def waiting_vehicle() -> None:
        seq = 0
        while not stop.is_set():
            tel = Telemetry(vehicle_id=req.vehicle_id, mission_id=req.mission_id, seq=seq,
                            t_s=0.0, x_m=req.start.x_m, y_m=req.start.y_m,
                            heading_deg=req.start.heading_deg, roll_deg=0.0,
                            airspeed_m_s=23.15, connected=True, mode="waiting")
            session.put(keys.telemetry(req.vehicle_id), encode(tel), encoding=JSON)
            seq += 1
            stop.wait(0.1)

    th = threading.Thread(target=waiting_vehicle, daemon=True)
    th.start()
    try:
        final = statuses.final("grounded", 30)
    finally:
        stop.set()
        th.join()
    assert final.state == "failed" and "still waiting" in str(final.reason)
    assert svc.counters["watchdog_failures"] >= 2


def test_a_request_the_workers_cannot_build_fails_at_once_with_the_reason(
        planner_in_process: tuple[PlannerService, zenoh.Session]) -> None:
    """A target ringed by zones passes the admission's checks; the first solve finds no route
    and the mission ends ``failed`` (``infeasible``, field ``target``) within seconds."""
    _svc, session = planner_in_process
    statuses = Statuses(session)
    d = json.loads(quick_mission("ringed", "v-ringed").model_dump_json())
    t = d["target"]
    d["map"]["no_fly_zones"] += [
        {"id": f"ring{i}", "x_m": t["x_m"] + 60 * dx, "y_m": t["y_m"] + 60 * dy,
         "radius_m": 40.0}
        for i, (dx, dy) in enumerate([(1, 0), (-1, 0), (0, 1), (0, -1), (0.7, 0.7),
                                      (-0.7, 0.7), (0.7, -0.7), (-0.7, -0.7)])]
    t0 = time.monotonic()
    submit_request(session, MissionRequest.model_validate(d))
    final = statuses.final("ringed", 30)
    assert final.state == "failed" and final.error is not None
    assert final.error.code == "infeasible" and final.error.field == "target", final.error
    assert time.monotonic() - t0 < 10.0


def test_a_successor_that_hears_the_placement_before_the_submission_builds_its_warm_copy(
        router_endpoint: str) -> None:
    """The primary's ``accepted`` status can reach the successor before the submission does
    (two routes through the router): the successor still builds its warm copy."""
    from services.planner.ownership import ranking

    # builds as nice as the solves: a build 10 nicer waits for the rest of the suite's CPU
    with in_process(router_endpoint, PlannerConfig(
            pool=PoolSettings(workers=1, spares=0, build_nice=0)), "pb") as (svc, session):
        token = session.liveliness().declare_token(keys.alive("planner", "pa"))
        try:
            mid = next(f"race-{i}" for i in range(100)
                       if ranking(f"race-{i}", ["pa", "pb"]) == ["pa", "pb"])
            deadline = time.monotonic() + 10
            while "pa" not in svc.live:
                assert time.monotonic() < deadline, svc.live
                time.sleep(0.02)
            req = quick_mission(mid, f"v-{mid}")
            session.put(keys.status(mid), encode(MissionStatus(
                mission_id=mid, state="accepted", planner_id="pa")), encoding=JSON)
            while mid not in svc._early:
                assert time.monotonic() < deadline, "the placement status was not heard"
                time.sleep(0.02)
            assert svc._receive(req.model_dump_json().encode()) is None  # pa answers
            m = svc.missions[mid]
            assert m.assigned == "pa"
            while not m.warm:
                assert time.monotonic() < deadline + 20, "no warm copy built"
                time.sleep(0.05)
        finally:
            token.undeclare()
