"""A planner that never heard of a mission in flight copies it when its plans go by: the test
acts as another planner ("px", live on the bus) flying a mission, against a real planner
process."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import zenoh

from schemas import MissionCopy, MissionRecord, MissionStatus, PlannerLoad
from services.bus import keys
from services.bus.codec import JSON, decode, encode, payload_bytes
from services.bus.session import open_client

from conftest import Collector, ServiceProcess, quick_mission, start, straight_plan

pytestmark = pytest.mark.timeout(120)


def test_plans_of_an_unknown_mission_make_the_planner_copy_it_and_stand_by(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    start(services, tmp_path, "serve", "planner", "--connect", router_endpoint,
          "--instance", "pb")
    session = open_client(router_endpoint)
    req = quick_mission("unheard", "uav-unheard")
    status = MissionStatus(mission_id="unheard", state="flying", planner_id="px")
    asked = Collector()
    loads = Collector()

    def on_copies(query: zenoh.Query) -> None:
        asked.add(True)
        copy = MissionCopy(record=MissionRecord(request=req, status=status),
                           assigned_planner_id="px", sequence_seen=0)
        query.reply(keys.planner_missions("px"), encode(copy), encoding=JSON)

    decls = [
        session.declare_queryable(keys.planner_missions("px"), on_copies),
        session.liveliness().declare_token(keys.alive("planner", "px")),
        session.declare_subscriber(keys.planner_load("pb"), lambda s: loads.add(
            decode(payload_bytes(s.payload), PlannerLoad))),
    ]
    try:
        time.sleep(0.5)
        deadline = time.monotonic() + 60
        warm = False
        seq = 0
        while not warm and time.monotonic() < deadline:
            plan = straight_plan(req, seq, 0.25 * seq).model_copy(update={"planner_id": "px"})
            session.put(keys.plan("unheard"), encode(plan), encoding=JSON)
            seq += 1
            time.sleep(0.25)
            warm = any(m.warm_copies > 0 for m in loads.snapshot())  # type: ignore[attr-defined]
        assert asked.snapshot(), "the planner never asked px for its missions"
        assert warm, "the planner copied the mission but built no warm copy of it"
        assert len(asked.snapshot()) <= 1 + (seq * 0.25) / 5.0  # at most once per 5 s
    finally:
        for d in decls:
            d.undeclare()
        session.close()
