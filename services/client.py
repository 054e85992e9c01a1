"""Client side of the bus contract: submit a mission and follow it to the end."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from schemas import (
    TERMINAL_STATES,
    ErrorReply,
    MissionRecord,
    MissionRequest,
    MissionStatus,
    Telemetry,
)
from services.bus import keys
from services.bus.codec import JSON, BadMessage, decode, encode, payload_bytes


class SubmitError(Exception):
    def __init__(self, reply: ErrorReply) -> None:
        field = f"{reply.field}: " if reply.field else ""
        super().__init__(f"{reply.code}: {field}{reply.message}")
        self.reply = reply


@dataclass
class MissionFollower:
    """Collects a mission's statuses and telemetry from the bus."""

    session: zenoh.Session
    request: MissionRequest
    on_status: Callable[[MissionStatus], None] | None = None
    on_telemetry: Callable[[Telemetry], None] | None = None
    statuses: list[MissionStatus] = field(default_factory=list)
    telemetry: list[Telemetry] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)
    plans_seen: int = 0

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        mid = self.request.mission_id
        self._subs = [
            self.session.declare_subscriber(keys.status(mid), self._status),
            self.session.declare_subscriber(
                keys.telemetry(self.request.vehicle_id), self._telemetry
            ),
            self.session.declare_subscriber(keys.plan(mid), self._plan),
        ]

    def _status(self, sample: zenoh.Sample) -> None:
        try:
            st = decode(payload_bytes(sample.payload), MissionStatus)
        except BadMessage:
            return
        self.feed(st)

    def feed(self, st: MissionStatus) -> None:
        """Take a status (from the bus or a reply); each state is reported once."""
        with self._lock:
            if any(s.state == st.state for s in self.statuses):
                return
            self.statuses.append(st)
        if self.on_status:
            self.on_status(st)
        if st.state in TERMINAL_STATES:
            self.done.set()

    def _telemetry(self, sample: zenoh.Sample) -> None:
        try:
            tel = decode(payload_bytes(sample.payload), Telemetry)
        except BadMessage:
            return
        if tel.mission_id != self.request.mission_id:
            return
        self.telemetry.append(tel)
        if self.on_telemetry:
            self.on_telemetry(tel)

    def _plan(self, _sample: zenoh.Sample) -> None:
        self.plans_seen += 1

    @property
    def final(self) -> MissionStatus | None:
        return (
            self.statuses[-1]
            if self.statuses and self.statuses[-1].state in TERMINAL_STATES
            else None
        )

    def distance_to_go(self) -> float | None:
        if not self.telemetry:
            return None
        t = self.telemetry[-1]
        return math.hypot(self.request.target.x_m - t.x_m, self.request.target.y_m - t.y_m)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def submit(session: zenoh.Session, payload: bytes, timeout_s: float = 10.0) -> MissionStatus:
    """``get`` on the submit key; the accepted status, or :class:`SubmitError`."""
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(keys.SUBMIT, payload=payload, encoding=JSON, timeout=timeout_s):
            if reply.ok is not None:
                return decode(payload_bytes(reply.ok.payload), MissionStatus)
            raise _refused(reply)
        if time.monotonic() > deadline:
            raise TimeoutError("no planner answered the submission (is the stack up?)")
        time.sleep(0.2)  # no planner yet: the router may just have started


def submit_request(
    session: zenoh.Session, request: MissionRequest, timeout_s: float = 10.0
) -> MissionStatus:
    return submit(session, encode(request), timeout_s)


def fetch_record(session: zenoh.Session, mission_id: str, timeout_s: float = 3.0) -> MissionRecord:
    for reply in session.get(keys.mission(mission_id), timeout=timeout_s):
        if reply.ok is not None:
            return decode(payload_bytes(reply.ok.payload), MissionRecord)
        raise _refused(reply)
    raise TimeoutError(f"no planner answered for mission {mission_id!r}")


def abort(session: zenoh.Session, mission_id: str, timeout_s: float = 3.0) -> MissionStatus:
    for reply in session.get(keys.abort(mission_id), timeout=timeout_s):
        if reply.ok is not None:
            return decode(payload_bytes(reply.ok.payload), MissionStatus)
        raise _refused(reply)
    raise TimeoutError(f"no planner answered the abort of {mission_id!r}")


def _refused(reply: zenoh.Reply) -> SubmitError:
    """The structured error of an error reply."""
    err = reply.err
    if err is None:
        raise ValueError("a reply with neither a sample nor an error")
    return SubmitError(decode(payload_bytes(err.payload), ErrorReply))
