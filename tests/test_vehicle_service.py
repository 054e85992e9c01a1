"""The vehicle fleet against a test acting as the planner: real Zenoh, real vehicle process."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from schemas import MissionRecord, MissionStatus, Telemetry
from services.bus import keys
from services.bus.codec import JSON, decode, encode, payload_bytes
from services.bus.session import open_client

from conftest import Collector, ServiceProcess, quick_mission, start_vehicle, straight_plan

pytestmark = pytest.mark.timeout(120)


@contextmanager
def accepted_mission(session: zenoh.Session, req: object,
                     before_reply: Callable[[], None] | None = None,
                     announce: bool = True, asked: Collector | None = None
                     ) -> Iterator[Collector]:
    """Act as the planner of ``req``: answer the fleet's record query (after ``before_reply``;
    each query is added to ``asked``), collect the vehicle's telemetry, and (``announce``)
    announce the mission accepted."""
    mid, vid = req.mission_id, req.vehicle_id  # type: ignore[attr-defined]
    tel = Collector()

    def on_record(query: zenoh.Query) -> None:
        if asked is not None:
            asked.add(True)
        if before_reply is not None:
            before_reply()
        status = MissionStatus(mission_id=mid, state="accepted", planner_id="test")
        query.reply(keys.mission(mid), encode(MissionRecord(request=req, status=status)))

    q = session.declare_queryable(keys.mission(mid), on_record)
    sub = session.declare_subscriber(
        keys.telemetry(vid), lambda smp: tel.add(decode(payload_bytes(smp.payload), Telemetry))
    )
    try:
        time.sleep(0.3)
        if announce:
            session.put(keys.status(mid), encode(MissionStatus(mission_id=mid, state="accepted")))
        yield tel
    finally:
        sub.undeclare()
        q.undeclare()


def test_a_plan_published_before_the_vehicle_spawned_is_flown(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    """The first plan may arrive while the fleet is still fetching the mission record."""
    start_vehicle(services, tmp_path, router_endpoint, speed=2, model="kinematic")
    session = open_client(router_endpoint)
    req = quick_mission("early", "uav-early")
    plan = straight_plan(req, 0, 0.0)
    record_asked = Collector()

    def plan_first() -> None:
        # the plan goes out first, then the record (without it) is answered
        session.put(keys.plan("early"), encode(plan), encoding=JSON)
        time.sleep(0.2)
        record_asked.add(True)

    try:
        with accepted_mission(session, req, plan_first) as tel:
            assert record_asked.event.wait(10)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                flying = [t for t in tel.snapshot() if t.mode == "tracking"]  # type: ignore[attr-defined]
                if flying and flying[-1].t_s >= 1.0:
                    break
                time.sleep(0.05)
            assert flying, "the vehicle never took off on the early plan"
            # it flew the early plan from its first tick through the plan's 1 s of freshness
            assert flying[0].t_s <= 0.1 and flying[-1].t_s >= 1.0
            assert {t.plan_sequence for t in flying} == {0}
            # after the plan's freshness runs out (1 s of mission time) it loiters safely
            deadline = time.monotonic() + 10
            while tel.snapshot()[-1].mode != "loiter" and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.05)
            assert tel.snapshot()[-1].mode == "loiter"  # type: ignore[attr-defined]
    finally:
        session.close()


def test_a_vehicle_that_missed_the_accepted_status_flies_on_the_first_plan(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    """The plan says the mission is live; a plan of a mission that ended spawns nothing."""
    start_vehicle(services, tmp_path, router_endpoint, speed=2, model="kinematic")
    session = open_client(router_endpoint)
    req = quick_mission("missed", "uav-missed")
    ended = quick_mission("ended", "uav-ended")
    asked_ended = Collector()
    try:
        with accepted_mission(session, req, announce=False) as tel, \
                accepted_mission(session, ended, announce=False, asked=asked_ended):
            session.put(keys.status("ended"), encode(MissionStatus(
                mission_id="ended", state="completed", planner_id="test")), encoding=JSON)
            time.sleep(0.3)
            session.put(keys.plan("ended"), encode(straight_plan(ended, 0, 0.0)), encoding=JSON)
            session.put(keys.plan("missed"), encode(straight_plan(req, 0, 0.0)), encoding=JSON)
            deadline = time.monotonic() + 15
            flying: list[Telemetry] = []
            while not flying and time.monotonic() < deadline:
                flying = [t for t in tel.snapshot() if t.mode == "tracking"]  # type: ignore[attr-defined]
                time.sleep(0.05)
            assert flying, "the vehicle never spawned the mission it only saw a plan of"
            assert {t.plan_sequence for t in flying} == {0}
            assert not asked_ended.snapshot()  # the ended mission's record was never asked for
    finally:
        session.close()


def test_the_fleet_geofence_turns_away_from_a_plan_into_a_zone(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    """A (wrong) plan flying straight at a no-fly zone is overridden by the vehicle's geofence
    at the last moment (mode ``avoid``): the flown path stays out of the inflated zone."""
    start_vehicle(services, tmp_path, router_endpoint, speed=2, model="kinematic")
    session = open_client(router_endpoint)
    base = quick_mission("fence", "uav-fence")
    doc = base.model_dump()  # type: ignore[attr-defined]
    s = doc["start"]
    ahead = math.radians(s["heading_deg"])
    zone = {"id": "ahead", "x_m": s["x_m"] + 230 * math.cos(ahead),
            "y_m": s["y_m"] + 230 * math.sin(ahead), "radius_m": 30.0}
    doc["map"]["no_fly_zones"] = [zone]
    from schemas import MissionRequest

    req = MissionRequest.model_validate(doc)
    inflated = zone["radius_m"] + req.vehicle.safety_radius_m

    try:
        with accepted_mission(session, req) as tel:
            seq, t0 = 0, 0.0
            deadline = time.monotonic() + 9.0  # 18 s of mission time: 420 m straight on
            while time.monotonic() < deadline:
                session.put(keys.plan("fence"), encode(straight_plan(req, seq, t0)), encoding=JSON)
                seq += 1
                time.sleep(0.2)
                got = tel.snapshot()
                if got:
                    t0 = got[-1].t_s  # type: ignore[attr-defined]
            flown = [t for t in tel.snapshot() if t.mode != "waiting"]  # type: ignore[attr-defined]
            assert flown and flown[-1].t_s > 12.0  # type: ignore[attr-defined]
            modes = {t.mode for t in flown}  # type: ignore[attr-defined]
            assert "avoid" in modes and "tracking" in modes
            least = min(math.hypot(t.x_m - zone["x_m"], t.y_m - zone["y_m"])  # type: ignore[attr-defined]
                        for t in flown) - inflated
            assert least >= 0.0, least
    finally:
        session.close()
