"""The recorder's logic, independent of the bus: every sample → its topic's channel in the file
of its mission, plus Foxglove messages derived from it (map, positions, plan paths, log lines)."""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import platform
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from planners.geo import map_to_geojson
from schemas import (
    SCHEMA_VERSION,
    TERMINAL_STATES,
    ErrorReply,
    MissionRequest,
    MissionStatus,
    Plan,
    Telemetry,
)
from services.bus import keys
from services.recorder import foxglove
from services.recorder.files import McapFile

log = logging.getLogger("skytether.recorder")

BUS_GROUP = "_bus"
"""File group of messages that belong to no mission (errors without a mission, unknown keys)."""
UNDECODABLE_TOPIC = "recorder/undecodable"
LOG_TOPIC = "foxglove/log"
META_RECORDER = "skytether.recorder"
META_MISSION = "skytether.mission"
META_CLOSE = "skytether.recorder.close"
MAP_ATTACHMENT = "map.geojson"

_MID = re.compile(rb'"mission_id"\s*:\s*"([^"]+)"')
_NUM = r'\s*:\s*(-?[0-9][0-9.eE+\-]*)'
_TS = re.compile(rb'"t_s"' + _NUM.encode())
_SEQ = re.compile(rb'"seq"' + _NUM.encode())
_X = re.compile(rb'"x_m"' + _NUM.encode())
_Y = re.compile(rb'"y_m"' + _NUM.encode())
_ALT = re.compile(rb'"altitude_m"' + _NUM.encode())
_HDG = re.compile(rb'"heading_deg"' + _NUM.encode())
_VALID = re.compile(rb'"valid_from_s"' + _NUM.encode())

SCHEMA_OF_KIND: dict[str, type[BaseModel]] = {
    "telemetry": Telemetry,
    "plan": Plan,
    "status": MissionStatus,
    "submit": MissionRequest,
    "errors": ErrorReply,
}


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


def software_versions() -> dict[str, str]:
    return {
        "skytether": _version("skytether"),
        "mcap": _version("mcap"),
        "eclipse-zenoh": _version("eclipse-zenoh"),
        "pydantic": _version("pydantic"),
        "python": platform.python_version(),
        "schema_version": str(SCHEMA_VERSION),
    }


@dataclass
class RecorderStats:
    """What the recorder saw: ``received`` bus samples vs ``written`` bus messages."""

    received: int = 0
    written: int = 0
    undecodable: int = 0
    deletes: int = 0
    liveliness: int = 0
    """Liveliness changes of services (up/down), written as log lines."""
    derived_written: int = 0
    telemetry_seq_missing: int = 0
    """Telemetry messages missing upstream (gaps in a vehicle's ``seq``), not recorder drops."""
    fixes_unplaced: int = 0
    """Positions not turned into LocationFix: the mission's map has no origin or is unknown."""
    missions: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def dropped(self) -> int:
        return self.received - self.written

    def as_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["dropped"] = self.dropped
        return d


@dataclass
class _Route:
    """What a key expression is, parsed once per key."""

    topic: str
    kind: str  # telemetry | plan | status | submit | errors | other
    mission_id: str | None
    vehicle_id: str | None
    schema_name: str | None
    schema: dict[str, Any] | None


@dataclass
class _Vehicle:
    last_seq: int | None = None
    last_fix_t: float = float("-inf")


@dataclass
class _Group:
    """The files of one mission (or of the bus): parts rotate by size."""

    name: str
    part: int = 0
    file: McapFile | None = None
    missions: set[str] = field(default_factory=set)
    """Missions seen in this series (one with ``split="mission"``)."""
    described: set[str] = field(default_factory=set)
    """Missions whose metadata, attachment and map the open part holds."""
    close_at: float | None = None
    last_path_ns: dict[str, int] = field(default_factory=dict)
    fixes: list[tuple[int, int, str, str, float, float, float, float | None]] = field(
        default_factory=list)
    """Queued positions: log ns, publish ns, vehicle, mission, x, y, up, heading."""


def _route(key: str) -> _Route:
    kind, mid, vid = "other", None, None
    leaf = keys.mission_leaf_of(key)
    if key == keys.SUBMIT:
        kind = "submit"
    elif key == keys.ERRORS:
        kind = "errors"
    elif (vid := keys.vehicle_id_of(key)) is not None:
        kind = "telemetry"
    elif leaf is not None:
        mid = leaf[0]
        kind = {"plan": "plan", "status": "status"}.get(leaf[1], "other")
    else:
        mid = keys.export_mission_of(key)
    model = SCHEMA_OF_KIND.get(kind)
    return _Route(
        topic=key, kind=kind, mission_id=mid, vehicle_id=vid,
        schema_name=f"skytether.{model.__name__}" if model else None,
        schema=_json_schema(model) if model else None,
    )


_SCHEMAS: dict[type[BaseModel], dict[str, Any]] = {}


def _json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """``model_json_schema()``, generated once per model (it costs ~4 ms)."""
    schema = _SCHEMAS.get(model)
    if schema is None:
        schema = _SCHEMAS[model] = model.model_json_schema()
    return schema


def _num(rx: re.Pattern[bytes], payload: bytes) -> float | None:
    m = rx.search(payload)
    if m is None:
        return None
    try:
        return float(m.group(1))
    except ValueError:
        return None


def _stamp_utc() -> str:
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")


class Recorder:
    """Writes bus samples into MCAP files, one group (file series) per mission.

    ``split="mission"`` gives each mission its own files and the rest of the bus its own;
    ``split="none"`` writes everything into one series. A part is closed and the next one opened
    when it reaches ``max_mb``; a mission's file is closed ``linger_s`` after its terminal status
    or after ``idle_close_s`` without messages.
    """

    def __init__(
        self,
        out_dir: Path,
        max_mb: float,
        instance: str,
        *,
        split: str = "mission",
        fix_hz: float = 5.0,
        plan_path_hz: float = 1.0,
        flush_s: float = 1.0,
        chunk_kb: int = 1024,
        linger_s: float = 5.0,
        idle_close_s: float = 120.0,
        lookup: Callable[[str], None] | None = None,
    ) -> None:
        if max_mb <= 0:
            raise ValueError(f"max_mb: must be positive, got {max_mb:g}")
        if split not in ("mission", "none"):
            raise ValueError(f"split: must be mission or none, got {split!r}")
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.max_bytes = int(max_mb * 1e6)
        self.chunk_size = max(4096, min(chunk_kb * 1024, self.max_bytes // 4))
        self.check_bytes = max(1024, self.chunk_size // 16)
        """Raw bytes between two size checks (each check is a ``tell()``)."""
        self.instance = instance
        self.split = split
        self.fix_period_s = 1.0 / fix_hz if fix_hz > 0 else 0.0
        self.plan_path_period_ns = int(1e9 / plan_path_hz) if plan_path_hz > 0 else 0
        self.flush_s = flush_s
        self.linger_s = linger_s
        self.idle_close_s = idle_close_s
        self.lookup = lookup
        self.stats = RecorderStats()
        self.versions = software_versions()
        self.library = f"skytether-recorder/{self.versions['skytether']}"
        self._routes: dict[str, _Route] = {}
        self._groups: dict[str, _Group] = {}
        self._vehicles: dict[str, _Vehicle] = {}
        self._known_missions: set[str] = set()
        self._map_cache: dict[str, tuple[bytes, bytes]] = {}
        self._requests: dict[str, MissionRequest] = {}
        self._states: dict[str, str] = {}
        self._t0 = time.monotonic()

    # ---------------------------------------------------------------- files
    def _group_name(self, mission_id: str | None) -> str:
        if self.split == "none":
            return "all"
        return mission_id or BUS_GROUP

    def _group(self, mission_id: str | None) -> _Group:
        name = self._group_name(mission_id)
        g = self._groups.get(name)
        if g is None:
            g = self._groups[name] = _Group(name=name)
        return g

    def _file(self, g: _Group) -> McapFile:
        if g.file is None:
            g.part += 1
            path = self.out_dir / f"skytether_{g.name}_{_stamp_utc()}_{g.part:03d}.mcap"
            g.file = McapFile(path, chunk_size=self.chunk_size, library=self.library)
            self.stats.files.append(str(path))
            meta = {"instance": self.instance, "group": g.name, "part": str(g.part),
                    "started_utc": datetime.now(UTC).isoformat(), "split": self.split}
            meta.update(self.versions)
            g.file.metadata(META_RECORDER, meta)
            for mid in sorted(g.missions):
                if mid in self._requests:
                    self._write_mission(g, self._requests[mid])
            log.info("recording %s", path)
        return g.file

    def _close_file(self, g: _Group, reason: str) -> None:
        f = g.file
        if f is None:
            return
        for mid in sorted(g.missions - g.described):
            if mid in self._requests:
                self._write_mission(g, self._requests[mid])
        self._place_fixes(g)
        now = time.time_ns()
        self._log(g, now, "info", f"recorder: closing part {g.part} ({reason}), "
                  f"{f.messages} messages in it")
        f.metadata(META_CLOSE, {"reason": reason, "messages": str(f.messages),
                                "closed_utc": datetime.now(UTC).isoformat()})
        f.close()
        g.file = None
        g.described = set()
        log.info("closed %s (%s)", f.path, reason)

    def _write_mission(self, g: _Group, req: MissionRequest) -> None:
        f = self._file(g)
        g.described.add(req.mission_id)
        f.metadata(META_MISSION, {"mission_id": req.mission_id,
                                  "request": req.model_dump_json(),
                                  "schema_version": str(SCHEMA_VERSION)})
        if req.map.origin is None:
            self._log(g, time.time_ns(), "warning",
                      f"mission {req.mission_id}: map has no origin, no map view or positions")
            return
        attachment, display = self._map_views(req)
        name = MAP_ATTACHMENT if self.split == "mission" else f"{req.mission_id}/{MAP_ATTACHMENT}"
        f.attachment(name, "application/geo+json", attachment)
        cid = f.channel(f"foxglove/missions/{req.mission_id}/map", "foxglove.GeoJSON",
                        foxglove.GEOJSON_SCHEMA)
        now = time.time_ns()
        f.write(cid, now, now, display)
        self.stats.derived_written += 1

    def _map_views(self, req: MissionRequest) -> tuple[bytes, bytes]:
        """(map GeoJSON attachment, Map-panel GeoJSON message), cached per distinct map: a
        fleet of missions on one map costs one conversion."""
        key = req.map.model_dump_json()
        views = self._map_cache.get(key)
        if views is None:
            if len(self._map_cache) > 64:
                self._map_cache.clear()
            views = (json.dumps(map_to_geojson(req.map)).encode(),
                     foxglove.geojson_message(foxglove.map_display(req.map)))
            self._map_cache[key] = views
        return views

    def _log(self, g: _Group, t_ns: int, level: str, message: str) -> None:
        f = self._file(g)
        cid = f.channel(LOG_TOPIC, "foxglove.Log", foxglove.LOG_SCHEMA)
        f.write(cid, t_ns, t_ns, foxglove.log(t_ns, level, message, f"recorder/{self.instance}"))
        self.stats.derived_written += 1

    # ---------------------------------------------------------------- samples
    def on_sample(self, key: str, payload: bytes, log_ns: int) -> None:
        """Record one bus sample (a put); ``log_ns`` is its receive time."""
        self.stats.received += 1
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = _route(key)
        head = payload[:1] if payload[:1] == b"{" else payload.lstrip()[:1]
        if head != b"{":
            self._undecodable(key, payload, log_ns)
            return
        mid = route.mission_id
        if mid is None:
            m = _MID.search(payload)
            mid = m.group(1).decode() if m else None
        g = self._group(mid)
        if mid is not None and mid not in g.missions:
            g.missions.add(mid)
            if mid in self._requests and g.file is not None:
                self._write_mission(g, self._requests[mid])
        f = self._file(g)
        pub_ns = log_ns
        if route.kind == "telemetry":
            t_s = _num(_TS, payload)
            if t_s is not None:
                pub_ns = int(t_s * 1e9)
                self._telemetry(g, route.vehicle_id or "", mid or "", payload, log_ns, t_s)
        elif route.kind == "plan":
            v = _num(_VALID, payload)
            if v is not None:
                pub_ns = int(v * 1e9)
            last = g.last_path_ns.get(mid or "", 0)
            if self.plan_path_period_ns and log_ns - last >= self.plan_path_period_ns:
                g.last_path_ns[mid or ""] = log_ns
                self._plan_path(g, mid, payload, log_ns)
        elif route.kind in ("status", "errors", "submit"):
            pub_ns = self._event(g, route, mid, payload, log_ns)
        cid = f.channel(route.topic, route.schema_name, route.schema)
        f.write(cid, log_ns, pub_ns, payload)
        self.stats.written += 1
        if mid is not None and mid not in self._known_missions:
            self._known_missions.add(mid)
            self.stats.missions.append(mid)
            if mid not in self._requests and self.lookup is not None and route.kind != "submit":
                self.lookup(mid)
        f.unchecked_bytes += len(payload)
        if f.unchecked_bytes >= self.check_bytes:
            f.unchecked_bytes = 0
            self._maybe_rotate(g)

    def on_liveliness(self, key: str, alive: bool, log_ns: int) -> None:
        """A service's liveliness token appeared or vanished: a log line on the bus series."""
        self.stats.liveliness += 1
        who = key.removeprefix(keys.ROOT + "/alive/")
        self._log(self._group(None), log_ns, "info" if alive else "warning",
                  f"{who} {'up' if alive else 'down'}")

    def on_delete(self, key: str, log_ns: int) -> None:
        self.stats.deletes += 1
        self._log(self._group(keys.mission_id_of(key)), log_ns, "info", f"delete {key}")

    def _undecodable(self, key: str, payload: bytes, log_ns: int) -> None:
        g = self._group(None)
        f = self._file(g)
        cid = f.channel(UNDECODABLE_TOPIC, None, None)
        doc = {"key": key, "payload_b64": base64.b64encode(payload).decode()}
        f.write(cid, log_ns, log_ns, json.dumps(doc).encode())
        self.stats.undecodable += 1
        self.stats.written += 1

    def _telemetry(self, g: _Group, vid: str, mid: str, payload: bytes, log_ns: int,
                   t_s: float) -> None:
        v = self._vehicles.get(vid)
        if v is None:
            v = self._vehicles[vid] = _Vehicle()
        seq = _num(_SEQ, payload)
        if seq is not None:
            s = int(seq)
            if v.last_seq is not None and s > v.last_seq + 1:
                self.stats.telemetry_seq_missing += s - v.last_seq - 1
            v.last_seq = s if v.last_seq is None else max(s, v.last_seq)
        if t_s - v.last_fix_t >= self.fix_period_s - 1e-6 or t_s < v.last_fix_t:
            x, y = _num(_X, payload), _num(_Y, payload)
            if x is None or y is None:
                return
            v.last_fix_t = t_s
            g.fixes.append((log_ns, int(t_s * 1e9), vid, mid, x, y,
                            _num(_ALT, payload) or 0.0, _num(_HDG, payload)))
            if len(g.fixes) >= 4096:
                self._place_fixes(g)

    def _place_fixes(self, g: _Group) -> None:
        self._place_all([g])

    def _place_all(self, groups: list[_Group]) -> None:
        """Turn queued positions into LocationFix messages: one vectorised ENU → WGS84
        conversion per distinct map origin, however many missions share it. Positions of a
        mission whose request is still unknown wait for it."""
        batches: dict[tuple[float, float, float], list[tuple[_Group, list[Any]]]] = {}
        origins: dict[tuple[float, float, float], Any] = {}
        for g in groups:
            if not g.fixes:
                continue
            waiting, ready = [], []
            for fx in g.fixes:
                req = self._requests.get(fx[3])
                if req is None:
                    waiting.append(fx)
                elif req.map.origin is None:
                    self.stats.fixes_unplaced += 1
                else:
                    ready.append(fx)
            if len(waiting) > 100_000:
                self.stats.fixes_unplaced += len(waiting)
                waiting = []
            g.fixes = waiting
            by: dict[tuple[float, float, float], list[Any]] = {}
            for fx in ready:
                o = self._requests[fx[3]].map.origin
                assert o is not None
                k = (o.lat_deg, o.lon_deg, o.alt_m)
                origins[k] = o
                by.setdefault(k, []).append(fx)
            for k, fxs in by.items():
                batches.setdefault(k, []).append((g, fxs))
        for k, members in batches.items():
            arr = np.array([(fx[4], fx[5], fx[6]) for _, fxs in members for fx in fxs], float)
            lat, lon, alt = foxglove.enu_to_wgs84_many(arr[:, 0], arr[:, 1], arr[:, 2],
                                                       origins[k])
            i = 0
            for g, fxs in members:
                f = self._file(g)
                for log_ns, pub_ns, vid, _, _, _, _, hdg in fxs:
                    cid = f.channel(f"foxglove/vehicles/{vid}/location", "foxglove.LocationFix",
                                    foxglove.LOCATION_FIX_SCHEMA)
                    f.write(cid, log_ns, pub_ns,
                            foxglove.location_fix(log_ns, vid, float(lat[i]), float(lon[i]),
                                                  float(alt[i]), hdg))
                    i += 1
                self.stats.derived_written += len(fxs)

    def _plan_path(self, g: _Group, mid: str | None, payload: bytes, log_ns: int) -> None:
        req = self._requests.get(mid or "")
        if req is None or req.map.origin is None or mid is None:
            return
        try:
            doc = json.loads(payload)
            pts = [(float(h["x_m"]), float(h["y_m"])) for h in doc.get("horizon") or []]
            if not pts:
                pts = [(float(w["x_m"]), float(w["y_m"])) for w in doc.get("waypoints") or []]
        except (ValueError, TypeError, KeyError):
            return
        if not pts:
            return
        props = {"kind": "plan", "sequence": doc.get("sequence"),
                 "planner_id": doc.get("planner_id"), "style": {"color": "#1f77b4"}}
        gj = foxglove.path_geojson(pts, req.map.origin, props)
        f = self._file(g)
        cid = f.channel(f"foxglove/missions/{mid}/plan_path", "foxglove.GeoJSON",
                        foxglove.GEOJSON_SCHEMA)
        f.write(cid, log_ns, log_ns, foxglove.geojson_message(gj))
        self.stats.derived_written += 1

    def _event(self, g: _Group, route: _Route, mid: str | None, payload: bytes,
               log_ns: int) -> int:
        """Status transitions and errors become log lines; a submitted request is learned."""
        try:
            doc = json.loads(payload)
        except ValueError:
            return log_ns
        if route.kind == "submit":
            with contextlib.suppress(ValidationError):
                self.learn_request(MissionRequest.model_validate(doc))
            return log_ns
        if route.kind == "errors":
            self._log(g, log_ns, "error", f"error {doc.get('code')}: {doc.get('message')}"
                      + (f" (field {doc['field']})" if doc.get("field") else ""))
            return log_ns
        state = doc.get("state")
        prev = self._states.get(mid or "")
        if state != prev:
            level = ("error" if state in ("failed", "rejected") or doc.get("error")
                     else "warning" if state == "aborted" else "info")
            msg = f"mission {mid}: {prev or '-'} → {state}"
            if doc.get("reason"):
                msg += f" ({doc['reason']})"
            err = doc.get("error") or {}
            if err:
                msg += f"; error {err.get('code')}: {err.get('message')}"
            self._log(g, log_ns, level, msg)
            self._states[mid or ""] = str(state)
            if state in TERMINAL_STATES and self.split == "mission":
                g.close_at = time.monotonic() + self.linger_s
        t_s = doc.get("t_s")
        return int(float(t_s) * 1e9) if isinstance(t_s, int | float) else log_ns

    # ---------------------------------------------------------------- missions
    def learn_request(self, req: MissionRequest) -> None:
        """The mission's request (from the MissionRecord queryable or a submit)."""
        if req.mission_id in self._requests:
            return
        self._requests[req.mission_id] = req
        g = self._group(req.mission_id)
        g.missions.add(req.mission_id)
        if g.file is not None:
            self._write_mission(g, req)
        # its queued positions are placed at the next tick, batched with every other mission's

    def has_request(self, mission_id: str) -> bool:
        return mission_id in self._requests

    # ---------------------------------------------------------------- time
    def _maybe_rotate(self, g: _Group) -> None:
        f = g.file
        if f is None:
            return
        # written (compressed) bytes plus a bound on the open chunk once compressed
        if f.size_bytes() + self.chunk_size // 4 >= self.max_bytes:
            self._close_file(g, f"size limit {self.max_bytes / 1e6:g} MB")

    def tick(self) -> None:
        """Periodic work: place positions, flush chunks older than ``flush_s``, rotate, close."""
        now = time.monotonic()
        self._place_all([g for g in self._groups.values() if g.fixes and g.file is not None])
        for g in list(self._groups.values()):
            f = g.file
            if f is None:
                continue
            if now - f.last_flush >= self.flush_s:
                f.flush()
            self._maybe_rotate(g)
            if g.file is None:
                continue
            if g.close_at is not None and now >= g.close_at:
                g.close_at = None
                self._close_file(g, f"mission {self._states.get(g.name, 'ended')}")
                self._forget(g)
            elif self.split == "mission" and now - f.last_message >= self.idle_close_s:
                self._close_file(g, f"idle for {self.idle_close_s:g} s")

    def _forget(self, g: _Group) -> None:
        """Drop what a finished mission holds (its request with the map, its state), so a
        recorder running for weeks stays small; a late message starts the mission afresh."""
        if g.fixes:
            return
        self._groups.pop(g.name, None)
        for mid in g.missions:
            self._requests.pop(mid, None)
            self._states.pop(mid, None)
            self._known_missions.discard(mid)
        for key in [k for k, r in self._routes.items() if r.mission_id in g.missions]:
            del self._routes[key]

    def close(self) -> RecorderStats:
        """Close every file cleanly and log received vs written."""
        self._place_all([g for g in self._groups.values() if g.fixes and g.file is not None])
        for g in self._groups.values():
            self._close_file(g, "recorder stopped")
        s = self.stats
        s.elapsed_s = time.monotonic() - self._t0
        if s.dropped:
            log.warning("recorder %s: received %d bus messages but wrote %d (%d lost)",
                        self.instance, s.received, s.written, s.dropped)
        else:
            log.info("recorder %s: received %d, wrote %d bus messages, 0 lost",
                     self.instance, s.received, s.written)
        return s
