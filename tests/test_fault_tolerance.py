"""Faults that must be survived, with real processes: planner kill, router restart, vehicle kill,
an overloaded planner."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import pytest
import zenoh

from schemas import ErrorReply, MissionStatus, Plan, PlannerLoad, Telemetry
from services.bus import keys
from services.bus.codec import decode, payload_bytes
from services.bus.session import open_client
from services.client import SubmitError, submit_request

from conftest import (
    ServiceProcess,
    assert_outside_zones,
    free_port,
    quick_mission,
    start,
    start_planner_and_vehicle,
    start_vehicle,
)

pytestmark = pytest.mark.timeout(400)


class Recorder:
    """Wall-clock stamped plans, statuses and telemetry of every mission."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.plans: list[tuple[float, Plan]] = []
        self.status: list[tuple[float, MissionStatus]] = []
        self.telemetry: list[tuple[float, Telemetry]] = []
        self.loads: list[tuple[float, PlannerLoad]] = []
        self._subs = [
            session.declare_subscriber(
                keys.LOAD_ANY, lambda s: self._add(self.loads, s, PlannerLoad)
            ),
            session.declare_subscriber(keys.PLAN_ANY, lambda s: self._add(self.plans, s, Plan)),
            session.declare_subscriber(
                keys.STATUS_ANY, lambda s: self._add(self.status, s, MissionStatus)
            ),
            session.declare_subscriber(
                keys.TELEMETRY_ANY, lambda s: self._add(self.telemetry, s, Telemetry)
            ),
        ]

    def _add(self, into: list, sample: zenoh.Sample, model: type) -> None:  # type: ignore[type-arg]
        item = decode(payload_bytes(sample.payload), model)
        with self.lock:
            into.append((time.monotonic(), item))

    def states(self, mid: str) -> list[str]:
        with self.lock:
            return [s.state for _, s in self.status if s.mission_id == mid]

    def final(self, mid: str, timeout_s: float) -> MissionStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                for _, s in self.status:
                    if s.mission_id == mid and s.state in ("completed", "failed", "aborted"):
                        return s
            time.sleep(0.05)
        raise TimeoutError(f"{mid}: {self.states(mid)}")

    def wait_warm_copy(self, planner_id: str, mid: str, timeout_s: float) -> None:
        """Until ``planner_id`` says it holds a built warm copy of some other planner's mission
        (fails at once if mission ``mid`` has ended: there is nothing left to take over)."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self.lock:
                if any(m.planner_id == planner_id and m.warm_copies > 0 for _, m in self.loads):
                    return
            ended = {"completed", "failed", "aborted"} & set(self.states(mid))
            assert not ended, f"{mid} ended before {planner_id} built its warm copy"
            assert time.monotonic() < deadline, f"{planner_id} built no warm copy"
            time.sleep(0.05)

    def wait_state(self, mid: str, state: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while state not in self.states(mid):
            assert time.monotonic() < deadline, self.states(mid)
            time.sleep(0.05)


def test_killed_planner_is_replaced_within_a_second(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    # builds as nice as the solves: under the suite's load a warm copy built 10 nicer (the
    # default, to leave flying missions their CPU) took longer than the mission lasts
    planners = {
        name: start(
            services, tmp_path, "serve", "planner", "--connect", router_endpoint, "--instance",
            name, "--build-nice", "0"
        )
        for name in ("pa", "pb")
    }
    start_vehicle(services, tmp_path, router_endpoint, speed=2, model="gtm")
    session = open_client(router_endpoint)
    try:
        rec = Recorder(session)
        req = quick_mission("failover", "uav-f", target=(900.0, 200.0))
        accepted = submit_request(session, req)
        owner = accepted.planner_id
        assert owner in planners
        rec.wait_state("failover", "flying", 60)
        time.sleep(3.0)
        other = next(n for n in planners if n != owner)
        rec.wait_warm_copy(other, "failover", 120)  # the claim is for a successor with its copy
        killed_at = time.monotonic()
        planners[owner].kill(signal.SIGKILL)
        deadline = killed_at + 10
        first_new: float | None = None
        while first_new is None and time.monotonic() < deadline:
            with rec.lock:
                first_new = next(
                    (t for t, p in rec.plans if p.planner_id == other and t > killed_at), None
                )
            time.sleep(0.02)
        assert first_new is not None, "no plan from the surviving planner"
        takeover_s = first_new - killed_at
        print(f"takeover: first plan from {other} {takeover_s * 1e3:.0f} ms after SIGKILL")
        assert takeover_s <= 1.0
        final = rec.final("failover", 200)
        assert final.state == "completed" and final.planner_id == other, final
        with rec.lock:
            tel = [t for _, t in rec.telemetry if t.mission_id == "failover"]
            seqs = [p.sequence for _, p in rec.plans if p.mission_id == "failover"]
        assert_outside_zones(req, tel)
        assert max(seqs) > len(set(seqs)) * 0.9  # the new owner continued the sequence
        assert final.metrics is not None and final.metrics.nfz_incursions == 0
    finally:
        session.close()


def test_router_restart_services_reconnect(tmp_path: Path, services: list[ServiceProcess]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start(services, tmp_path, "router", "--listen", endpoint)
    start_planner_and_vehicle(services, tmp_path, endpoint, speed=2, model="kinematic")
    session = open_client(endpoint)
    try:
        rec = Recorder(session)
        req = quick_mission("reconnect", "uav-r", target=(900.0, 200.0))
        submit_request(session, req)
        rec.wait_state("reconnect", "flying", 60)
        time.sleep(2.0)
        router.kill(signal.SIGKILL)
        router.proc.wait(5)
        time.sleep(1.0)
        restarted = time.monotonic()  # from the new router's launch
        router2 = start(services, tmp_path, "router", "--listen", endpoint)
        deadline = restarted + 10
        back_tel = back_plan = None
        while (back_tel is None or back_plan is None) and time.monotonic() < deadline:
            with rec.lock:
                back_tel = next((t for t, _ in rec.telemetry if t > restarted), None)
                back_plan = next((t for t, _ in rec.plans if t > restarted), None)
            time.sleep(0.05)
        assert back_tel is not None and back_plan is not None, "services did not come back"
        print(
            f"after router restart: telemetry in {back_tel - restarted:.2f} s, "
            f"plans in {back_plan - restarted:.2f} s"
        )
        assert back_tel - restarted <= 5.0 and back_plan - restarted <= 5.0
        final = rec.final("reconnect", 200)
        assert final.state == "completed", final
        del router2
    finally:
        session.close()


def test_killed_vehicle_fails_the_mission_within_two_seconds(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    _, vehicle = start_planner_and_vehicle(
        services, tmp_path, router_endpoint, speed=1, model="kinematic"
    )
    session = open_client(router_endpoint)
    try:
        rec = Recorder(session)
        submit_request(session, quick_mission("lost", "uav-l", target=(900.0, 200.0)))
        rec.wait_state("lost", "flying", 60)
        killed_at = time.monotonic()
        vehicle.kill(signal.SIGKILL)
        final = rec.final("lost", 10)
        with rec.lock:
            at = next(t for t, s in rec.status if s.mission_id == "lost" and s.state == "failed")
        print(f"failed {at - killed_at:.2f} s after the vehicle was killed: {final.reason}")
        assert final.state == "failed" and "telemetry" in (final.reason or "")
        assert at - killed_at <= 2.0
    finally:
        session.close()


def test_overloaded_planner_answers_busy(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    start(
        services,
        tmp_path,
        "serve",
        "planner",
        "--connect",
        router_endpoint,
        "--instance",
        "p0",
        "--max-missions",
        "1",
    )
    session = open_client(router_endpoint)
    try:
        submit_request(session, quick_mission("first", "uav-1"))
        with pytest.raises(SubmitError) as info:
            submit_request(session, quick_mission("second", "uav-2"))
        assert info.value.reply.code == "busy"
        assert isinstance(info.value.reply, ErrorReply)
        assert json.loads(info.value.reply.model_dump_json())["mission_id"] == "second"
    finally:
        session.close()


def test_infeasible_outage_bound_fails_with_a_structured_error(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    start(services, tmp_path, "serve", "planner", "--connect", router_endpoint, "--instance", "p0")
    session = open_client(router_endpoint)
    try:
        rec = Recorder(session)
        req = quick_mission("no-route", "uav-n", target=(900.0, 200.0))
        req = req.model_copy(
            update={"planner": req.planner.model_copy(update={"max_outage_s": 0.5})}
        )
        submit_request(session, req)
        final = rec.final("no-route", 60)
        assert final.state == "failed" and final.error is not None
        assert final.error.code == "infeasible" and final.error.field == "planner.max_outage_s"
        with rec.lock:
            assert not [p for _, p in rec.plans if p.mission_id == "no-route"]
    finally:
        session.close()
