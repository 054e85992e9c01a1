"""What the console knows of each mission, rebuilt from bus messages alone.

No I/O: the bridge feeds decoded messages in and broadcasts the events the methods return.
Each event is a JSON-ready dict with a ``type`` (docs/console.md, "Events").
"""

from __future__ import annotations

import math
import time
from array import array
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas import TERMINAL_STATES, ErrorReply, MissionRequest, MissionStatus, Plan, Telemetry

Event = dict[str, Any]

SNAPSHOT_TRAIL_POINTS = 600
"""Most trail points per mission in the snapshot a page gets when it connects."""
DETAIL_TRAIL_POINTS = 20_000
"""Most trail points in a selected mission's details."""
KEEP_FINISHED = 100
"""Finished missions kept (trail, metrics, export); the oldest are forgotten first."""
SUMMARY_PERIOD_S = 0.5
"""Live figures of a flying mission (time, distance to go, outage) are re-sent this often."""
PLAN_DECIMALS = 2
"""Horizon coordinates sent to the page are rounded to 1 cm."""


def _level(state: str) -> str:
    return {"failed": "error", "rejected": "error", "aborted": "warning"}.get(state, "info")


@dataclass
class Track:
    """One mission as seen on the bus: request (when known), status, flown trail, newest plan."""

    mission_id: str
    request: MissionRequest | None = None
    status: MissionStatus | None = None
    vehicle_id: str | None = None
    t: array = field(default_factory=lambda: array("d"))
    x: array = field(default_factory=lambda: array("d"))
    y: array = field(default_factory=lambda: array("d"))
    link: bytearray = field(default_factory=bytearray)
    last: Telemetry | None = None
    disconnected_s: float = 0.0
    """Time without link so far, from telemetry's ``connected`` (trapezoid between samples)."""
    plan: Event | None = None
    plan_key: tuple[int, str] = (-1, "")
    route: list[list[float]] | None = None
    route_note: str | None = None
    ended_wall: float | None = None
    summary_sent: float = 0.0
    record_asked: bool = False

    @property
    def terminal(self) -> bool:
        return self.status is not None and self.status.state in TERMINAL_STATES

    def add(self, tel: Telemetry) -> bool:
        """Append a flown sample (``waiting`` ones are not flown); False for a stale one."""
        self.last = tel if self.last is None or tel.t_s >= self.last.t_s else self.last
        if tel.mode == "waiting":
            return True
        if self.t:
            dt = tel.t_s - self.t[-1]
            if dt <= 0.0:
                return False
            outage = (2 - self.link[-1] - int(tel.connected)) / 2.0
            self.disconnected_s += dt * outage
        self.t.append(tel.t_s)
        self.x.append(tel.x_m)
        self.y.append(tel.y_m)
        self.link.append(1 if tel.connected else 0)
        return True

    def distance_to_go_m(self) -> float | None:
        if self.request is None or self.last is None:
            return None
        tgt = self.request.target
        return math.hypot(tgt.x_m - self.last.x_m, tgt.y_m - self.last.y_m)

    def summary(self) -> Event:
        st = self.status
        t_s = max(st.t_s if st else 0.0, self.last.t_s if self.last else 0.0)
        togo = self.distance_to_go_m()
        return {
            "mission_id": self.mission_id,
            "vehicle_id": self.vehicle_id,
            "state": st.state if st else "unknown",
            "reason": st.reason if st else None,
            "planner_id": st.planner_id if st else None,
            "t_s": round(t_s, 2),
            "distance_to_go_m": None if togo is None else round(togo, 1),
            "disconnected_s": round(self.disconnected_s, 2),
            "mode": self.last.mode if self.last else None,
            "connected": self.last.connected if self.last else None,
            "metrics": st.metrics.model_dump() if st and st.metrics else None,
            "warnings": list(st.warnings) if st else [],
            "error": st.error.model_dump() if st and st.error else None,
            "has_request": self.request is not None,
            "origin": (self.request.map.origin.model_dump()
                       if self.request is not None and self.request.map.origin else None),
            "samples": len(self.t),
        }

    def trail(self, max_points: int) -> list[list[float]]:
        """[t, x, y, connected] rows, thinned to ``max_points`` keeping every link change and
        the newest sample."""
        n = len(self.t)
        if n == 0:
            return []
        stride = max(1, math.ceil(n / max_points))
        keep = set(range(0, n, stride))
        keep.add(n - 1)
        if stride > 1:
            keep.update(i for i in range(1, n) if self.link[i] != self.link[i - 1])
        return [[round(self.t[i], 2), round(self.x[i], 2), round(self.y[i], 2), self.link[i]]
                for i in sorted(keep)]

    def flown_xy(self) -> list[tuple[float, float]]:
        return list(zip(self.x, self.y, strict=True))

    def detail(self) -> Event:
        return {
            "summary": self.summary(),
            "request": self.request.model_dump(mode="json") if self.request else None,
            "route": self.route,
            "route_note": self.route_note,
            "trail": self.trail(DETAIL_TRAIL_POINTS),
            "plan": self.plan,
        }


def telemetry_event(tel: Telemetry) -> Event:
    return {"type": "telemetry", "mission_id": tel.mission_id, "vehicle_id": tel.vehicle_id,
            "seq": tel.seq, "t_s": tel.t_s, "x_m": tel.x_m, "y_m": tel.y_m,
            "heading_deg": tel.heading_deg, "connected": tel.connected, "mode": tel.mode}


def plan_event(plan: Plan) -> Event:
    """The horizon (or the waypoints when it has none) as [x, y] rows rounded to 1 cm in one
    array operation (a per-coordinate ``round`` cost as much as validating the plan)."""
    pts = [(h.x_m, h.y_m) for h in plan.horizon] or [(w.x_m, w.y_m) for w in plan.waypoints]
    xy = np.round(np.array(pts, dtype=float).reshape(-1, 2), PLAN_DECIMALS).tolist()
    return {"type": "plan", "mission_id": plan.mission_id, "sequence": plan.sequence,
            "planner_id": plan.planner_id, "valid_from_s": plan.valid_from_s,
            "fallback": plan.solve.fallback, "xy": xy}


def log_event(level: str, message: str, mission_id: str | None = None) -> Event:
    return {"type": "log", "level": level, "message": message, "mission_id": mission_id,
            "wall_s": round(time.time(), 3)}


@dataclass
class ConsoleState:
    """Every mission the console has seen, newest last."""

    keep_finished: int = KEEP_FINISHED
    tracks: OrderedDict[str, Track] = field(default_factory=OrderedDict)
    counters: dict[str, int] = field(default_factory=lambda: {
        "telemetry": 0, "plans": 0, "statuses": 0, "bus_errors": 0, "bad_messages": 0,
        "stale_telemetry": 0})

    def track(self, mission_id: str) -> Track:
        tr = self.tracks.get(mission_id)
        if tr is None:
            tr = self.tracks[mission_id] = Track(mission_id)
            self._forget_old()
        return tr

    def _forget_old(self) -> None:
        finished = [m for m, t in self.tracks.items() if t.terminal]
        for mid in finished[: max(0, len(finished) - self.keep_finished)]:
            del self.tracks[mid]

    def _summary(self, tr: Track, now: float) -> Event:
        tr.summary_sent = now
        return {"type": "mission", "mission": tr.summary()}

    # ------------------------------------------------------------------ bus inputs
    def on_request(self, request: MissionRequest) -> list[Event]:
        tr = self.track(request.mission_id)
        tr.request = request
        tr.vehicle_id = request.vehicle_id
        return [self._summary(tr, time.monotonic())]

    def on_status(self, st: MissionStatus) -> list[Event]:
        self.counters["statuses"] += 1
        tr = self.track(st.mission_id)
        previous = tr.status.state if tr.status else None
        tr.status = st
        events = [self._summary(tr, time.monotonic())]
        if st.state != previous:
            reason = f" ({st.reason})" if st.reason else ""
            events.append(log_event(_level(st.state), f"{st.mission_id}: {st.state}{reason}",
                                    st.mission_id))
            for w in st.warnings:
                events.append(log_event("warning", f"{st.mission_id}: {w}", st.mission_id))
            if st.error is not None:
                e = st.error
                where = f" [{e.field}]" if e.field else ""
                events.append(log_event("error", f"{st.mission_id}: {e.code}{where}: {e.message}",
                                        st.mission_id))
        if st.state in TERMINAL_STATES and tr.ended_wall is None:
            tr.ended_wall = time.time()
            self._forget_old()
        return events

    def on_telemetry(self, tel: Telemetry) -> list[Event]:
        self.counters["telemetry"] += 1
        tr = self.track(tel.mission_id)
        tr.vehicle_id = tel.vehicle_id
        if not tr.add(tel):
            self.counters["stale_telemetry"] += 1
            return []
        events = [telemetry_event(tel)]
        now = time.monotonic()
        if now - tr.summary_sent >= SUMMARY_PERIOD_S:
            events.append(self._summary(tr, now))
        return events

    def on_plan(self, plan: Plan) -> list[Event]:
        self.counters["plans"] += 1
        tr = self.track(plan.mission_id)
        seq, pid = tr.plan_key
        # the vehicle's rule: the highest sequence, ties to the smallest planner id
        if plan.sequence < seq or (plan.sequence == seq and plan.planner_id >= pid):
            return []
        tr.plan_key = (plan.sequence, plan.planner_id)
        tr.plan = plan_event(plan)
        return [tr.plan]

    def on_route(self, mission_id: str, xy: list[list[float]] | None, note: str | None
                 ) -> list[Event]:
        tr = self.tracks.get(mission_id)
        if tr is None:
            return []
        tr.route, tr.route_note = xy, note
        return [{"type": "route", "mission_id": mission_id, "xy": xy, "note": note}]

    def on_bus_error(self, err: ErrorReply) -> list[Event]:
        self.counters["bus_errors"] += 1
        where = f" [{err.field}]" if err.field else ""
        who = f"{err.mission_id}: " if err.mission_id else ""
        return [log_event("error", f"{who}{err.code}{where}: {err.message}", err.mission_id)]

    # ------------------------------------------------------------------ outputs
    def snapshot(self) -> Event:
        return {
            "type": "snapshot",
            "missions": [t.summary() for t in self.tracks.values()],
            "trails": {m: t.trail(SNAPSHOT_TRAIL_POINTS) for m, t in self.tracks.items() if t.t},
            "plans": {m: t.plan for m, t in self.tracks.items() if t.plan is not None},
        }
