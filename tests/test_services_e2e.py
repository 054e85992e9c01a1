"""The mission service end to end: real router, planner and vehicle processes on loopback."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest
import zenoh

from schemas import ErrorReply, MissionRecord, MissionStatus, Telemetry
from services.bus import keys
from services.bus.codec import JSON, decode, encode, payload_bytes
from services.bus.session import open_client

from conftest import (
    Collector,
    ServiceProcess,
    assert_outside_zones,
    quick_mission,
    start_planner_and_vehicle,
)

pytestmark = pytest.mark.timeout(400)


def stack(
    services: list[ServiceProcess],
    tmp_path: Path,
    endpoint: str,
    *,
    speed: float = 2.0,
    model: str = "kinematic",
) -> None:
    start_planner_and_vehicle(
        services, tmp_path, endpoint, speed=speed, model=model, planner_args=("--workers", "2")
    )


class Watch:
    """Statuses and telemetry of every mission, from a plain Zenoh subscription."""

    def __init__(self, session: zenoh.Session) -> None:
        self.status: dict[str, list[MissionStatus]] = {}
        self.telemetry: dict[str, list[Telemetry]] = {}
        self.errors = Collector()
        self._subs = [
            session.declare_subscriber(keys.STATUS_ANY, self._on_status),
            session.declare_subscriber(keys.TELEMETRY_ANY, self._on_tel),
            session.declare_subscriber(
                keys.ERRORS, lambda s: self.errors.add(decode(payload_bytes(s.payload), ErrorReply))
            ),
        ]

    def _on_status(self, s: zenoh.Sample) -> None:
        st = decode(payload_bytes(s.payload), MissionStatus)
        self.status.setdefault(st.mission_id, []).append(st)

    def _on_tel(self, s: zenoh.Sample) -> None:
        t = decode(payload_bytes(s.payload), Telemetry)
        self.telemetry.setdefault(t.mission_id, []).append(t)

    def states(self, mid: str) -> list[str]:
        return [s.state for s in self.status.get(mid, [])]

    def wait_terminal(self, mid: str, timeout_s: float) -> MissionStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for st in self.status.get(mid, []):
                if st.state in ("completed", "failed", "aborted", "rejected"):
                    return st
            time.sleep(0.1)
        raise TimeoutError(f"{mid}: states so far {self.states(mid)}")


def raw_get(
    session: zenoh.Session, key: str, payload: bytes | None = None, timeout: float = 10.0
) -> tuple[str, dict]:
    """A plain Zenoh get, as any client in any language would send it."""
    for _ in range(50):
        for reply in session.get(key, payload=payload, timeout=timeout):
            if reply.ok is not None:
                return "ok", json.loads(reply.ok.payload.to_string())
            return "err", json.loads(reply.err.payload.to_string())
        time.sleep(0.2)
    raise TimeoutError(f"no reply on {key}")


def test_plain_get_and_plain_put_missions_are_flown(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    stack(services, tmp_path, router_endpoint)
    session = open_client(router_endpoint)
    try:
        watch = Watch(session)
        by_get = quick_mission("by-get", "uav-get")
        by_put = quick_mission("by-put", "uav-put", target=(420.0, -250.0))
        kind, reply = raw_get(session, keys.SUBMIT, by_get.model_dump_json().encode())
        assert kind == "ok" and reply["state"] == "accepted" and reply["mission_id"] == "by-get"
        session.put(keys.REQUESTS, by_put.model_dump_json().encode(), encoding=JSON)
        for req in (by_get, by_put):
            final = watch.wait_terminal(req.mission_id, 150)
            assert final.state == "completed", (req.mission_id, final.reason)
            assert watch.states(req.mission_id)[:1] == ["accepted"]
            assert "flying" in watch.states(req.mission_id)
            assert final.metrics is not None and final.metrics.reached
            assert final.metrics.nfz_incursions == 0 and final.metrics.solves > 0
            tel = [t for t in watch.telemetry[req.mission_id] if t.mode != "waiting"]
            assert_outside_zones(req, tel)
            last = tel[-1]
            assert math.hypot(last.x_m - req.target.x_m, last.y_m - req.target.y_m) <= 15.0 + 1.0
            rate = len(tel) / max(1e-9, tel[-1].t_s - tel[0].t_s)
            assert 18.0 <= rate <= 21.0  # 20 Hz of mission time
        kind, record = raw_get(session, keys.mission("by-get"))
        assert kind == "ok"
        rec = MissionRecord.model_validate(record)
        assert rec.status.state == "completed" and rec.last_plan is not None
    finally:
        session.close()


def test_bad_input_gets_structured_errors_while_good_missions_fly(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    stack(services, tmp_path, router_endpoint)
    session = open_client(router_endpoint)
    try:
        watch = Watch(session)
        good = quick_mission("good-1", "uav-good")
        kind, _ = raw_get(session, keys.SUBMIT, good.model_dump_json().encode())
        assert kind == "ok"
        doc = json.loads(quick_mission("bad-x", "uav-bad").model_dump_json())
        cases: list[tuple[bytes, str, str | None]] = [
            (b"{not json", "invalid_json", None),
            (b"\xff\xfe\x00garbage", "invalid_json", None),
            (json.dumps(doc | {"schema_version": 2}).encode(), "schema_version", "schema_version"),
            (
                json.dumps(
                    doc
                    | {
                        "map": doc["map"]
                        | {"no_fly_zones": [{"id": "z", "x_m": 1.0, "y_m": 1.0, "radius_m": -1.0}]}
                    }
                ).encode(),
                "invalid_request",
                "map.no_fly_zones.0.radius_m",
            ),
            (good.model_dump_json().encode(), "duplicate_mission", "mission_id"),
            (b'{"a": "' + b"x" * (1 << 20) + b'"}', "payload_too_large", None),
            (json.dumps([[[[[[[[[[]]]]]]]]]]).encode(), "invalid_request", None),
            (json.dumps(doc | {"start": "north"}).encode(), "invalid_request", "start"),
            # a valid start pose 22 m from a zone, heading into it: no turn can avoid it
            (
                json.dumps(doc | {"mission_id": "bad-start", "start": {
                    "x_m": 300.0, "y_m": -560.0, "heading_deg": 45.0}}).encode(),
                "infeasible",
                "start",
            ),
        ]
        for payload, code, field in cases:
            kind, reply = raw_get(session, keys.SUBMIT, payload)
            assert kind == "err", (code, reply)
            err = ErrorReply.model_validate(reply)
            assert err.code == code, (code, err)
            if field is not None:
                assert err.field == field, (code, err)
        kind, reply = raw_get(session, keys.abort("no-such-mission"))
        assert kind == "err" and reply["code"] == "unknown_mission"
        kind, reply = raw_get(session, keys.mission("no-such-mission"))
        assert kind == "err" and reply["code"] == "unknown_mission"
        # a put with no readable id is answered on the errors topic
        session.put(keys.REQUESTS, b"[1, 2", encoding=JSON)
        assert watch.errors.event.wait(10)
        assert watch.errors.snapshot()[0].code == "invalid_json"  # type: ignore[attr-defined]
        # a put with an id but a broken field is rejected on that mission's status key
        session.put(
            keys.REQUESTS,
            json.dumps(
                doc | {"mission_id": "bad-put", "weights": {"w_target": 2, "w_connectivity": 0}}
            ).encode(),
        )
        # telemetry from a vehicle nobody flies is dropped; garbage telemetry too
        fake = Telemetry(
            vehicle_id="ghost",
            mission_id="good-1",
            seq=0,
            t_s=1.0,
            x_m=0,
            y_m=0,
            heading_deg=0,
            roll_deg=0,
            airspeed_m_s=23,
            connected=False,
        )
        session.put(keys.telemetry("ghost"), encode(fake), encoding=JSON)
        session.put(keys.telemetry("uav-good"), b"\x00\x01 not telemetry")
        final = watch.wait_terminal("good-1", 150)
        assert final.state == "completed" and final.metrics and final.metrics.nfz_incursions == 0
        rejected = watch.wait_terminal("bad-put", 10)
        assert rejected.state == "rejected" and rejected.error is not None
        assert rejected.error.field == "weights.w_target"
        assert all(p.proc.poll() is None for p in services), "a service died on bad input"
    finally:
        session.close()


def test_abort_and_loiter_without_plans(
    tmp_path: Path, router_endpoint: str, services: list[ServiceProcess]
) -> None:
    stack(services, tmp_path, router_endpoint, speed=1.0)
    session = open_client(router_endpoint)
    try:
        watch = Watch(session)
        req = quick_mission("to-abort", "uav-abort", target=(900.0, 200.0))
        assert raw_get(session, keys.SUBMIT, req.model_dump_json().encode())[0] == "ok"
        deadline = time.monotonic() + 60
        while "flying" not in watch.states("to-abort") and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "flying" in watch.states("to-abort")
        # stop the planner: the vehicle must loiter safely, then the mission is aborted
        services[0].stop()
        time.sleep(3.0)
        tel = watch.telemetry["to-abort"]
        assert tel[-1].mode == "loiter", [t.mode for t in tel[-5:]]
        assert_outside_zones(req, tel)
    finally:
        session.close()


def test_up_and_down_start_and_stop_exactly_their_processes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    from services.stack import down, read_stack, up

    from conftest import free_port

    monkeypatch.chdir(tmp_path)
    stack_desc = up(planners=1, port=free_port(), recorder=False, model="kinematic")
    doc = read_stack()
    assert doc is not None and doc["endpoint"] == stack_desc["endpoint"]
    pids = [p["pid"] for p in doc["processes"]]
    assert {p["role"] for p in doc["processes"]} == {"router", "planner", "vehicle"}
    for pid in pids:
        os.kill(pid, 0)
    down()
    assert read_stack() is None
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
