"""The console's side of the bus: subscriptions that feed :class:`ConsoleState`, and the
queries (submit, abort, mission record) it makes for the page — a bus client like any other.

Samples wait in Zenoh FIFO channels and are taken off by the asyncio loop every ``FLUSH_S``;
they are decoded there (bad ones dropped and counted, as every service does), and the events of
one flush go out together: one WebSocket frame per page per flush.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any

import zenoh

from planners.ahp import resolve_weights
from planners.guidance import GuidanceInfeasible
from schemas import ErrorReply, MissionRecord, MissionRequest, MissionStatus, Plan, Telemetry
from services.bus import keys
from services.bus.codec import JSON, BadMessage, decode, encode, payload_bytes
from services.bus.keys import MAX_PAYLOAD_BYTES
from services.console.state import ConsoleState, Event

log = logging.getLogger("skytether.console")

QUERY_TIMEOUT_S = 10.0
FLUSH_S = 0.02
"""The loop takes samples off the subscriptions' FIFOs this often: at most 20 ms added to a
sample's way to the page (about one animation frame), no Python callback on Zenoh's threads,
and one frame per page for everything that arrived meanwhile."""
FIFO_CAPACITY = 20_000
"""Samples a subscription holds for the loop (a full FIFO makes Zenoh wait, it does not drop)."""
RECORD_TIMEOUT_S = 3.0
RECORD_RETRIES = 3


def guidance_route(request: MissionRequest) -> tuple[list[list[float]] | None, str | None]:
    """The lattice route the ``skytether`` preset steers by, recomputed from the request with
    the planner's own function (pure and deterministic, so it is the route the planner has)."""
    if request.planner.preset != "skytether":
        return None, f"the {request.planner.preset!r} preset flies without a guidance route"
    from planners.trajectory.options import guidance_for

    try:
        g = guidance_for(request, resolve_weights(request))
    except GuidanceInfeasible as exc:
        return None, str(exc)
    xs, ys = g.route_xy()
    return [[round(float(a), 2), round(float(b), 2)] for a, b in zip(xs, ys, strict=True)], None


def _reply(replies: Any, model: type[Any]) -> Any:
    """The first reply of a ``get``: the model, or the ErrorReply it carries (None: no reply)."""
    for reply in replies:
        try:
            if reply.ok is not None:
                return decode(payload_bytes(reply.ok.payload), model)
            return decode(payload_bytes(reply.err.payload), ErrorReply)
        except BadMessage as exc:
            return exc.reply
    return None


class BusBridge:
    """Subscribes to statuses, plans, telemetry and errors; answers with events on the loop."""

    def __init__(self, session: zenoh.Session, instance: str, state: ConsoleState,
                 loop: asyncio.AbstractEventLoop, publish: Callable[[list[Event]], None],
                 ) -> None:
        self.session = session
        self.instance = instance
        self.state = state
        self.loop = loop
        self.publish = publish
        self._fifos: list[tuple[str, type[Any], Any]] = []
        self._flusher: asyncio.Task[None] | None = None
        self._decls: list[Any] = []
        self._route_pool: Any = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._route_pool = ThreadPoolExecutor(1, thread_name_prefix="console-route")
        s = self.session
        for kind, key, model in (("status", keys.STATUS_ANY, MissionStatus),
                                 ("plan", keys.PLAN_ANY, Plan),
                                 ("telemetry", keys.TELEMETRY_ANY, Telemetry),
                                 ("error", keys.ERRORS, ErrorReply)):
            sub = s.declare_subscriber(key, zenoh.handlers.FifoChannel(FIFO_CAPACITY))
            self._fifos.append((kind, model, sub))
            self._decls.append(sub)
        self._decls.append(s.liveliness().declare_token(keys.alive("console", self.instance)))
        self._flusher = self.loop.create_task(self._flush_every())

    def close(self) -> None:
        if self._flusher is not None:
            self._flusher.cancel()
        for d in self._decls:
            try:
                d.undeclare()
            except Exception as exc:  # the session may already be gone
                log.debug("undeclare: %s", exc)
        self._decls = []
        self._fifos = []
        if self._route_pool is not None:
            self._route_pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ the loop
    async def _flush_every(self) -> None:
        while True:
            self.drain()
            await asyncio.sleep(FLUSH_S)

    def drain(self) -> int:
        """Take every waiting sample off the FIFOs, update the state, publish the events."""
        events: list[Event] = []
        st = self.state
        n = 0
        for kind, model, sub in self._fifos:
            while True:
                sample = sub.try_recv()
                if sample is None:
                    break
                n += 1
                raw = payload_bytes(sample.payload)
                # a publication gets no reply, so only valid or not matters: pydantic's own
                # JSON parser accepts what decode() accepts, at a third of its cost
                try:
                    if len(raw) > MAX_PAYLOAD_BYTES:
                        raise ValueError("too large")
                    msg = model.model_validate_json(raw)
                except ValueError:  # ValidationError included
                    st.counters["bad_messages"] += 1
                    continue
                if kind == "telemetry":
                    events += st.on_telemetry(msg)
                    self._want_record(msg.mission_id)
                elif kind == "plan":
                    events += st.on_plan(msg)
                    self._want_record(msg.mission_id)
                elif kind == "status":
                    events += st.on_status(msg)
                    if msg.state != "rejected":
                        self._want_record(msg.mission_id)
                else:
                    events += st.on_bus_error(msg)
        if events:
            self.publish(events)
        return n

    def _want_record(self, mission_id: str) -> None:
        tr = self.state.tracks.get(mission_id)
        if tr is None or tr.request is not None or tr.record_asked:
            return
        tr.record_asked = True
        self.loop.create_task(self._fetch_record(mission_id))

    async def _fetch_record(self, mission_id: str) -> None:
        for attempt in range(RECORD_RETRIES):
            found = await self.record(mission_id)
            if isinstance(found, MissionRecord):
                self.learn(found.request)
                return
            await asyncio.sleep(1.0 + attempt)
        log.info("no mission record for %s: shown without its map", mission_id)

    def learn(self, request: MissionRequest) -> None:
        """Take a mission's request (from a submission or a record) and work out its route."""
        tr = self.state.tracks.get(request.mission_id)
        if tr is not None and tr.request is not None:
            return
        self.publish(self.state.on_request(request))
        fut = self.loop.run_in_executor(self._route_pool, guidance_route, request)

        def done(f: asyncio.Future[tuple[list[list[float]] | None, str | None]]) -> None:
            if f.cancelled():
                return
            exc = f.exception()
            xy, note = (None, f"route not computed: {exc}") if exc else f.result()
            self.publish(self.state.on_route(request.mission_id, xy, note))

        fut.add_done_callback(done)

    # ------------------------------------------------------------------ queries
    async def submit(self, request: MissionRequest) -> MissionStatus | ErrorReply:
        """Submit on the bus; the accepted status or the planner's ErrorReply."""
        payload = encode(request)
        self.learn(request)

        def call() -> Any:
            return _reply(self.session.get(keys.SUBMIT, payload=payload, encoding=JSON,
                                           timeout=QUERY_TIMEOUT_S), MissionStatus)

        found = await self.loop.run_in_executor(None, call)
        if found is None:
            found = ErrorReply(code="internal", mission_id=request.mission_id,
                               message="no planner answered the submission (is a planner up?)")
        if isinstance(found, ErrorReply):
            tr = self.state.tracks.get(request.mission_id)
            if tr is not None and tr.status is None and found.code != "duplicate_mission":
                del self.state.tracks[request.mission_id]  # never flown: forget it
                self.publish([{"type": "forget", "mission_id": request.mission_id}])
        else:
            self.publish(self.state.on_status(found))
        return found

    async def abort(self, mission_id: str) -> MissionStatus | ErrorReply:
        def call() -> Any:
            return _reply(self.session.get(keys.abort(mission_id), timeout=RECORD_TIMEOUT_S),
                          MissionStatus)

        found = await self.loop.run_in_executor(None, call)
        if found is None:
            return ErrorReply(code="unknown_mission", mission_id=mission_id,
                              message=f"no planner answered the abort of {mission_id!r}")
        if isinstance(found, MissionStatus):
            self.publish(self.state.on_status(found))
        return found

    async def record(self, mission_id: str) -> MissionRecord | ErrorReply:
        def call() -> Any:
            return _reply(self.session.get(keys.mission(mission_id), timeout=RECORD_TIMEOUT_S),
                          MissionRecord)

        found = await self.loop.run_in_executor(None, call)
        if found is None:
            return ErrorReply(code="unknown_mission", mission_id=mission_id,
                              message=f"no planner has a record of {mission_id!r}")
        return found
