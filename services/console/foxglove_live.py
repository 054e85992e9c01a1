"""The live bus for the Foxglove app: foxglove-sdk's WebSocket server, fed by the console.

Topics and messages are the recorder's (services/recorder/foxglove.py), so one layout
(docs/foxglove/skytether.json) works live and on an MCAP log:

| topic | schema | what |
|---|---|---|
| ``foxglove/vehicles/{vid}/location`` | foxglove.LocationFix | newest position per tick, WGS84 |
| ``foxglove/missions/{id}/map`` | foxglove.GeoJSON | bounds, stations, coverage and zone discs |
| ``foxglove/missions/{id}/plan_path`` | foxglove.GeoJSON | the newest plan's horizon |
| ``foxglove/log`` | foxglove.Log | status transitions, warnings, bus errors |

Work is done only for channels a Foxglove client subscribes to; the positions and plans of a
tick (``TICK_S``) are converted in one vectorised ENU → WGS84 call per map origin. The map and
the newest plan of a mission are sent again to the subscribers of a topic when a client
subscribes to it.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import foxglove
import numpy as np
from foxglove.websocket import ServerListener

from schemas import GeodeticOrigin, MissionRequest
from services.console.state import Event
from services.recorder import foxglove as fx

log = logging.getLogger("skytether.console.foxglove")

TICK_S = 0.1
RESEND_TICKS = 20
"""A topic just subscribed is sent again at the first tick its subscriber is among the channel's
sinks (the listener hears of a subscription before it is in place), for this many ticks."""
"""Positions and plans wait at most this long before they are sent to Foxglove; a vehicle's
newest position of each tick is sent (10 Hz; the Map panel needs no more, as in the recorder)."""
SCHEMAS = {name: foxglove.Schema(name=name, encoding="jsonschema",
                                 data=json.dumps(schema).encode())
           for name, schema in fx.WELL_KNOWN.items()}
LOG_TOPIC = "foxglove/log"
KEEP_MISSIONS = 200
"""Missions whose map and newest plan are kept for late subscribers."""


def location_topic(vehicle_id: str) -> str:
    return f"foxglove/vehicles/{vehicle_id}/location"


def map_topic(mission_id: str) -> str:
    return f"foxglove/missions/{mission_id}/map"


def plan_topic(mission_id: str) -> str:
    return f"foxglove/missions/{mission_id}/plan_path"


class _Listener(ServerListener):
    """Marks latched topics (map, plan) to be sent again when a client subscribes."""

    def __init__(self, owner: FoxgloveLive) -> None:
        self.owner = owner

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.owner.lock:
            self.owner.resend[str(channel.topic)] = RESEND_TICKS

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None


@dataclass
class _Mission:
    request: MissionRequest
    origin: GeodeticOrigin
    vehicle_id: str


@dataclass
class FoxgloveLive:
    """Owns a foxglove Context (only our channels) and its WebSocket server."""

    host: str
    port: int
    context: Any = None
    server: Any = None
    channels: dict[str, Any] = field(default_factory=dict)
    latched: dict[str, bytes] = field(default_factory=dict)
    resend: dict[str, int] = field(default_factory=dict)
    """Topics to send again once subscribed, with the ticks left to wait for the subscriber."""
    lock: threading.Lock = field(default_factory=threading.Lock)
    missions: dict[str, _Mission] = field(default_factory=dict)
    fixes: dict[str, tuple[str, float, float, float]] = field(default_factory=dict)
    """Vehicle id → (mission id, x, y, heading) of its newest sample since the last tick."""
    plans: dict[str, list[list[float]]] = field(default_factory=dict)
    last_plan: dict[str, list[list[float]]] = field(default_factory=dict)
    sent: dict[str, int] = field(default_factory=lambda: {"fixes": 0, "maps": 0, "plans": 0,
                                                           "logs": 0})

    def start(self) -> None:
        self.context = foxglove.Context()
        self.server = foxglove.start_server(
            name="skytether", host=self.host, port=self.port, context=self.context,
            server_listener=_Listener(self))
        self.port = int(self.server.port)
        self._channel(LOG_TOPIC, "foxglove.Log")

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str, schema: str) -> Any:
        ch = self.channels.get(topic)
        if ch is None:
            ch = self.channels[topic] = foxglove.Channel(
                topic, schema=SCHEMAS[schema], message_encoding="json", context=self.context)
        return ch

    def _send(self, topic: str, schema: str, payload: bytes, latch: bool = False) -> None:
        if latch:  # before the channel exists: a client subscribing to it at once gets it again
            with self.lock:
                self.latched[topic] = payload
        ch = self._channel(topic, schema)
        if ch.has_sinks():
            ch.log(payload, log_time=time.time_ns())

    # ------------------------------------------------------------------ inputs
    def learn(self, request: MissionRequest) -> None:
        origin = request.map.origin
        if origin is None or request.mission_id in self.missions:
            return  # no place on the Earth: nothing Foxglove's map can show
        self.missions[request.mission_id] = _Mission(request, origin, request.vehicle_id)
        while len(self.missions) > KEEP_MISSIONS:  # the oldest first (insertion order)
            old = next(iter(self.missions))
            del self.missions[old]
            self.last_plan.pop(old, None)
            with self.lock:
                self.latched.pop(map_topic(old), None)
        self._channel(location_topic(request.vehicle_id), "foxglove.LocationFix")
        self._channel(plan_topic(request.mission_id), "foxglove.GeoJSON")
        doc = fx.map_display(request.map)
        self._send(map_topic(request.mission_id), "foxglove.GeoJSON", fx.geojson_message(doc),
                   latch=True)
        self.sent["maps"] += 1

    def on_events(self, events: list[Event]) -> None:
        for ev in events:
            kind = ev["type"]
            if kind == "telemetry":
                if ev["mission_id"] in self.missions:
                    self.fixes[ev["vehicle_id"]] = (ev["mission_id"], ev["x_m"], ev["y_m"],
                                                    ev["heading_deg"])
            elif kind == "plan":
                if ev["mission_id"] in self.missions:
                    self.plans[ev["mission_id"]] = ev["xy"]
            elif kind == "log":
                level = ev["level"] if ev["level"] in fx.LOG_LEVELS else "info"
                self._send(LOG_TOPIC, "foxglove.Log",
                           fx.log(time.time_ns(), level, ev["message"], "skytether.console"))
                self.sent["logs"] += 1

    # ------------------------------------------------------------------ the tick
    def flush(self) -> None:
        """Send what arrived since the last tick: each vehicle's newest position and each
        mission's newest plan, all converted to WGS84 in one vectorised call per map origin."""
        with self.lock:
            pending, self.resend = self.resend, {}
            again = set()
            for topic, ticks in pending.items():
                ch = self.channels.get(topic)
                if ch is not None and ch.has_sinks():
                    again.add(topic)
                elif ticks > 1:
                    self.resend[topic] = ticks - 1
        plans = {m: xy for m, xy in self.plans.items() if m in self.missions}
        fixes, self.fixes, self.plans = list(self.fixes.values()), {}, {}
        self.last_plan.update(plans)
        for topic in again:
            if topic in self.latched:
                self._send(topic, "foxglove.GeoJSON", self.latched[topic])
        due = [(mid, xy) for mid, xy in self.last_plan.items()
               if xy and (mid in plans or plan_topic(mid) in again)
               and self.channels[plan_topic(mid)].has_sinks()]
        fixes = [f for f in fixes if f[0] in self.missions and self.channels[
            location_topic(self.missions[f[0]].vehicle_id)].has_sinks()]
        if not fixes and not due:
            return
        # per origin (missions on one map share it): the fixes' points, then each plan's
        by_origin: dict[tuple[float, float, float], _Batch] = {}
        for f in fixes:
            o = self.missions[f[0]].origin
            b = by_origin.setdefault((o.lat_deg, o.lon_deg, o.alt_m), _Batch())
            b.fixes.append(f)
            b.x.append(f[1])
            b.y.append(f[2])
        for mid, xy in due:
            o = self.missions[mid].origin
            b = by_origin.setdefault((o.lat_deg, o.lon_deg, o.alt_m), _Batch())
            b.plans.append((mid, len(xy)))
            b.x.extend(p[0] for p in xy)
            b.y.extend(p[1] for p in xy)
        now = time.time_ns()
        for (lat0, lon0, alt0), b in by_origin.items():
            X, Y = np.array(b.x, float), np.array(b.y, float)
            origin = GeodeticOrigin(lat_deg=lat0, lon_deg=lon0, alt_m=alt0)
            lat, lon, alt = fx.enu_to_wgs84_many(X, Y, np.zeros_like(X), origin)
            for i, (mid, _, _, heading) in enumerate(b.fixes):
                vid = self.missions[mid].vehicle_id
                self._send(location_topic(vid), "foxglove.LocationFix",
                           fx.location_fix(now, vid, float(lat[i]), float(lon[i]),
                                           float(alt[i]), heading))
                self.sent["fixes"] += 1
            i = len(b.fixes)
            for mid, n in b.plans:
                doc = fx.wgs84_path_geojson(lat[i:i + n], lon[i:i + n], {
                    "kind": "plan_horizon", "mission_id": mid, "style": {"color": "#1f77b4"}})
                i += n
                self._send(plan_topic(mid), "foxglove.GeoJSON", fx.geojson_message(doc))
                self.sent["plans"] += 1


@dataclass
class _Batch:
    """The points of one map origin converted in one tick: fixes first, then plans."""

    fixes: list[tuple[str, float, float, float]] = field(default_factory=list)
    plans: list[tuple[str, int]] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
