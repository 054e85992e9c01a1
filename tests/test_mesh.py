"""Several routers and load-aware placement, with real processes on loopback.

A line of three routers A–B–C (each connected to all others; link weights keep traffic on the
line until a router in between dies), a client at A, planners at B and C, the vehicle fleet at C.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from planners.scenarios import default_mission
from schemas import MissionStatus, Plan, PlannerLoad, Telemetry
from services.bus import keys
from services.bus.codec import decode, payload_bytes
from services.bus.mesh import mesh, nearest_first, write_config
from services.bus.session import open_client
from services.client import SubmitError, submit_request
from services.planner.ownership import owner

from conftest import (
    ServiceProcess,
    assert_outside_zones,
    free_port,
    quick_mission,
    start,
    start_vehicle,
)

pytestmark = pytest.mark.timeout(300)


class Bus:
    """Wall-clock stamped statuses, plans, telemetry, loads and planner tokens."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.status: list[tuple[float, MissionStatus]] = []
        self.plans: list[tuple[float, Plan]] = []
        self.telemetry: list[tuple[float, Telemetry]] = []
        self.loads: list[PlannerLoad] = []
        self.tokens: list[tuple[float, str, str]] = []

        def add(into: list, model: type):  # type: ignore[no-untyped-def,type-arg]
            def cb(sample: zenoh.Sample) -> None:
                item = decode(payload_bytes(sample.payload), model)
                with self.lock:
                    into.append((time.monotonic(), item) if model is not PlannerLoad else item)

            return cb

        def token(sample: zenoh.Sample) -> None:
            with self.lock:
                self.tokens.append((time.monotonic(), str(sample.kind).rsplit(".", 1)[-1],
                                    str(sample.key_expr).rsplit("/", 1)[-1]))

        self._decls = [
            session.declare_subscriber(keys.STATUS_ANY, add(self.status, MissionStatus)),
            session.declare_subscriber(keys.PLAN_ANY, add(self.plans, Plan)),
            session.declare_subscriber(keys.TELEMETRY_ANY, add(self.telemetry, Telemetry)),
            session.declare_subscriber(keys.LOAD_ANY, add(self.loads, PlannerLoad)),
            session.liveliness().declare_subscriber(f"{keys.ROOT}/alive/planner/*", token,
                                                    history=True),
        ]

    def states(self, mid: str) -> list[str]:
        with self.lock:
            return [s.state for _, s in self.status if s.mission_id == mid]

    def wait_state(self, mid: str, states: set[str], timeout_s: float) -> MissionStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                for _, s in self.status:
                    if s.mission_id == mid and s.state in states:
                        return s
            time.sleep(0.05)
        raise TimeoutError(f"{mid}: {self.states(mid)}")

    def final(self, mid: str, timeout_s: float) -> MissionStatus:
        return self.wait_state(mid, {"completed", "failed", "aborted"}, timeout_s)


def mission_ids(prefix: str, live: set[str], wanted: list[str]) -> list[str]:
    """Mission ids whose rendezvous owner over ``live`` is each of ``wanted`` in turn."""
    out: list[str] = []
    i = 0
    for w in wanted:
        while owner(f"{prefix}-{i}", live) != w:
            i += 1
        out.append(f"{prefix}-{i}")
        i += 1
    return out


def planner(procs: list[ServiceProcess], tmp_path: Path, connect: str, name: str,
            *extra: str) -> ServiceProcess:
    return start(procs, tmp_path, "serve", "planner", "--connect", connect, "--instance", name,
                 "--workers", "1", *extra, wait=False)


def test_line_of_three_routers_flies_missions_and_survives_losing_the_middle(
    tmp_path: Path, services: list[ServiceProcess]
) -> None:
    specs = mesh([f"tcp/127.0.0.1:{free_port()}" for _ in range(3)], layout="line")
    routers = [
        start(services, tmp_path, "router", "--listen", s.endpoint, "--connect", ",".join(s.peers),
              "--config", str(write_config(s, tmp_path / "mesh")), wait=False)
        for s in specs
    ]
    for r in routers:
        r.wait_ready()
    at = {name: ",".join(nearest_first(specs, i)) for i, name in enumerate("ABC")}
    procs = [planner(services, tmp_path, at["B"], "pB"), planner(services, tmp_path, at["C"], "pC")]
    procs.append(start_vehicle(services, tmp_path, at["C"], speed=2, model="kinematic"))
    for p in procs:
        p.wait_ready()
    session = open_client(at["A"])
    try:
        bus = Bus(session)
        mids = mission_ids("line", {"pB", "pC"}, ["pB", "pC"])
        reqs = {mid: quick_mission(mid, f"uav-{mid}") for mid in mids}
        for mid, req in reqs.items():
            assert submit_request(session, req).planner_id == ("pB" if mid == mids[0] else "pC")
        for mid in mids:
            bus.wait_state(mid, {"flying"}, 60)
        time.sleep(1.0)
        killed = time.monotonic()
        routers[1].kill(signal.SIGKILL)  # B: planner pB must move to C or A
        deadline = killed + 10
        back = tel = None
        while (back is None or tel is None) and time.monotonic() < deadline:
            with bus.lock:
                back = next((t for t, kind, name in bus.tokens
                             if t > killed and kind == "PUT" and name == "pB"), None)
                tel = next((t for t, x in bus.telemetry if t > killed + 0.5), None)
            time.sleep(0.02)
        assert back is not None, f"pB never came back: {bus.tokens}"
        assert tel is not None, "no telemetry from C reached A after B died"
        print(f"router B killed: pB back on the bus {back - killed:.2f} s later")
        assert back - killed <= 5.0
        for mid, req in reqs.items():
            final = bus.final(mid, 90)
            assert final.state == "completed", final
            assert final.metrics is not None and final.metrics.nfz_incursions == 0
            with bus.lock:
                assert_outside_zones(req, [t for _, t in bus.telemetry if t.mission_id == mid])
            assert bus.states(mid).count("completed") == 1
    finally:
        session.close()


@pytest.mark.parametrize("limit", [("--max-missions", "1"), ("--capacity", "0.2")],
                         ids=["by-count", "by-cost"])
def test_a_full_planner_spills_to_the_other_and_busy_comes_only_when_all_are_full(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess], limit: tuple[str, str]
) -> None:
    """Full by its mission limit, or by its cost ledger (a default mission reserves ~0.105
    solver-s/s: one fits in 0.2 while the workers get half a core or more, two never)."""
    procs = [planner(services, tmp_path, router_endpoint, name, *limit) for name in ("p0", "p1")]
    procs.append(start_vehicle(services, tmp_path, router_endpoint, speed=2, model="kinematic"))
    for p in procs:
        p.wait_ready()
    session = open_client(router_endpoint)
    try:
        bus = Bus(session)
        first, second, third = mission_ids("spill", {"p0", "p1"}, ["p0", "p0", "p0"])
        assert submit_request(session, quick_mission(first, "uav-1")).planner_id == "p0"
        # p0 is full and is the second mission's primary: it places it on p1, not `busy`
        placed = submit_request(session, quick_mission(second, "uav-2"))
        assert placed.planner_id == "p1"
        with pytest.raises(SubmitError) as info:
            submit_request(session, quick_mission(third, "uav-3"))
        assert info.value.reply.code == "busy" and info.value.reply.mission_id == third
        assert "p0" in info.value.reply.message and "p1" in info.value.reply.message
        assert bus.wait_state(third, {"rejected"}, 5).error is not None  # all planners forget it
        for mid, pid in ((first, "p0"), (second, "p1")):
            final = bus.final(mid, 90)
            assert final.state == "completed" and final.planner_id == pid, final
            with bus.lock:
                assert {p.planner_id for _, p in bus.plans if p.mission_id == mid} == {pid}
        with bus.lock:
            loaded = [ld for ld in bus.loads if ld.unit == "solver_s_per_s" and ld.missions == 1]
        assert {ld.planner_id for ld in loaded} == {"p0", "p1"}  # both published their load
        if limit[0] == "--max-missions":  # full at the limit, whatever the ledger holds
            assert all(ld.admitted >= ld.capacity > 0 for ld in loaded)
        else:
            # one mission reserved; the capacity is 0.2 times the CPU share the workers get
            assert all(ld.admitted > 0.05 and 0.0 < ld.capacity <= 0.2 for ld in loaded)
    finally:
        session.close()


def test_a_joining_planner_copies_the_missions_in_flight_and_succeeds_their_owner(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    first = planner(services, tmp_path, router_endpoint, "p0")
    start_vehicle(services, tmp_path, router_endpoint, speed=2, model="kinematic")
    first.wait_ready()
    session = open_client(router_endpoint)
    try:
        bus = Bus(session)
        # the whole default mission (~61 s, ~30 s at ×2): under load the late planner's start
        # and warm copy can take longer than a short mission lasts
        req = default_mission(mission_id="joined", vehicle_id="uav-j")
        assert submit_request(session, req).planner_id == "p0"
        bus.wait_state("joined", {"flying"}, 60)
        late = planner(services, tmp_path, router_endpoint, "p1")  # it missed the submission
        late.wait_ready()
        assert "copied 1 missions in flight" in late.log()
        deadline = time.monotonic() + 60
        while "warm copy of mission joined ready" not in late.log():  # its successor's NLP
            assert time.monotonic() < deadline, late.log()
            time.sleep(0.05)
        ended = {"completed", "failed", "aborted"}
        assert not ended & set(bus.states("joined")), "the mission ended before the kill"
        killed = time.monotonic()
        first.kill(signal.SIGKILL)
        with bus.lock:
            tel = [t for _, t in bus.telemetry if t.mission_id == "joined"]
        flown_before_kill = tel[-1].t_s - next(t.t_s for t in tel if t.mode != "waiting")
        final = bus.final("joined", 90)
        with bus.lock:
            took = next(t for t, p in bus.plans if p.planner_id == "p1" and t > killed)
            tel = [t for _, t in bus.telemetry if t.mission_id == "joined"]
        print(f"joined planner took over {took - killed:.2f} s after SIGKILL")
        assert took - killed <= 1.0
        assert final.state == "completed" and final.planner_id == "p1", final
        assert final.metrics is not None  # computed over the whole track, copied at the join
        assert final.metrics.flight_time_s > flown_before_kill
        assert_outside_zones(req, tel)
    finally:
        session.close()


def test_the_health_probe_sees_a_service_on_the_bus(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    def health(*args: str, timeout: str = "0.5") -> int:
        cmd = [sys.executable, "-m", "services.cli.main", "health", *args, "--connect",
               router_endpoint, "--timeout", timeout]
        return subprocess.run(cmd, capture_output=True, timeout=30).returncode

    assert health("router", timeout="5") == 0
    assert health("vehicle", "--instance-prefix", "v0") == 1  # not started yet
    start_vehicle(services, tmp_path, router_endpoint)
    assert health("vehicle", "--instance-prefix", "v0", timeout="5") == 0
    assert health("vehicle", "--instance-prefix", "v1") == 1
