"""The simulated vehicle fleet: flies the newest Plan of each accepted mission.

Mission time advances in ticks of 0.05 s (20 Hz telemetry); ``speed`` K runs K ticks per wall
tick period. A vehicle waits at its start pose for the first plan, flies the plan's roll
commands with a heading correction (planners/tracking.py), and, when no plan fresher than
``PLAN_STALE_S`` of mission time is in hand, loiters on an orbit its geofence certified clear of
every zone and inside the area, in coverage where it can. Whatever it flies goes through the
geofence (planners/geofence.py), the vehicle-side invariant: out of the zones, inside the area.
A vehicle that waits at its start longer than ``WAITING_BOUND_S`` without a plan is dropped
(its planner, whose watchdog ends such missions sooner, is gone). A mission's aircraft is
spawned on its ``accepted`` status, or on its first plan when that status was missed.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import zenoh

from planners.geofence import Geofence
from planners.tracking import coverage, roll_command
from schemas import TERMINAL_STATES, MissionRecord, MissionRequest, MissionStatus, Plan, Telemetry
from schemas.common import PLAN_STALE_S
from services.bus import keys
from services.bus.codec import JSON, BadMessage, decode, decode_sample, encode, payload_bytes
from services.gcwatch import watch_gc
from services.vehicle.fleet import VehicleFleet, make_fleet
from services.vehicle.models import FlownAircraft

log = logging.getLogger("skytether.vehicle")
BUILD_LOCK = threading.Lock()
"""Aircraft are built one at a time: each mission's aircraft is made in its own thread, and the
GTM design (CasADi trim and Jacobians, built on first use per design point) is not thread-safe:
built concurrently for 20 simultaneous mission starts it segfaulted libcasadi in 2 of 5 load
runs."""

TICK_S = 0.05
WAITING_BOUND_S = 60.0
"""Wall seconds a vehicle waits at its start without any plan before it is dropped."""
KEEP_ENDED = 10_000
"""Ended missions remembered, so that a plan arriving after the end spawns no aircraft."""


def plan_path(plan: Plan, t_s: float, request: MissionRequest
              ) -> tuple[np.ndarray, np.ndarray]:
    """The plan's nodes from the one in force at ``t_s`` on, up to the first within the arrival
    radius (what comes after arrival is not flown)."""
    h = plan.horizon
    k = 0
    while k + 1 < len(h) and h[k + 1].t_s <= t_s + 1e-9:
        k += 1
    xs = np.array([n.x_m for n in h[k:]])
    ys = np.array([n.y_m for n in h[k:]])
    t = request.target
    hit = np.flatnonzero(np.hypot(xs - t.x_m, ys - t.y_m) <= request.planner.arrival_radius_m)
    if hit.size:
        xs, ys = xs[: hit[0] + 1], ys[: hit[0] + 1]
    return xs, ys


def plan_is_newer(new: Plan, old: Plan | None) -> bool:
    """The plan-selection rule of the bus contract: highest sequence, then smallest planner id."""
    if old is None:
        return True
    if new.sequence != old.sequence:
        return new.sequence > old.sequence
    return new.planner_id < old.planner_id


@dataclass
class SimVehicle:
    request: MissionRequest
    aircraft: FlownAircraft
    geofence: Geofence
    plan: Plan | None = None
    t_s: float = 0.0
    seq: int = 0
    mode: Literal["waiting", "tracking", "loiter", "avoid", "done"] = "waiting"
    loiter_dir: int = 0
    finished: bool = False
    arrived: bool = False
    loitering: bool = False
    spawned_wall: float = field(default_factory=time.monotonic)


@dataclass(frozen=True)
class VehicleSettings:
    """Everything a vehicle fleet service is configured with (``skytether serve vehicle``)."""

    speed: float = 1.0
    """Simulated time per wall second (×real time)."""
    model: Literal["gtm", "kinematic"] = "gtm"
    """GTM T-2 with longitudinal control, or bare lateral kinematics."""
    controller: Literal["mpc", "lqr"] = "mpc"
    """The GTM model's longitudinal controller."""


class VehicleService:
    def __init__(
        self,
        session: zenoh.Session,
        instance: str,
        settings: VehicleSettings | None = None,
        *,
        fleet: VehicleFleet | None = None,
    ) -> None:
        self.session = session
        self.instance = instance
        self.settings = settings or VehicleSettings()
        self.speed = self.settings.speed
        self.model = self.settings.model
        self.controller = self.settings.controller
        self.fleet = fleet if fleet is not None else make_fleet(self.model, self.controller)
        """Every mission's aircraft, stepped in one call per tick."""
        self.lock = threading.RLock()
        self.vehicles: dict[str, SimVehicle] = {}
        self.counters = {
            "bad_messages": 0, "ticks": 0, "late_ticks": 0, "loiter_ticks": 0, "avoid_ticks": 0,
        }
        self._decls: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vehicle-sim", daemon=True)
        self._publishers: dict[str, Any] = {}
        self.pending_plans: dict[str, Plan] = {}
        """Plans that arrived before their mission's aircraft was spawned (newest per mission)."""
        self._spawning: set[str] = set()
        """Missions whose aircraft a thread is spawning."""
        self._ended: dict[str, None] = {}
        """Missions known to have ended (the newest ``KEEP_ENDED``): a late plan spawns nothing."""

    def start(self) -> None:
        s = self.session
        self._decls += [
            s.declare_subscriber(keys.STATUS_ANY, self._on_status),
            s.declare_subscriber(keys.PLAN_ANY, self._on_plan),
            s.liveliness().declare_token(keys.alive("vehicle", self.instance)),
        ]
        self._thread.start()
        watch_gc(log)
        log.info(
            "vehicle fleet %s ready (model %s, speed ×%g)", self.instance, self.model, self.speed
        )

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:
                pass

    # ------------------------------------------------------------- bus
    def _on_status(self, sample: zenoh.Sample) -> None:
        st = decode_sample(sample, MissionStatus, self.counters)
        if st is None:
            return
        with self.lock:
            v = self.vehicles.get(st.mission_id)
            if st.state in TERMINAL_STATES:
                if v is not None:
                    v.finished = True
                self._end(st.mission_id)
                return
            if v is not None or st.state != "accepted":
                return
        self._spawn_soon(st.mission_id, "accepted")

    def _end(self, mission_id: str) -> None:
        """Remember an ended mission (locked)."""
        self._ended[mission_id] = None
        while len(self._ended) > KEEP_ENDED:
            self._ended.pop(next(iter(self._ended)))

    def _spawn_soon(self, mission_id: str, why: str) -> None:
        """Spawn the mission's aircraft in a thread of its own, once."""
        with self.lock:
            if (mission_id in self.vehicles or mission_id in self._spawning
                    or mission_id in self._ended):
                return
            self._spawning.add(mission_id)
        log.info("mission %s %s: spawning its aircraft", mission_id, why)
        threading.Thread(target=self._spawn, args=(mission_id,), daemon=True).start()

    def _spawn(self, mission_id: str) -> None:
        try:
            self._spawn_from_record(mission_id)
        finally:
            with self.lock:
                self._spawning.discard(mission_id)

    def _spawn_from_record(self, mission_id: str) -> None:
        """Fetch the accepted mission's request and put its aircraft at the start pose."""
        record = None
        for _ in range(5):
            for reply in self.session.get(keys.mission(mission_id), timeout=2.0):
                if reply.ok is not None:
                    try:
                        record = decode(payload_bytes(reply.ok.payload), MissionRecord)
                    except BadMessage as bad:
                        log.error("mission %s: bad record: %s", mission_id, bad)
            if record is not None:
                break
            time.sleep(0.2)
        if record is None:
            log.error("mission %s: no record could be fetched", mission_id)
            return
        if record.status.state in TERMINAL_STATES:
            return
        with BUILD_LOCK:  # CasADi (trim, linearisation) is not thread-safe
            built = self.fleet.build(record.request)
        # the publisher exists before the aircraft ticks, so no sample (seq 0 on) is dropped
        publisher = self.session.declare_publisher(
            keys.telemetry(record.request.vehicle_id), encoding=JSON
        )
        with self.lock:
            if mission_id in self.vehicles:
                publisher.undeclare()
                return
            aircraft = self.fleet.add(mission_id, built)
            self._publishers[mission_id] = publisher
            self.vehicles[mission_id] = SimVehicle(
                request=record.request, aircraft=aircraft, geofence=Geofence(record.request),
                spawned_wall=time.monotonic(),
            )
            v = self.vehicles[mission_id]
            for plan in (record.last_plan, self.pending_plans.pop(mission_id, None)):
                if plan is not None and plan_is_newer(plan, v.plan):
                    v.plan = plan
        log.info("mission %s: vehicle %s at the start", mission_id, record.request.vehicle_id)

    def _on_plan(self, sample: zenoh.Sample) -> None:
        plan = decode_sample(sample, Plan, self.counters)
        if plan is None:
            return
        with self.lock:
            v = self.vehicles.get(plan.mission_id)
            if v is None:  # the aircraft is still being spawned: keep the plan for it
                if plan_is_newer(plan, self.pending_plans.get(plan.mission_id)):
                    self.pending_plans[plan.mission_id] = plan
                while len(self.pending_plans) > 1000:
                    self.pending_plans.pop(next(iter(self.pending_plans)))
            elif plan_is_newer(plan, v.plan):
                v.plan = plan
        if v is None:  # the accepted status was missed: the plan says the mission is live
            self._spawn_soon(plan.mission_id, "planned")

    # ------------------------------------------------------------- simulation
    def _run(self) -> None:
        period = TICK_S / self.speed
        next_tick = time.monotonic()
        while not self._stop.is_set():
            self._tick()
            self.counters["ticks"] += 1
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                self.counters["late_ticks"] += 1
                if delay < -1.0:  # far behind (a stall): do not try to catch up in a burst
                    next_tick = time.monotonic()

    def _tick(self) -> None:
        with self.lock:
            items = list(self.vehicles.items())
        flying: list[tuple[str, SimVehicle]] = []
        commands: dict[str, float] = {}
        for mid, v in items:
            if v.finished:
                self._publish(mid, v, final=True)
                with self.lock:
                    self.vehicles.pop(mid, None)
                    self._end(mid)
                self.fleet.remove(mid)
                pub = self._publishers.pop(mid, None)
                if pub is not None:
                    pub.undeclare()
                continue
            with self.lock:
                plan = v.plan
            if v.mode == "waiting":
                if plan is None:
                    if time.monotonic() - v.spawned_wall > WAITING_BOUND_S:
                        log.error("mission %s: no plan %g s after the vehicle spawned: dropped",
                                  mid, WAITING_BOUND_S)
                        v.finished = True
                        continue
                    if self.counters["ticks"] % 10 == 0:
                        self._publish(mid, v)
                    continue
                v.mode = "tracking"
            if v.arrived:
                self._publish(mid, v)
                continue
            commands[mid] = self._fly(v, plan)
            flying.append((mid, v))
        self.fleet.step(commands, TICK_S)  # every flying aircraft, in one call
        for mid, v in flying:
            v.t_s = round(v.t_s + TICK_S, 9)
            req = v.request
            s = v.aircraft.lateral
            if (
                math.hypot(s.x_m - req.target.x_m, s.y_m - req.target.y_m)
                <= req.planner.arrival_radius_m
            ):
                v.arrived = True
                v.mode = "done"
            self._publish(mid, v)

    def _fly(self, v: SimVehicle, plan: Plan | None) -> float:
        """The roll command to fly this tick (tracking, loiter or the geofence's)."""
        req = v.request
        state = v.aircraft.lateral
        cmd = None
        path = None
        if plan is not None and v.t_s - plan.valid_from_s <= PLAN_STALE_S:
            cmd = roll_command(plan.horizon, v.t_s, state, req.vehicle)
            if cmd is not None:
                path = plan_path(plan, v.t_s, req)
        if cmd is None:
            if not v.loitering:
                log.warning(
                    "mission %s: no fresh plan at t=%.2f s, loitering", req.mission_id, v.t_s
                )
            v.loitering = True
            self.counters["loiter_ticks"] += 1
        else:
            v.loitering = False
        mode: Literal["loiter", "tracking", "avoid"] = "loiter" if v.loitering else "tracking"
        # the last line of defence (planners/geofence.py): out of every zone, inside the area
        cmd, overridden = v.geofence.command(state, cmd, TICK_S, path=path)
        if overridden:
            if v.mode != "avoid":
                log.warning("mission %s: geofence: the %s command leaves no way out of the "
                            "zones or the area at t=%.2f s, escaping", req.mission_id, mode,
                            v.t_s)
            mode = "avoid"
            self.counters["avoid_ticks"] += 1
        v.mode = mode
        return cmd

    def _publish(self, mid: str, v: SimVehicle, final: bool = False) -> None:
        fields = v.aircraft.telemetry_fields()
        connected, station = coverage(v.request.map, fields["x_m"], fields["y_m"])
        tel = Telemetry(
            vehicle_id=v.request.vehicle_id,
            mission_id=mid,
            seq=v.seq,
            t_s=v.t_s,
            connected=connected,
            serving_station=station,
            mode="done" if (final or v.arrived) else v.mode,
            plan_sequence=v.plan.sequence if v.plan else None,
            **fields,
        )
        v.seq += 1
        pub = self._publishers.get(mid)
        if pub is not None:
            pub.put(encode(tel))
