"""The planner service: accepts missions over Zenoh and replans each from the vehicle's live state.

Closed loop over the bus: every ``replan_period_s`` of mission time (as stamped by the vehicle's
telemetry) the owning planner solves the connectivity NLP from the latest telemetry in a worker
process and publishes a Plan. All mission state is rebuilt from the bus (the request, the plans,
the statuses and the telemetry that every planner receives), so any live planner can take a
mission over when its owner disappears (see ownership.py). A new mission is placed by its
primary on the first planner of its ranking with room, balancing published loads
(placement.py, load.py); a planner joining the bus first copies the missions in flight from the
others, so it can succeed any of them.

Admission refuses what cannot or should not be flown (validation.py: physics and this planner's
limits, with the schema's error table) and what no planner can afford (admission.py:
solver-seconds per second against each planner's capacity; the primary's placement asks the
others before it answers ``busy``). Solves are queued by deadline in the workers (workers.py); a
mission whose replans overrun its budget degrades alone (a longer replan period), then fails
with the figures. Watchdogs bound every state before flight (``Watchdogs``): no mission waits
for ever.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import threading
import time
from collections import OrderedDict
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import zenoh

from planners.guidance import GuidanceInfeasible
from planners.metrics import mission_metrics
from schemas import (
    TERMINAL_STATES,
    ErrorReply,
    HorizonState,
    MissionCopy,
    MissionRecord,
    MissionRequest,
    MissionStatus,
    Plan,
    PlannerLoad,
    SolveStats,
    Telemetry,
    Waypoint,
)
from services.bus import keys
from services.bus.codec import (
    JSON,
    BadMessage,
    decode,
    decode_sample,
    encode,
    payload_bytes,
    peek_mission_id,
)
from services.bus.session import connected
from services.gcwatch import watch_gc
from services.planner.admission import AdmissionControl, AdmissionSettings, wall_window_s
from services.planner.load import ReservedCost, snapshot
from services.planner.ownership import owner, ranking
from services.planner.placement import LoadView, PlacementSettings, candidates
from services.planner.validation import (
    PlannerLimits,
    horizon_nodes,
    physical_error,
    planned_request,
)
from services.planner.workers import PoolSettings, SolverPool
from simulator.lateral import start_state

log = logging.getLogger("skytether.planner")

@dataclass(frozen=True)
class Watchdogs:
    """Bounds on every state of a mission (wall seconds unless stated); past one, the mission
    ends ``failed`` with the reason."""

    planning_s: float = 30.0
    """``accepted`` or ``planning`` without a first plan (a new worker starts in ~3 s, the
    largest planner this planner accepts builds in ~4 s)."""
    waiting_s: float = 10.0
    """The vehicle still ``waiting`` (on the ground) this long after its first plan."""
    first_telemetry_s: float = 20.0
    """No telemetry at all this long after the first plan."""
    vehicle_timeout_s: float = 1.5
    """A flying vehicle silent this long."""
    plan_stall_mission_s: float = 10.0
    """Mission seconds of flight without a new plan (its replans keep failing)."""
    worker_errors: int = 3
    """Consecutive replans lost to worker errors."""


@dataclass(frozen=True)
class PlannerConfig:
    """Everything a planner service is configured with (typed, passed in)."""

    pool: PoolSettings = field(default_factory=PoolSettings)
    admission: AdmissionSettings = field(default_factory=AdmissionSettings)
    limits: PlannerLimits = field(default_factory=PlannerLimits)
    watchdogs: Watchdogs = field(default_factory=Watchdogs)
    placement: PlacementSettings = field(default_factory=PlacementSettings)


RELIABLE = zenoh.CongestionControl.BLOCK
"""Plans and statuses wait for room rather than being dropped under congestion (telemetry,
fresh 20 times a second, keeps Zenoh's default DROP so a slow subscriber never stalls a flight)."""
RESEND_FIRST_PLAN_S = 1.0
"""A waiting vehicle that has not taken off this long after a plan gets the plan again."""
KEEP_FINISHED = 1000
"""Finished missions kept for the record queryable."""
PENDING_TIMEOUT_S = 30.0
"""A submission seen but never placed (its primary died before answering) is forgotten."""
COPY_TIMEOUT_S = 2.0
"""How long a starting planner waits for the others' copies of the missions in flight."""
CATCH_UP_PERIOD_S = 5.0
"""A planner asks another for copies of its missions at most this often, when it sees plans of
a mission it does not know."""


@dataclass
class Mission:
    request: MissionRequest
    request_json: str
    status: MissionStatus
    last_plan: Plan | None = None
    sequence_seen: int = -1
    telemetry: Telemetry | None = None
    telemetry_wall: float = 0.0
    samples: list[tuple[float, float, float, float]] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    fallbacks: int = 0
    deadline_misses: int = 0
    in_flight: Future[dict[str, Any]] | None = None
    in_flight_t0: float = 0.0
    in_flight_wall: float = 0.0
    next_replan_t: float = 0.0
    first_plan_wall: float | None = None
    prepared: bool = False
    warm: bool = False
    """This planner's warm copy of the mission is built (it is the mission's successor)."""
    last_plan_sent_wall: float = 0.0
    planned_json: str = ""
    """The request the workers plan (zones that cannot matter culled, validation.py)."""
    accepted_wall: float = field(default_factory=time.monotonic)
    period_s: float = 0.0
    """The replan period in force (the request's, longer once degraded)."""
    last_plan_t: float = 0.0
    """Mission time of the newest plan."""
    worker_errors: int = 0
    """Consecutive replans lost to worker errors."""
    last_error: str = ""
    flying: bool = False
    assigned: str | None = None
    """The planner placement put the mission on (None while its primary is placing it)."""
    registered_wall: float = field(default_factory=time.monotonic)

    @property
    def terminal(self) -> bool:
        return self.status.state in TERMINAL_STATES


class PlannerService:
    def __init__(
        self, session: zenoh.Session, instance: str, config: PlannerConfig | None = None
    ) -> None:
        self.session = session
        self.instance = instance
        self.config = config or PlannerConfig()
        self.admission = AdmissionControl(self.config.admission)
        """The cost ledger (capacity, admitted and measured cost): admission.py."""
        self.pool = SolverPool(self.config.pool, load_of=self._reserved,
                               capacity_s_per_s=self.admission.capacity())
        self.load = ReservedCost(self.admission, self._active_count)
        """What placement balances on and every planner publishes (load.py)."""
        self.placement = self.config.placement
        self.loads: dict[str, LoadView] = {}
        self._load_sequence = 0
        self._load_published = 0.0
        self._early: OrderedDict[str, MissionStatus] = OrderedDict()
        self.lock = threading.RLock()
        self.missions: OrderedDict[str, Mission] = OrderedDict()
        self.live: set[str] = {instance}
        self.counters = {
            "submitted": 0,
            "rejected": 0,
            "busy": 0,
            "withdrawn": 0,
            "bad_messages": 0,
            "unknown_vehicle_telemetry": 0,
            "deadline_misses": 0,
            "solves": 0,
            "fallbacks": 0,
            "worker_errors": 0,
            "degraded": 0,
            "watchdog_failures": 0,
            "placed_elsewhere": 0,
            "assigned_here": 0,
        }
        self._decls: list[Any] = []
        self._caught_up: dict[str, float] = {}
        """When this planner last copied each other planner's missions (``_on_plan``)."""
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="planner-watchdog", daemon=True)

    def _reserved(self, mission_id: str) -> float:
        c = self.admission.cost(mission_id)
        return c.reserved if c is not None else 0.0

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> None:
        self.pool.warm()
        s = self.session
        self._decls += [
            s.declare_queryable(keys.SUBMIT, self._on_submit),
            s.declare_queryable(keys.MISSION_ANY, self._on_record_query),
            s.declare_queryable(f"{keys.ROOT}/missions/*/abort", self._on_abort),
            s.declare_subscriber(keys.REQUESTS, self._on_request_put),
            s.declare_subscriber(keys.TELEMETRY_ANY, self._on_telemetry),
            s.declare_subscriber(keys.PLAN_ANY, self._on_plan),
            s.declare_subscriber(keys.STATUS_ANY, self._on_status),
            s.declare_subscriber(keys.LOAD_ANY, self._on_load),
            s.declare_queryable(keys.planner_assign(self.instance), self._on_assign),
            s.declare_queryable(keys.planner_missions(self.instance), self._on_copies_query),
            s.liveliness().declare_subscriber(
                f"{keys.ROOT}/alive/planner/*", self._on_alive, history=True
            ),
        ]
        self._copy_missions()  # before the token: a live planner knows every mission in flight
        self._decls.append(s.liveliness().declare_token(keys.alive("planner", self.instance)))
        self._publish_load()
        self._watchdog.start()
        watch_gc(log)
        log.info("planner %s ready", self.instance)

    def stop(self) -> None:
        self._stop.set()
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        self.pool.shutdown()

    # ----------------------------------------------------------------- ownership
    def owner_of(self, mission_id: str) -> str | None:
        """The planner that answers for a mission: the one it was placed on while that one is
        live, else the rendezvous owner of the live set (the primary of a new submission, the
        successor of a planner that left)."""
        with self.lock:
            m = self.missions.get(mission_id)
            if m is not None and m.assigned is not None and m.assigned in self.live:
                return m.assigned
            return owner(mission_id, self.live)

    def owns(self, mission_id: str) -> bool:
        return self.owner_of(mission_id) == self.instance

    def _on_alive(self, sample: zenoh.Sample) -> None:
        who = keys.alive_of(sample.key_expr)
        if who is None or who[0] != "planner":
            return
        pid = who[1]
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.live.add(pid)
            else:
                self.live.discard(pid)
                self.loads.pop(pid, None)
            self.live.add(self.instance)
            taken = [
                m
                for mid, m in self.missions.items()
                if not m.terminal
                and m.assigned is not None
                and self.owns(mid)
                and m.status.planner_id != self.instance
            ]
        for m in taken:
            self._take_over(m)

    def _take_over(self, m: Mission) -> None:
        """Continue a mission whose owner left, from the bus state alone."""
        mid = m.request.mission_id
        log.warning("planner %s takes over mission %s", self.instance, mid)
        planned = MissionRequest.model_validate_json(m.planned_json or m.request_json)
        self.admission.adopt(self.admission.quote(planned, horizon_nodes(planned)[0]))
        with self.lock:
            m.in_flight = None
            previous = m.status.planner_id
            m.status = m.status.model_copy(
                update={"planner_id": self.instance, "reason": f"taken over from {previous}"}
            )
            tel = m.telemetry
        self._publish_status(m.status, m)
        self._publish_load()
        if tel is None:
            self._dispatch(m, _start_of(m.request), 0.0)
        else:
            self._dispatch(m, _state_of(tel), tel.t_s)

    # ----------------------------------------------------------------- submissions
    def _admit(self, raw: bytes) -> tuple[MissionStatus | None, ErrorReply | None, str]:
        """Validate and register a submission. Returns (status, error, answering-owner key)."""
        try:
            req = decode(raw, MissionRequest)
        except BadMessage as bad:
            key = bad.reply.mission_id or peek_mission_id(raw) or _digest(raw)
            return None, bad.reply, key
        mid = req.mission_id
        # physics and this planner's limits: a few ms of pure computation, outside the lock
        refused = physical_error(req, self.config.limits)
        planned = planned_request(req, self.config.limits) if refused is None else req
        with self.lock:
            if mid in ("submit", "requests"):
                return (
                    None,
                    ErrorReply(
                        code="invalid_request",
                        field="mission_id",
                        mission_id=mid,
                        message=f"mission_id {mid!r} is reserved",
                    ),
                    mid,
                )
            seen = self.missions.get(mid)
            if seen is not None and seen.assigned is None and (
                seen.request_json == req.model_dump_json()
            ):
                del self.missions[mid]  # never placed (its primary died): a retry, not a copy
            if mid in self.missions:
                return (
                    None,
                    ErrorReply(
                        code="duplicate_mission",
                        field="mission_id",
                        mission_id=mid,
                        message=f"mission {mid!r} already exists",
                    ),
                    mid,
                )
            if refused is not None:
                return None, refused, mid
            early = self._early.pop(mid, None)
            if early is not None and early.state == "rejected":
                return None, early.error, mid  # refused by its primary before we saw it
            status = MissionStatus(
                mission_id=mid,
                state="accepted",
                planner_id=owner(mid, self.live),
                warnings=req.warnings(),
            )
            self.missions[mid] = Mission(
                request=req,
                request_json=req.model_dump_json(),
                status=early or status,
                assigned=early.planner_id if early is not None else None,
                planned_json=planned.model_dump_json(),
                period_s=req.planner.replan_period_s,
            )
            self._trim()
        return status, None, mid

    def _active_count(self) -> int:
        with self.lock:
            return sum(
                1
                for m in self.missions.values()
                if not m.terminal
                and m.assigned is not None
                and m.status.planner_id == self.instance
            )

    def _trim(self) -> None:
        finished = [mid for mid, m in self.missions.items() if m.terminal]
        for mid in finished[: max(0, len(finished) - KEEP_FINISHED)]:
            del self.missions[mid]

    def _standby(self, mission_id: str) -> None:
        """Build the planner of a mission this planner would take over (warm fail-over): its
        successor once it is placed, the first two of its ranking before."""
        with self.lock:
            m = self.missions.get(mission_id)
            if m is None or m.terminal or m.prepared:
                return
            order = [p for p in ranking(mission_id, self.live) if p != m.assigned]
            if self.instance not in order[: 1 if m.assigned is not None else 2]:
                return
            m.prepared = True
        self.pool.prepare(mission_id, m.planned_json).add_done_callback(
            functools.partial(self._warm_copy_built, m))

    def _warm_copy_built(self, m: Mission, fut: Future[bool]) -> None:
        ok = not fut.cancelled() and fut.exception() is None
        log.info("planner %s: warm copy of mission %s %s", self.instance,
                 m.request.mission_id, "ready" if ok else "failed")
        with self.lock:
            m.warm = ok
        self._publish_load()

    # ----------------------------------------------------------------- placement
    def _place(self, status: MissionStatus) -> tuple[MissionStatus | None, ErrorReply | None]:
        """As the primary: put a registered mission on the first candidate that takes it."""
        mid = status.mission_id
        with self.lock:
            m = self.missions[mid]
            loads = dict(self.loads)
            loads[self.instance] = LoadView(self.load.admitted_cost(), self.load.capacity())
            planned = MissionRequest.model_validate_json(m.planned_json)
            cost = self.load.cost_of(planned)
            order = candidates(mid, self.live, loads, cost, self.placement)
        refusals: list[str] = []
        for pid in order:
            if pid == self.instance:
                why = self._reserve(planned)
                if why is None:
                    with self.lock:
                        m.assigned = self.instance
                        m.status = status.model_copy(update={"planner_id": self.instance})
                        return m.status, None
                refusals.append(why)
                continue
            placed, why = self._ask(pid, m)
            if placed is not None:
                with self.lock:
                    m.assigned = pid
                    m.status = placed
                self.counters["placed_elsewhere"] += 1
                return placed, None
            refusals.append(why)
        return None, ErrorReply(
            code="busy",
            mission_id=mid,
            message="every planner is full (" + "; ".join(refusals) + "); retry later or add a "
            "planner",
        )

    def _reserve(self, planned: MissionRequest) -> str | None:
        """Reserve the cost of a mission this planner is to fly (admission.py): None, or why
        it is busy."""
        why = self.admission.admit(self.admission.quote(planned, horizon_nodes(planned)[0]))
        if why is None:
            return None
        self.counters["busy"] += 1
        return f"planner {self.instance} is busy: {why}"

    def _ask(self, pid: str, m: Mission) -> tuple[MissionStatus | None, str]:
        """Ask planner ``pid`` to take a mission: its accepted status, or why not."""
        replies = self.session.get(
            keys.planner_assign(pid),
            payload=m.request_json.encode(),
            encoding=JSON,
            timeout=self.placement.assign_timeout_s,
        )
        for reply in replies:
            if reply.ok is not None:
                try:
                    return decode(payload_bytes(reply.ok.payload), MissionStatus), ""
                except BadMessage:
                    return None, f"planner {pid} answered garbage"
            try:
                err = reply.err
                assert err is not None
                return None, decode(payload_bytes(err.payload), ErrorReply).message
            except (AssertionError, BadMessage):
                return None, f"planner {pid} refused"
        return None, f"planner {pid} did not answer"

    def _on_assign(self, query: zenoh.Query) -> None:
        """A primary asks this planner to fly a mission: accepted, or ``busy`` if it is full."""
        try:
            req = decode(payload_bytes(query.payload), MissionRequest)
        except BadMessage as bad:
            query.reply_err(encode(bad.reply), encoding=JSON)
            return
        mid = req.mission_id
        planned = planned_request(req, self.config.limits)
        with self.lock:  # the ledger's lock never waits on this one
            m = self.missions.get(mid)
            error = None
            if m is not None and (m.assigned is not None or m.terminal):
                error = ErrorReply(code="duplicate_mission", mission_id=mid, field="mission_id",
                                   message=f"mission {mid!r} is already placed")
            elif (why := self._reserve(planned)) is not None:
                error = ErrorReply(code="busy", mission_id=mid, message=why)
            if error is None:
                status = MissionStatus(mission_id=mid, state="accepted",
                                       planner_id=self.instance, warnings=req.warnings())
                if m is None:
                    m = Mission(request=req, request_json=req.model_dump_json(), status=status,
                                planned_json=planned.model_dump_json(),
                                period_s=req.planner.replan_period_s)
                    self.missions[mid] = m
                    self._trim()
                m.assigned, m.status = self.instance, status
                self.counters["assigned_here"] += 1
        if error is not None:
            query.reply_err(encode(error), encoding=JSON)
            return
        query.reply(keys.planner_assign(self.instance), encode(status), encoding=JSON)
        self._accepted(status)

    # ----------------------------------------------------------------- load and copies
    def _publish_load(self) -> None:
        with self.lock:
            self._load_sequence += 1
            warm = sum(1 for m in self.missions.values()
                       if m.warm and not m.terminal and m.status.planner_id != self.instance)
            msg = snapshot(self.load, self.instance, self._load_sequence, self._active_count(),
                           warm)
            self._load_published = time.monotonic()
        self.session.put(keys.planner_load(self.instance), encode(msg), encoding=JSON)

    def _on_load(self, sample: zenoh.Sample) -> None:
        msg = decode_sample(sample, PlannerLoad, self.counters)
        if msg is None or msg.planner_id == self.instance:
            return
        with self.lock:
            if msg.planner_id in self.live:
                self.loads[msg.planner_id] = LoadView(msg.admitted, msg.capacity)

    def _on_copies_query(self, query: zenoh.Query) -> None:
        """Copies of the missions this planner flies, for a planner that is starting."""
        with self.lock:
            copies = [
                MissionCopy(
                    record=MissionRecord(request=m.request, status=m.status,
                                         last_plan=m.last_plan),
                    assigned_planner_id=m.assigned,
                    sequence_seen=m.sequence_seen,
                    track=list(m.samples),
                    solve_ms=list(m.solve_ms),
                    fallbacks=m.fallbacks,
                    deadline_misses=m.deadline_misses,
                )
                for mid, m in self.missions.items()
                if not m.terminal and m.assigned is not None and self.owns(mid)
            ]
        for c in copies:
            body = encode(c)
            while len(body) > keys.MAX_PAYLOAD_BYTES and (len(c.track) > 1 or len(c.solve_ms) > 1):
                # a very long mission: every other sample (its metrics a little coarser)
                c = c.model_copy(update={"track": c.track[::2], "solve_ms": c.solve_ms[::2]})
                body = encode(c)
            query.reply(keys.planner_missions(self.instance), body, encoding=JSON)

    def _copy_missions(self, source: str | None = None) -> None:
        """Copy the missions in flight from the live planners (before this one is live), or
        from planner ``source`` only."""
        copied = 0
        selector = keys.MISSION_COPIES_ANY if source is None else keys.planner_missions(source)
        for reply in self.session.get(selector, timeout=COPY_TIMEOUT_S):
            if reply.ok is None:
                continue
            try:
                c = decode(payload_bytes(reply.ok.payload), MissionCopy)
            except BadMessage:
                continue
            req = c.record.request
            with self.lock:
                if req.mission_id in self.missions:
                    continue
                self.missions[req.mission_id] = Mission(
                    request=req,
                    request_json=req.model_dump_json(),
                    planned_json=planned_request(req, self.config.limits).model_dump_json(),
                    period_s=req.planner.replan_period_s,
                    status=c.record.status,
                    last_plan=c.record.last_plan,
                    sequence_seen=c.sequence_seen,
                    samples=list(c.track),
                    solve_ms=list(c.solve_ms),
                    fallbacks=c.fallbacks,
                    deadline_misses=c.deadline_misses,
                    assigned=c.assigned_planner_id,
                    telemetry_wall=time.monotonic(),
                )
                copied += 1
            self._standby(req.mission_id)
        if copied:
            log.info("planner %s copied %d missions in flight", self.instance, copied)

    def _receive(self, raw: bytes) -> tuple[MissionStatus | None, ErrorReply | None] | None:
        """A submission by get or put: registered everywhere, answered by its owner only.

        Returns (status, error) when this planner is the one to answer, None otherwise. Warm
        copies are built only for placed missions (here by the primary, elsewhere on their
        ``accepted`` status): a burst of submissions refused ``busy`` must not fill the workers
        with builds while the admitted missions wait for their replans.
        """
        status, error, key = self._admit(raw)
        with self.lock:
            primary = owner(key, self.live)
        if primary != self.instance:
            with self.lock:
                m = self.missions.get(key)
                placed = error is None and m is not None and m.assigned is not None
            if placed:
                # its accepted status came before the submission and could not start the
                # standby of a mission not yet registered here
                self._standby(key)
            return None  # the primary answers (not the planner it placed the mission on)
        self.counters["submitted"] += 1
        if error is None:
            assert status is not None
            status, error = self._place(status)
        if error is not None:
            self.counters["rejected"] += 1
        elif status is not None:
            self._standby(status.mission_id)
        return status, error

    def _on_submit(self, query: zenoh.Query) -> None:
        answer = self._receive(payload_bytes(query.payload))
        if answer is None:
            return
        status, error = answer
        if error is not None:
            query.reply_err(encode(error), encoding=JSON)
            if error.code == "busy" and error.mission_id:  # the others forget it too
                self._publish_rejected(error)
            return
        assert status is not None
        query.reply(keys.SUBMIT, encode(status), encoding=JSON)
        if status.planner_id == self.instance:
            self._accepted(status)

    def _on_request_put(self, sample: zenoh.Sample) -> None:
        answer = self._receive(payload_bytes(sample.payload))
        if answer is None:
            return
        status, error = answer
        if error is not None:
            if error.mission_id and error.code != "duplicate_mission":
                self._publish_rejected(error)
            else:  # no readable id, or a duplicate: the existing mission's status stays clean
                self.session.put(keys.ERRORS, encode(error), encoding=JSON)
            return
        assert status is not None
        if status.planner_id == self.instance:
            self._accepted(status)

    def _publish_rejected(self, error: ErrorReply) -> None:
        assert error.mission_id is not None
        rej = MissionStatus(
            mission_id=error.mission_id,
            state="rejected",
            reason=error.message,
            error=error,
            planner_id=self.instance,
        )
        with self.lock:
            m = self.missions.get(error.mission_id)
            if m is not None and m.assigned is None:
                del self.missions[error.mission_id]
        self.session.put(keys.status(error.mission_id), encode(rej), encoding=JSON)

    def _accepted(self, status: MissionStatus) -> None:
        self._publish_status(status)
        self._publish_load()
        m = self.missions[status.mission_id]
        self._dispatch(m, _start_of(m.request), 0.0)

    # ----------------------------------------------------------------- queries
    def _on_record_query(self, query: zenoh.Query) -> None:
        mid = keys.mission_id_of(str(query.key_expr))
        if mid is None or mid in ("submit", "requests") or not self.owns(mid):
            return
        with self.lock:
            m = self.missions.get(mid)
            record = (
                None
                if m is None
                else MissionRecord(request=m.request, status=m.status, last_plan=m.last_plan)
            )
        if record is None:
            query.reply_err(
                encode(
                    ErrorReply(
                        code="unknown_mission", mission_id=mid, message=f"no mission {mid!r}"
                    )
                ),
                encoding=JSON,
            )
        else:
            query.reply(keys.mission(mid), encode(record), encoding=JSON)

    def _on_abort(self, query: zenoh.Query) -> None:
        mid = keys.mission_id_of(str(query.key_expr))
        if mid is None or not self.owns(mid):
            return
        with self.lock:
            m = self.missions.get(mid)
        if m is None:
            query.reply_err(
                encode(
                    ErrorReply(
                        code="unknown_mission", mission_id=mid, message=f"no mission {mid!r}"
                    )
                ),
                encoding=JSON,
            )
            return
        if not m.terminal:
            self._finish(m, "aborted", "aborted by operator")
        query.reply(keys.abort(mid), encode(m.status), encoding=JSON)

    # ----------------------------------------------------------------- bus state
    def _on_status(self, sample: zenoh.Sample) -> None:
        st = decode_sample(sample, MissionStatus, self.counters)
        if st is None:
            return
        with self.lock:
            m = self.missions.get(st.mission_id)
            if m is None:
                if st.state in ("accepted", "rejected") and st.planner_id != self.instance:
                    self._early[st.mission_id] = st  # its submission has not reached us yet
                    while len(self._early) > KEEP_FINISHED:
                        self._early.popitem(last=False)
                return
            if st.planner_id == self.instance:
                return
            if st.state == "rejected" and m.status.state == "accepted" and m.assigned is None:
                del self.missions[st.mission_id]  # refused by its primary (busy)
                return
            placed = st.state == "accepted" and m.assigned is None
            if placed:
                m.assigned = st.planner_id  # placed by its primary
            m.status = st
        if placed:
            self._standby(st.mission_id)

    def _on_plan(self, sample: zenoh.Sample) -> None:
        plan = decode_sample(sample, Plan, self.counters)
        if plan is None:
            return
        other = plan.planner_id != self.instance
        catch_up = placed = False
        with self.lock:
            m = self.missions.get(plan.mission_id)
            if m is None:
                # a mission in flight this planner never heard of (its submission or copy
                # came before this planner was reachable): copy it from the planner flying it
                now = time.monotonic()
                if other and now - self._caught_up.get(plan.planner_id, -math.inf) >= (
                        CATCH_UP_PERIOD_S):
                    self._caught_up[plan.planner_id] = now
                    catch_up = True
            else:
                if plan.sequence > m.sequence_seen:
                    m.sequence_seen = plan.sequence
                    if other:
                        m.last_plan = plan
                if other and m.assigned is None and not m.terminal:
                    m.assigned = plan.planner_id  # its accepted status was missed
                    placed = True
        if catch_up:
            log.info("planner %s: plans of a mission it does not know: copying the missions of"
                     " %s", self.instance, plan.planner_id)
            threading.Thread(target=self._copy_missions, args=(plan.planner_id,),
                             daemon=True).start()
        if placed:
            self._standby(plan.mission_id)

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            tel = decode(payload_bytes(sample.payload), Telemetry)
        except BadMessage as bad:
            self.counters["bad_messages"] += 1
            log.debug("dropped telemetry: %s", bad)
            return
        with self.lock:
            m = self.missions.get(tel.mission_id)
            if m is None or m.request.vehicle_id != tel.vehicle_id:
                self.counters["unknown_vehicle_telemetry"] += 1
                return
            if m.terminal:
                return
            if (
                m.telemetry is not None
                and tel.seq <= m.telemetry.seq
                and tel.t_s <= m.telemetry.t_s
            ):
                return
            m.telemetry = tel
            m.telemetry_wall = time.monotonic()
            if tel.mode != "waiting":
                m.samples.append((tel.t_s, tel.x_m, tel.y_m, math.radians(tel.roll_deg)))
            if m.assigned is None or not self.owns(tel.mission_id):
                return
            req = m.request
            if tel.mode != "waiting":
                self.admission.observe_clock(tel.mission_id, tel.t_s, m.telemetry_wall)
            if m.status.state in ("accepted", "planning") and tel.mode != "waiting" and tel.t_s > 0:
                self._publish_status(
                    m.status.model_copy(update={"state": "flying", "t_s": tel.t_s}), m
                )
        dist = math.hypot(tel.x_m - req.target.x_m, tel.y_m - req.target.y_m)
        if dist <= req.planner.arrival_radius_m or tel.mode == "done":
            self._finish(
                m, "completed", f"reached the target ({dist:.1f} m) at t = {tel.t_s:.2f} s"
            )
            return
        if tel.t_s > req.planner.time_limit_s:
            self._finish(
                m,
                "failed",
                f"time limit {req.planner.time_limit_s:g} s reached {dist:.0f} m from the target",
            )
            return
        with self.lock:
            due = tel.mode != "waiting" and tel.t_s + 1e-9 >= m.next_replan_t
            busy = m.in_flight is not None
            resend = None
            if (
                tel.mode == "waiting"
                and m.last_plan is not None
                and m.first_plan_wall
                and time.monotonic() - m.last_plan_sent_wall > RESEND_FIRST_PLAN_S
            ):
                resend, m.last_plan_sent_wall = m.last_plan, time.monotonic()
        if resend is not None:  # the vehicle has not taken off on it: it may have missed it
            self.session.put(
                keys.plan(tel.mission_id),
                encode(resend),
                encoding=JSON,
                congestion_control=RELIABLE,
            )
        if due and not busy:
            self._dispatch(m, _state_of(tel), tel.t_s)

    # ----------------------------------------------------------------- solving
    def _dispatch(self, m: Mission, state: tuple[float, float, float, float], t_s: float) -> None:
        mid = m.request.mission_id
        with self.lock:
            if m.terminal or m.in_flight is not None:
                return
            now = time.monotonic()
            m.in_flight_t0 = t_s
            m.in_flight_wall = now
            m.period_s = self.admission.period_of(mid, m.period_s or
                                                  m.request.planner.replan_period_s)
            m.next_replan_t = t_s + m.period_s
            first = m.sequence_seen < 0 and t_s == 0.0
            # the plan is due when the next replan is: one period of mission time from now
            deadline = now + wall_window_s(m.period_s, self.admission.speed_of(mid))
            fut = self.pool.solve(mid, m.planned_json or m.request_json, state, t_s,
                                  first=first, deadline=None if first else deadline)
            m.in_flight = fut
            if m.status.state == "accepted":
                m.status = m.status.model_copy(update={"state": "planning"})
                self._publish_status(m.status)
        fut.add_done_callback(functools.partial(self._solved, m))

    def _solved(self, m: Mission, fut: Future[dict[str, Any]]) -> None:
        mid = m.request.mission_id
        with self.lock:
            if m.in_flight is not fut:
                return
            m.in_flight = None
            if m.terminal or not self.owns(mid):
                return
            t0 = m.in_flight_t0
            failure: str | None = None
            try:
                result = fut.result()
            except GuidanceInfeasible as exc:
                infeasible: GuidanceInfeasible | None = exc
            except Exception as exc:
                self.counters["worker_errors"] += 1
                self.counters["fallbacks"] += 1
                m.fallbacks += 1
                m.worker_errors += 1
                m.last_error = f"{type(exc).__name__}: {exc}"
                log.error("mission %s: solve failed in worker: %s", mid, m.last_error)
                infeasible = None
                if m.sequence_seen < 0:  # no plan at all: nothing to fly, say why now
                    failure = f"the first solve failed: {m.last_error}"
                elif m.worker_errors >= self.config.watchdogs.worker_errors:
                    failure = (f"{m.worker_errors} replans in a row failed in the solver worker"
                               f" (last: {m.last_error})")
                else:
                    return  # the vehicle keeps the previous plan, then loiters after 1 s
            else:
                infeasible = None
                m.worker_errors = 0
        if failure is not None:
            self._finish(m, "failed", failure,
                         error=ErrorReply(code="internal", mission_id=mid, message=failure))
            return
        if infeasible is not None:  # no route at all: say so, never fly blind
            text = str(infeasible)
            self._finish(m, "failed", text,
                         error=ErrorReply(code="infeasible", mission_id=mid,
                                          field=_field_of(text), message=text))
            return
        decision = None
        if not result.get("built"):
            speed = self.admission.speed_of(mid)
            decision = self.admission.observe_replan(
                mid, float(result.get("job_s", 0.0)), wall_window_s(m.period_s, speed),
                wall_s=float(result.get("wall_s", 0.0)) or None)
        if decision is not None and decision.verdict == "failed":
            self._finish(m, "failed", decision.reason,
                         error=ErrorReply(code="busy", mission_id=mid, message=decision.reason))
            return
        with self.lock:
            if m.terminal:  # ended while this result was judged: its metrics are final
                return
            if decision is not None and decision.verdict == "degraded":
                m.period_s = decision.period_s
                self.counters["degraded"] += 1
                log.warning("mission %s degraded: %s", mid, decision.reason)
                note = f"degraded: {decision.reason}"
                if note not in m.status.warnings:
                    self._publish_status(m.status.model_copy(
                        update={"warnings": [*m.status.warnings, note]}), m)
            stats = SolveStats.model_validate(result["stats"])
            horizon = [HorizonState.model_validate(h) for h in result["horizon"]]
            now_t = m.telemetry.t_s if m.telemetry is not None else 0.0
            period = m.period_s
            if m.sequence_seen >= 0 and now_t > t0 + period + 1e-9:
                m.deadline_misses += 1
                self.counters["deadline_misses"] += 1
                log.warning(
                    "mission %s: replan deadline missed: plan for t = %.2f s ready at t = %.2f s"
                    " (dispatch to result %.0f ms wall; in the worker %.0f ms wall, %.0f ms CPU;"
                    " solve %.1f ms)", mid, t0, now_t,
                    (time.monotonic() - m.in_flight_wall) * 1e3,
                    1e3 * float(result.get("wall_s", 0.0)), 1e3 * float(result.get("job_s", 0.0)),
                    stats.solve_ms)
            m.solve_ms.append(stats.solve_ms)
            if stats.fallback:
                m.fallbacks += 1
                self.counters["fallbacks"] += 1
            self.counters["solves"] += 1
            m.sequence_seen += 1
            stats = stats.model_copy(
                update={"fallbacks_total": m.fallbacks, "deadline_misses_total": m.deadline_misses}
            )
            plan = Plan(
                mission_id=mid,
                planner_id=self.instance,
                sequence=m.sequence_seen,
                valid_from_s=t0,
                step_s=(horizon[1].t_s - horizon[0].t_s)
                if len(horizon) > 1
                else m.request.planner.step_s,
                waypoints=[Waypoint(x_m=h.x_m, y_m=h.y_m) for h in horizon[::10]],
                horizon=horizon,
                solve=stats,
            )
            m.last_plan = plan
            m.last_plan_t = t0
            if m.first_plan_wall is None:
                m.first_plan_wall = time.monotonic()
            m.last_plan_sent_wall = time.monotonic()
        self.session.put(keys.plan(mid), encode(plan), encoding=JSON, congestion_control=RELIABLE)

    # ----------------------------------------------------------------- endings
    def _finish(self, m: Mission, state: str, reason: str, error: ErrorReply | None = None) -> None:
        with self.lock:
            if m.terminal:
                return
            metrics = None
            if m.samples:
                t, x, y, phi = (list(c) for c in zip(*m.samples, strict=True))
                try:
                    metrics = mission_metrics(
                        t, x, y, phi, m.request, solve_ms=m.solve_ms, fallbacks=m.fallbacks
                    )
                except Exception as exc:
                    log.error("mission %s: metrics failed: %s", m.request.mission_id, exc)
            if metrics is not None and state == "completed" and not metrics.reached:
                metrics = metrics.model_copy(update={"reached": True})
            status = m.status.model_copy(
                update={
                    "state": state,
                    "reason": reason,
                    "planner_id": self.instance,
                    "t_s": m.telemetry.t_s if m.telemetry else 0.0,
                    "metrics": metrics,
                    "error": error,
                }
            )
            m.status = status  # terminal with the metrics' snapshot: no later solve counts
        self.admission.release(m.request.mission_id)
        self._publish_status(status, m)
        self._publish_load()
        log.info("mission %s %s: %s", m.request.mission_id, state, reason)
        self.pool.forget(m.request.mission_id)

    def _publish_status(self, status: MissionStatus, m: Mission | None = None) -> None:
        with self.lock:
            target = m or self.missions.get(status.mission_id)
            if target is not None:
                target.status = status
        self.session.put(
            keys.status(status.mission_id),
            encode(status),
            encoding=JSON,
            congestion_control=RELIABLE,
        )

    def _watch(self) -> None:
        was_connected = True
        while not self._stop.wait(0.1):
            now = time.monotonic()
            if now - self._load_published > self.placement.load_period_s:
                self._publish_load()
            is_connected = connected(self.session)
            if not is_connected:
                was_connected = False
                continue  # the router is gone, not the vehicles: wait for it
            if not was_connected:  # back: give every vehicle a fresh grace period
                was_connected = True
                with self.lock:
                    for m in self.missions.values():
                        m.telemetry_wall = now
                        m.accepted_wall = max(m.accepted_wall, now - 1.0)
                        if m.first_plan_wall is not None:
                            m.first_plan_wall = now
                continue
            with self.lock:
                for mid in [mid for mid, m in self.missions.items()
                            if m.assigned is None and now - m.registered_wall > PENDING_TIMEOUT_S]:
                    del self.missions[mid]
            lost = self._overdue(now)
            lost += [(m, why, ErrorReply(code="busy", mission_id=m.request.mission_id,
                                         message=why)) for m, why in self._over_capacity()]
            for m, reason, error in lost:
                self.counters["watchdog_failures"] += 1
                self._finish(m, "failed", reason, error=error)
            self.pool.maintain()

    def _overdue(self, now: float) -> list[tuple[Mission, str, ErrorReply | None]]:
        """Owned missions past a watchdog bound (``Watchdogs``), with the reason."""
        w = self.config.watchdogs
        out: list[tuple[Mission, str, ErrorReply | None]] = []
        with self.lock:
            for mid, m in self.missions.items():
                if m.terminal or m.assigned is None or not self.owns(mid):
                    continue
                vid = m.request.vehicle_id
                tel = m.telemetry
                if tel is not None and tel.mode != "waiting":
                    if now - m.telemetry_wall > w.vehicle_timeout_s:
                        out.append((m, f"no telemetry from vehicle {vid!r} for "
                                       f"{now - m.telemetry_wall:.1f} s", None))
                    elif (m.first_plan_wall is not None
                          and tel.t_s - m.last_plan_t > w.plan_stall_mission_s):
                        why = m.last_error or "every replan was late or failed"
                        out.append((m, f"no new plan for {tel.t_s - m.last_plan_t:.1f} s of "
                                       f"flight ({why})", None))
                elif m.first_plan_wall is None:
                    if now - m.accepted_wall > w.planning_s:
                        why = m.last_error or ("its first solve is still queued or running"
                                               if m.in_flight is not None else "no solve ran")
                        out.append((m, f"no plan within {w.planning_s:g} s of acceptance "
                                       f"({why})", None))
                elif tel is None:
                    if now - max(m.first_plan_wall, m.telemetry_wall) > w.first_telemetry_s:
                        out.append((m, f"vehicle {vid!r} never reported", None))
                elif now - m.first_plan_wall > w.waiting_s:
                    out.append((m, f"vehicle {vid!r} still waiting {now - m.first_plan_wall:.0f}"
                                   f" s after its first plan", None))
        return out

    def _over_capacity(self) -> list[tuple[Mission, str]]:
        """Missions admitted at a clock speed their fleet turned out not to run at: while the
        reservations exceed the capacity, the newest that have not taken off are withdrawn
        (``busy``); flying missions are never dropped for cost."""
        cap = self.admission.configured_capacity()  # not the CPU share: it comes and goes
        used = self.admission.admitted_cost()
        if used <= cap * 1.001:
            return []
        out: list[tuple[Mission, str]] = []
        with self.lock:
            waiting = [m for mid, m in reversed(self.missions.items())
                       if not m.terminal and m.assigned is not None and self.owns(mid)
                       and (m.telemetry is None or m.telemetry.mode == "waiting")]
        for m in waiting:
            if used <= cap * 1.001:
                break
            c = self.admission.cost(m.request.mission_id)
            if c is None:
                continue
            used -= c.reserved
            self.counters["withdrawn"] += 1
            out.append((m, f"planner {self.instance} is busy: its missions' vehicles run at "
                           f"×{self.admission.fleet_speed():.2g} speed, so its reservations "
                           f"exceed its capacity {cap:.3g} solver-s/s; withdrawn before take-off"
                           f", resubmit later"))
        return out


def _field_of(reason: str) -> str | None:
    """The field a planner's reason names (``field: ...``), if it is one of the request's."""
    head = reason.split(":", 1)[0].strip()
    known = ("start", "target", "planner.max_outage_s", "planner.time_limit_s", "map.bounds",
             "map.no_fly_zones", "wind.speed_m_s")
    return head if head in known else None


def _digest(raw: bytes) -> str:
    """A name for a payload with no mission id, the same in every planner process."""
    return "raw:" + hashlib.blake2b(raw, digest_size=8).hexdigest()


def _start_of(request: MissionRequest) -> tuple[float, float, float, float]:
    st = start_state(request.start)
    return (st.x_m, st.y_m, st.psi_rad, st.phi_rad)


def _state_of(tel: Telemetry) -> tuple[float, float, float, float]:
    return (tel.x_m, tel.y_m, math.radians(tel.heading_deg), math.radians(tel.roll_deg))
