"""The exporter service over real Zenoh (router-mode session on a free port) and MAVSDK."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zenoh
from mavlink_peer import MavlinkPeer
from test_export_support import (
    default_zones,
    free_tcp_port,
    free_udp_port,
    record,
    request,
    s_curve,
)

from schemas import ErrorReply, MissionRecord
from services.bus import keys
from services.bus.codec import JSON, encode
from services.bus.session import open_client, open_router
from services.export.report import ExportSummary
from services.export.service import ExporterSettings, run_exporter

pytestmark = pytest.mark.timeout(90)


class Bus:
    """A router, the exporter's session, a stand-in mission queryable and a client."""

    def __init__(self, records: dict[str, MissionRecord], autopilot_url: str) -> None:
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.router = open_router(endpoint)
        self.exporter_session = open_client(endpoint)
        self.missions = open_client(endpoint)
        self.client = open_client(endpoint)
        self.records = records

        def on_mission(query: zenoh.Query) -> None:
            mid = str(query.key_expr).rsplit("/", 1)[-1]
            rec = self.records.get(mid)
            if rec is None:
                query.reply_err(encode(ErrorReply(code="unknown_mission", mission_id=mid,
                                                  message=f"no mission {mid!r}")), encoding=JSON)
            else:
                query.reply(keys.mission(mid), encode(rec), encoding=JSON)

        self.queryable = self.missions.declare_queryable(keys.MISSION_ANY, on_mission)
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=run_exporter,
            args=(self.exporter_session, ExporterSettings(autopilot_url, connect_timeout_s=3.0),
                  "test", self.stop),
            daemon=True)
        self.thread.start()
        self._wait_alive()

    def _wait_alive(self) -> None:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if list(self.client.liveliness().get(keys.alive("exporter", "*"), timeout=1.0)):
                return
            time.sleep(0.05)
        raise AssertionError("the exporter's liveliness token never appeared")

    def export(self, mission_id: str) -> tuple[str, bytes]:
        replies = list(self.client.get(keys.export(mission_id), timeout=30.0))
        assert len(replies) == 1, replies
        r = replies[0]
        if r.ok is not None:
            return "ok", r.ok.payload.to_bytes()
        return "err", r.err.payload.to_bytes()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        assert not self.thread.is_alive()
        self.queryable.undeclare()
        for s in (self.client, self.missions, self.exporter_session, self.router):
            s.close()


@pytest.fixture(scope="module")
def path() -> np.ndarray:
    return s_curve()


@pytest.fixture
def peer_port() -> int:
    return free_udp_port()


@pytest.fixture
def bus(path: np.ndarray, peer_port: int) -> Iterator[Bus]:
    records = {
        "m1": record(request(default_zones(path), altitude_m=100.0, mission_id="m1"), path),
        "planless": record(request(mission_id="planless"), None),
    }
    b = Bus(records, f"udpin://127.0.0.1:{peer_port}")
    yield b
    b.close()


def test_export_request_uploads_the_newest_plan(bus: Bus, peer_port: int) -> None:
    with MavlinkPeer(peer_port, autopilot="px4") as peer:
        kind, raw = bus.export("m1")
        stored = peer.items(0)
    assert kind == "ok", raw
    summary = ExportSummary.model_validate_json(raw)
    assert summary.mission_id == "m1" and summary.source == "mission record"
    assert summary.mavsdk is not None and summary.mavsdk.verified
    assert summary.mavsdk.mission_items == len(stored) > summary.waypoints
    # a newer plan replaces the old one in the record: the next export uploads that one
    newer = record(bus.records["m1"].request, s_curve(amplitude_m=60.0))
    bus.records["m1"] = newer
    with MavlinkPeer(peer_port, autopilot="px4") as peer:
        kind, raw = bus.export("m1")
        restored = peer.items(0)
    assert kind == "ok"
    assert restored != stored


def test_unknown_mission_and_missing_plan(bus: Bus, peer_port: int) -> None:
    kind, raw = bus.export("nope")
    assert kind == "err"
    err = ErrorReply.model_validate_json(raw)
    assert err.code == "unknown_mission" and err.mission_id == "nope"
    kind, raw = bus.export("planless")
    err = ErrorReply.model_validate_json(raw)
    assert (kind, err.code, err.field) == ("err", "export_failed", "last_plan")
    assert "no plan yet" in err.message


def test_autopilot_failure_is_export_failed(bus: Bus, peer_port: int) -> None:
    with MavlinkPeer(peer_port, fault="error_ack", fault_seq=2, fault_mission_type=0):
        kind, raw = bus.export("m1")
    err = ErrorReply.model_validate_json(raw)
    assert (kind, err.code, err.mission_id) == ("err", "export_failed", "m1")
    assert "mission upload failed at item 2" in err.message
    kind, raw = bus.export("m1")  # no autopilot at all now
    err = ErrorReply.model_validate_json(raw)
    assert err.code == "export_failed" and "no autopilot heartbeat" in err.message


def test_liveliness_token_goes_away_on_stop(path: np.ndarray, peer_port: int) -> None:
    b = Bus({}, f"udpin://127.0.0.1:{peer_port}")
    watcher: Any = b.client
    b.stop.set()
    b.thread.join(timeout=10)
    deadline = time.monotonic() + 5
    while list(watcher.liveliness().get(keys.alive("exporter", "*"), timeout=1.0)):
        assert time.monotonic() < deadline, "token still alive after stop"
        time.sleep(0.05)
    b.close()


def test_skytether_serve_exporter_process(path: np.ndarray, peer_port: int) -> None:
    """The real ``skytether serve exporter`` process, stopped by its PID."""
    import os
    import signal
    import subprocess
    import sys

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_router(endpoint)
    missions = open_client(endpoint)
    client = open_client(endpoint)
    rec = record(request(default_zones(path), altitude_m=100.0, mission_id="m9"), path)
    queryable = missions.declare_queryable(
        keys.mission("m9"), lambda q: q.reply(keys.mission("m9"), encode(rec), encoding=JSON))
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli.main", "serve", "exporter", "--connect", endpoint,
         "--instance", "x1", "--autopilot", f"udpin://127.0.0.1:{peer_port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while not list(client.liveliness().get(keys.alive("exporter", "x1"), timeout=1.0)):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "exporter process never came up"
            time.sleep(0.1)
        with MavlinkPeer(peer_port, autopilot="ardupilot") as peer:
            replies = list(client.get(keys.export("m9"), timeout=30.0))
            stored = peer.items(0)
        assert len(replies) == 1 and replies[0].ok is not None
        summary = ExportSummary.model_validate_json(replies[0].ok.payload.to_bytes())
        assert summary.mavsdk is not None and summary.mavsdk.verified
        assert summary.mavsdk.mission_items == len(stored)
    finally:
        os.kill(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        queryable.undeclare()
        for s in (client, missions, router):
            s.close()
    assert proc.returncode is not None
