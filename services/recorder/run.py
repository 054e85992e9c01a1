"""The recorder on the bus: subscribe to ``skytether/v1/**``, learn each mission's request from
the MissionRecord queryable, write MCAP until ``stop`` is set."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh
from pydantic import ValidationError

from schemas import MissionRecord
from services.bus import keys
from services.recorder.core import Recorder, RecorderStats

log = logging.getLogger("skytether.recorder")

FIFO_CAPACITY = 200_000
"""Samples Zenoh may queue for the recorder; when full Zenoh waits (back-pressure), never drops."""
LOOKUP_TIMEOUT_S = 5.0
LOOKUP_RETRY_S = 6.0
"""A mission whose request is still unknown this long after a query is asked again."""
LOOKUP_TRIES = 5
DEFAULT_MAX_MB = 256.0
"""Part size: small enough to copy and open one part at a time, large enough that an ordinary
mission is one part."""


@dataclass(frozen=True)
class RecorderSettings:
    """Everything a recorder is configured with (``skytether serve recorder``'s options)."""

    out_dir: Path = field(default_factory=lambda: Path("out"))
    """Folder of the MCAP files (created when missing)."""
    max_mb: float = DEFAULT_MAX_MB
    """A part is closed and the next opened at this size (MB, 1e6 bytes)."""
    split: Literal["mission", "none"] = "mission"
    """A file series per mission (and ``_bus`` for the rest), or one series for all."""
    fix_hz: float = 5.0
    """foxglove.LocationFix rate per vehicle; 0: every telemetry sample."""
    flush_s: float = 1.0
    """Longest time a chunk stays open: what a SIGKILL can lose."""


class _Lookups:
    """Asks ``skytether/v1/missions/{id}`` for the request of each new mission, with retries.

    Replies come through a FIFO channel per query, read by the recorder's loop: no Python
    callback runs on Zenoh's threads, so closing the session never waits on one (a class of
    close-time deadlocks of zenoh-python, upstream:
    https://github.com/eclipse-zenoh/zenoh-python/issues/434)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.pending: list[Any] = []
        self.due: dict[str, tuple[float, int]] = {}

    def ask(self, mission_id: str) -> None:
        tries = self.due.get(mission_id, (0.0, 0))[1]
        if tries >= LOOKUP_TRIES:
            self.due.pop(mission_id, None)
            log.warning("mission %s: no MissionRecord after %d queries", mission_id, tries)
            return
        self.due[mission_id] = (time.monotonic() + LOOKUP_RETRY_S, tries + 1)
        try:
            self.pending.append(self.session.get(
                keys.mission(mission_id), zenoh.handlers.FifoChannel(4), timeout=LOOKUP_TIMEOUT_S))
        except zenoh.ZError as exc:  # session closing
            log.debug("lookup of %s failed: %s", mission_id, exc)

    def _replies(self) -> list[bytes]:
        out: list[bytes] = []
        still: list[Any] = []
        for replies in self.pending:
            while True:
                try:
                    reply = replies.try_recv()
                except zenoh.ZError:  # the query is over and its replies read
                    break
                if reply is None:
                    still.append(replies)
                    break
                if reply.ok is not None:
                    out.append(reply.ok.payload.to_bytes())
        self.pending = still
        return out

    def service(self, rec: Recorder) -> None:
        for data in self._replies():
            try:
                record = MissionRecord.model_validate_json(data)
            except ValidationError:
                continue
            rec.learn_request(record.request)
            self.due.pop(record.request.mission_id, None)
        now = time.monotonic()
        for mid, (at, _) in list(self.due.items()):
            if rec.has_request(mid):
                self.due.pop(mid, None)
            elif now >= at:
                self.ask(mid)


def _drain(handler: Any, rec: Recorder, limit: int | None = None) -> int:
    n = 0
    put = zenoh.SampleKind.PUT
    while limit is None or n < limit:
        try:
            s = handler.try_recv()
        except zenoh.ZError:  # closed after undeclare and empty
            break
        if s is None:
            break
        n += 1
        if s.kind == put:
            rec.on_sample(str(s.key_expr), s.payload.to_bytes(), time.time_ns())
        else:
            rec.on_delete(str(s.key_expr), time.time_ns())
    return n


def _drain_alive(sub: Any, rec: Recorder) -> None:
    put = zenoh.SampleKind.PUT
    while True:
        try:
            s = sub.try_recv()
        except zenoh.ZError:
            return
        if s is None:
            return
        rec.on_liveliness(str(s.key_expr), s.kind == put, time.time_ns())


def run_recorder(
    session: zenoh.Session,
    settings: RecorderSettings,
    instance: str,
    stop: threading.Event,
) -> RecorderStats:
    """Record the bus into ``settings.out_dir`` until ``stop`` is set; then close every file
    cleanly.

    Declares the liveliness token ``skytether/v1/alive/recorder/{instance}`` and logs the
    services' tokens coming and going (``foxglove/log`` of the bus series).
    """
    lookups = _Lookups(session)
    rec = Recorder(Path(settings.out_dir), settings.max_mb, instance, split=settings.split,
                   fix_hz=settings.fix_hz, flush_s=settings.flush_s, lookup=lookups.ask)
    token = session.liveliness().declare_token(keys.alive("recorder", instance))
    sub = session.declare_subscriber(keys.ALL, zenoh.handlers.FifoChannel(FIFO_CAPACITY))
    handler = sub.handler  # still readable after undeclare: samples queued before it
    alive = session.liveliness().declare_subscriber(
        keys.ALIVE_ANY, zenoh.handlers.FifoChannel(10_000), history=True)
    tick_every = min(0.25, rec.flush_s / 2)
    next_tick = time.monotonic() + tick_every
    try:
        while not stop.is_set():
            n = _drain(handler, rec, limit=2048)
            now = time.monotonic()
            if now >= next_tick:
                _drain_alive(alive, rec)
                lookups.service(rec)
                rec.tick()
                next_tick = now + tick_every
            if n == 0:
                stop.wait(0.002)
    finally:
        try:
            sub.undeclare()
            _drain(handler, rec)
            _drain_alive(alive, rec)
            alive.undeclare()
            lookups.service(rec)
            token.undeclare()
        finally:
            stats = rec.close()
    return stats
