"""A MAVLink test autopilot written with pymavlink, for MAVSDK to talk to over UDP loopback.

It sends HEARTBEAT as a fixed-wing vehicle (PX4 or ArduPilot autopilot id), serves the MAVLink
mission protocol for the mission, fence and rally types (upload: MISSION_COUNT →
MISSION_REQUEST_INT → MISSION_ITEM_INT → MISSION_ACK; download: MISSION_REQUEST_LIST →
MISSION_COUNT → MISSION_REQUEST_INT → MISSION_ITEM_INT → MISSION_ACK), stores the items, and
has the fault modes the exporter must survive.

Storage written after the firmwares' source, independently of the exporter's own rules
(services/export/storage.py), so that the read-back check is tested against a second reading:

- ``ardupilot`` (AP_Mission, MissionItemProtocol_Fence): an item becomes a command record
  (16-bit ``p1``, a location with altitude in whole cm and a relative flag, or a command
  struct such as the speed change) and is rebuilt from it on download. Mission seq 0 is home,
  replaced by the real home on download. Commands without a location come back in frame 0 with
  no position; NAV_WAYPOINT keeps radii as bytes, loiters keep whole-metre radii and a
  direction bit, NAV_TAKEOFF whole degrees. Fence items come back in frame 0, param1 only.
- ``px4`` (MavlinkMissionManager): an item becomes a ``mission_item`` (named fields for commands
  with a position, the seven raw params for frame 2); position commands come back in frame 6/5
  with only the fields stored (NAV_TAKEOFF loses its pitch); a command without a position in
  any frame but 2 is refused (MAV_MISSION_UNSUPPORTED_FRAME). Fence items come back in frame 5.

Fault modes (``fault``):

- ``"error_ack"``: answer mission item ``fault_seq`` of an upload with MISSION_ACK
  ``error_ack_type`` (default MAV_MISSION_INVALID_PARAM1) and drop the transfer; the stored
  items stay as they were (a MAVLink transfer is all or nothing).
- ``"drop_request"``: lose the first item request for ``fault_seq`` of each transfer: on upload
  the peer does not send it, on download it ignores the one it receives. The peer never
  re-requests on its own, so only the library's retry can finish the transfer. (MAVSDK resends
  MISSION_COUNT when the request for seq 0 is lost and re-requests a lost download item; for a
  lost upload request of seq > 0 it waits for the autopilot to ask again, so it times out.)
- ``"never_answer"``: heartbeat, but ignore every mission message.
- ``"alter_item"``: store item ``fault_seq`` with ``alter`` added to its fields (say
  ``{"x": 1}``, 1e-7° of latitude): a vehicle that does not keep what it acknowledged.
- ``"silent"``: send nothing at all (no heartbeat).

``fault_mission_type`` limits the fault to one mission type (0 mission, 1 fence, 2 rally);
``drop_on`` limits ``drop_request`` to ``("up",)`` or ``("down",)``;
``max_items`` caps a transfer: a larger MISSION_COUNT is answered with MAV_MISSION_NO_SPACE.

Run by hand: ``python tests/mavlink_peer.py --connect 14540 --autopilot ardupilot``.
"""

from __future__ import annotations

import argparse
import math
import os
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

os.environ.setdefault("MAVLINK20", "1")  # mission_type is a MAVLink 2 extension field

from pymavlink import mavutil

mav = mavutil.mavlink

Autopilot = Literal["px4", "ardupilot"]
Fault = Literal["error_ack", "drop_request", "never_answer", "silent", "alter_item"]

ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
               "param3", "param4", "x", "y", "z", "mission_type")
AP_LOCATION = {16, 17, 18, 19, 21, 22, 30, 31, 82, 84, 85, 92, 94, 179, 188, 189, 191, 195,
               201}
PX4_POSITION = {16, 17, 19, 21, 22, 31, 84, 85, 195, 201}


def _f(x: float) -> float:
    """A C float."""
    return float(struct.unpack("f", struct.pack("f", x))[0])


def _to_u(x: float, limit: int) -> int:
    return max(0, min(limit, int(_f(x))))


def ardupilot_record(it: dict[str, Any]) -> dict[str, Any] | int:
    """The AP_Mission command record of an uploaded item, or the MAV_MISSION result refusing it."""
    cmd = it["command"]
    rec: dict[str, Any] = {"id": cmd, "p1": 0}
    if cmd == 16:
        rec["p1"] = (min(255, _to_u(it["param3"], 65535)) << 8) | min(255, _to_u(it["param2"],
                                                                                  65535))
    elif cmd == 17:
        rec["p1"] = _to_u(abs(it["param3"]), 65535)
        rec["ccw"] = it["param3"] < 0
    elif cmd == 31:
        rec["p1"] = _to_u(abs(it["param2"]), 65535)
        rec["ccw"] = it["param2"] < 0
        rec["xtrack"] = it["param4"] > 0
    elif cmd == 22:
        rec["p1"] = _to_u(it["param1"], 65535)
    elif cmd == 178:
        rec["speed"] = (_to_u(it["param1"], 255), _f(it["param2"]), _f(it["param3"]))
    if cmd in AP_LOCATION:
        frame = it["frame"]
        if frame not in (0, 2, 3, 5, 6, 10, 11):
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        rec["loc"] = (it["x"], it["y"], int(_f(_f(it["z"]) * 100.0)), frame in (3, 6, 10, 11),
                      frame in (10, 11))
    return rec


def ardupilot_item(rec: dict[str, Any], seq: int) -> dict[str, Any]:
    """``mission_cmd_to_mavlink_int``: the item rebuilt from a command record."""
    out = dict(seq=seq, frame=0, command=rec["id"], current=0, autocontinue=1, param1=0.0,
               param2=0.0, param3=0.0, param4=0.0, x=0, y=0, z=0.0,
               mission_type=mav.MAV_MISSION_TYPE_MISSION)
    cmd, p1 = rec["id"], rec["p1"]
    if cmd == 16:
        out.update(param2=float(p1 & 0xFF), param3=float(p1 >> 8))
    elif cmd == 17:
        out.update(param3=-float(p1) if rec["ccw"] else float(p1))
    elif cmd == 31:
        out.update(param2=-float(p1) if rec["ccw"] else float(p1),
                   param4=1.0 if rec["xtrack"] else 0.0)
    elif cmd == 22:
        out.update(param1=float(p1))
    elif cmd == 178:
        out.update(param1=float(rec["speed"][0]), param2=rec["speed"][1],
                   param3=rec["speed"][2])
    if "loc" in rec:
        lat, lng, alt_cm, relative, terrain = rec["loc"]
        out.update(x=lat, y=lng, z=_f(_f(float(alt_cm)) * _f(0.01)),
                   frame=10 if terrain else 3 if relative else 0)
    return out


def px4_record(it: dict[str, Any]) -> dict[str, Any] | int:
    """PX4's ``mission_item`` of an uploaded item (MISSION_ITEM_INT mode), or the refusal."""
    frame, cmd = it["frame"], it["command"]
    if frame == 2:
        return {"frame": 2, "cmd": cmd, "params": [_f(it[k]) for k in
                                                   ("param1", "param2", "param3", "param4")],
                "x": it["x"], "y": it["y"], "z": _f(it["z"]),
                "autocontinue": it["autocontinue"]}
    if frame not in (0, 3, 5, 6) or cmd not in PX4_POSITION:
        return mav.MAV_MISSION_UNSUPPORTED_FRAME if cmd not in PX4_POSITION else \
            mav.MAV_MISSION_UNSUPPORTED
    rec: dict[str, Any] = {"frame": frame, "cmd": cmd, "lat": it["x"] * 1e-7,
                           "lon": it["y"] * 1e-7, "alt": _f(it["z"]),
                           "relative": frame in (3, 6), "autocontinue": it["autocontinue"]}
    yaw = math.radians(_f(it["param4"])) % (2 * math.pi)
    if cmd == 16:
        rec.update(time_inside=_f(it["param1"]), acceptance=_f(it["param2"]), yaw=_f(yaw))
    elif cmd == 17:
        rec.update(loiter_radius=_f(it["param3"]), yaw=_f(yaw))
    elif cmd in (21, 22):
        rec.update(yaw=_f(yaw))
    elif cmd == 31:
        rec.update(force_heading=it["param1"] > 0, loiter_radius=_f(it["param2"]),
                   xtrack=it["param4"] > 0)
    return rec


def px4_item(rec: dict[str, Any], seq: int) -> dict[str, Any]:
    """``format_mavlink_mission_item`` in int mode."""
    out = dict(seq=seq, frame=rec["frame"], command=rec["cmd"], current=0,
               autocontinue=rec["autocontinue"], param1=0.0, param2=0.0, param3=0.0,
               param4=0.0, x=0, y=0, z=0.0, mission_type=mav.MAV_MISSION_TYPE_MISSION)
    if rec["frame"] == 2:
        p = rec["params"]
        out.update(param1=p[0], param2=p[1], param3=p[2], param4=p[3], x=rec["x"], y=rec["y"],
                   z=rec["z"])
        return out
    out.update(x=round(rec["lat"] * 1e7), y=round(rec["lon"] * 1e7), z=rec["alt"],
               frame=6 if rec["relative"] else 5)
    cmd = rec["cmd"]

    def deg(rad: float) -> float:
        return _f(math.degrees(rad))

    if cmd == 16:
        out.update(param1=rec["time_inside"], param2=rec["acceptance"], param4=deg(rec["yaw"]))
    elif cmd == 17:
        out.update(param3=rec["loiter_radius"], param4=deg(rec["yaw"]))
    elif cmd in (21, 22):
        out.update(param4=deg(rec["yaw"]))
    elif cmd == 31:
        out.update(param1=1.0 if rec["force_heading"] else 0.0, param2=rec["loiter_radius"],
                   param4=1.0 if rec["xtrack"] else 0.0)
    return out


def fence_item(it: dict[str, Any], autopilot: Autopilot) -> dict[str, Any]:
    """A fence vertex or circle as each firmware gives it back."""
    if autopilot == "ardupilot":
        p1 = float(_to_u(it["param1"], 255)) if it["command"] in (5001, 5002) else \
            _f(it["param1"])
        return dict(it, frame=0, current=0, autocontinue=0, param1=p1, param2=0.0, param3=0.0,
                    param4=0.0, z=0.0)
    p1 = float(int(_f(it["param1"]) + 0.5)) if it["command"] in (5001, 5002) else \
        _f(it["param1"])
    return dict(it, frame=5, current=0, autocontinue=0, param1=p1, param2=0.0, param3=0.0,
                param4=0.0, z=_f(it["z"]))


@dataclass
class _Upload:
    mission_type: int
    count: int
    items: list[dict[str, Any]] = field(default_factory=list)


class MavlinkPeer:
    """A fixed-wing test autopilot on ``udpout:127.0.0.1:port`` (MAVSDK listens with udpin)."""

    def __init__(
        self,
        port: int,
        *,
        autopilot: Autopilot = "px4",
        home: tuple[float, float, float] = (39.7508, 30.4819, 800.0),
        fault: Fault | None = None,
        fault_seq: int = 0,
        fault_mission_type: int | None = None,
        error_ack_type: int = mav.MAV_MISSION_INVALID_PARAM1,
        max_items: int | None = None,
        alter: dict[str, float] | None = None,
        drop_on: tuple[str, ...] = ("up", "down"),
        system_id: int = 1,
        heartbeat_period_s: float = 0.2,
        ground_station: bool = False,
    ) -> None:
        self.autopilot = autopilot
        self.home = home
        self.fault = fault
        self.fault_seq = fault_seq
        self.fault_mission_type = fault_mission_type
        self.error_ack_type = error_ack_type
        self.max_items = max_items
        self.alter = alter or {}
        self.drop_on = drop_on
        self.heartbeat_period_s = heartbeat_period_s
        self.ground_station = ground_station
        """Send a ground station's heartbeat (MAV_TYPE_GCS, no autopilot) instead."""
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=system_id,
            source_component=mav.MAV_COMP_ID_MISSIONPLANNER if ground_station else 1,
            dialect="common",
        )
        self.stored: dict[int, list[dict[str, Any]]] = {0: [], 1: [], 2: []}
        self.events: list[tuple[str, int, int]] = []
        """(what happened, mission_type, seq or count), in order."""
        self.lock = threading.Lock()
        self._upload: _Upload | None = None
        self._dropped: set[tuple[str, int]] = set()
        """(direction, mission_type) whose request was already lost in the current transfer."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-peer", daemon=True)

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> MavlinkPeer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.conn.close()

    def __enter__(self) -> MavlinkPeer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- inspection ---------------------------------------------------------------------------
    def items(self, mission_type: int = 0) -> list[dict[str, Any]]:
        with self.lock:
            return [dict(i) for i in self.stored[mission_type]]

    def preload(self, items: list[dict[str, Any]], mission_type: int = 0) -> None:
        """Store items as if uploaded earlier (the 'previous mission' of a failed upload)."""
        with self.lock:
            self.stored[mission_type] = [dict(i, seq=k) for k, i in enumerate(items)]

    def count_events(self, what: str, mission_type: int | None = None) -> int:
        with self.lock:
            return sum(1 for e in self.events
                       if e[0] == what and (mission_type is None or e[1] == mission_type))

    # -- protocol -----------------------------------------------------------------------------
    def _log(self, what: str, mission_type: int, n: int) -> None:
        with self.lock:
            self.events.append((what, mission_type, n))

    def _heartbeat(self) -> None:
        if self.ground_station:
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mav.MAV_STATE_ACTIVE)
            return
        ap = mav.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, ap,
                                     mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                     mav.MAV_STATE_STANDBY)

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.fault != "silent" and now >= next_beat:
                self._heartbeat()
                next_beat = now + self.heartbeat_period_s
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None or self.fault == "silent":
                continue
            if (self._faulty("never_answer", getattr(msg, "mission_type", 0))
                    and msg.get_type().startswith("MISSION_")):
                self._log("ignored", getattr(msg, "mission_type", 0), -1)
                continue
            handler = getattr(self, "_on_" + msg.get_type().lower(), None)
            if handler is not None:
                handler(msg)

    def _faulty(self, fault: Fault, mission_type: int) -> bool:
        return self.fault == fault and self.fault_mission_type in (None, mission_type)

    def _target(self, msg: Any) -> tuple[int, int]:
        return msg.get_srcSystem(), msg.get_srcComponent()

    def _ack(self, msg: Any, mission_type: int, ack_type: int) -> None:
        self._dropped.discard(("up", mission_type))
        self.conn.mav.mission_ack_send(*self._target(msg), ack_type, mission_type)
        self._log("ack" if ack_type == mav.MAV_MISSION_ACCEPTED else f"nack{ack_type}",
                  mission_type, ack_type)

    def _drops(self, direction: str, mission_type: int, seq: int) -> bool:
        """Whether this request is the one to lose (once per transfer)."""
        key = (direction, mission_type)
        if not self._faulty("drop_request", mission_type) or seq != self.fault_seq \
                or key in self._dropped or direction not in self.drop_on:
            return False
        self._dropped.add(key)
        self._log("dropped_request", mission_type, seq)
        return True

    def _request(self, msg: Any, up: _Upload, seq: int) -> None:
        if self._drops("up", up.mission_type, seq):
            return
        self.conn.mav.mission_request_int_send(*self._target(msg), seq, up.mission_type)
        self._log("request", up.mission_type, seq)

    def _on_mission_count(self, msg: Any) -> None:
        mt = msg.mission_type
        self._log("count", mt, msg.count)
        if self.max_items is not None and msg.count > self.max_items:
            self._upload = None
            self._ack(msg, mt, mav.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            with self.lock:
                self.stored[mt] = []
            self._upload = None
            self._ack(msg, mt, mav.MAV_MISSION_ACCEPTED)
            return
        self._upload = _Upload(mt, msg.count)
        self._request(msg, self._upload, 0)

    def _on_mission_item_int(self, msg: Any) -> None:
        up = self._upload
        if up is None or msg.mission_type != up.mission_type:
            return
        expected = len(up.items)
        if msg.seq == expected:
            if self._faulty("error_ack", up.mission_type) and msg.seq == self.fault_seq:
                self._upload = None
                self._ack(msg, up.mission_type, self.error_ack_type)
                return
            item = {k: getattr(msg, k) for k in ITEM_FIELDS}
            if self._faulty("alter_item", up.mission_type) and msg.seq == self.fault_seq:
                item.update({k: item[k] + v for k, v in self.alter.items()})
            if up.mission_type == mav.MAV_MISSION_TYPE_MISSION and not (
                    self.autopilot == "ardupilot" and msg.seq == 0):
                rec = (ardupilot_record if self.autopilot == "ardupilot" else px4_record)(item)
                if isinstance(rec, int):
                    self._upload = None
                    self._ack(msg, up.mission_type, rec)
                    return
            up.items.append(item)
            self._log("item", up.mission_type, msg.seq)
        elif msg.seq > expected:
            return  # out of order: wait for the one we asked for
        if len(up.items) < up.count:
            self._request(msg, up, len(up.items))
            return
        with self.lock:
            self.stored[up.mission_type] = up.items
        self._upload = None
        self._ack(msg, up.mission_type, mav.MAV_MISSION_ACCEPTED)

    def _on_mission_clear_all(self, msg: Any) -> None:
        with self.lock:
            self.stored[msg.mission_type] = []
        self._ack(msg, msg.mission_type, mav.MAV_MISSION_ACCEPTED)

    def _downloaded(self, mission_type: int) -> list[dict[str, Any]]:
        """What the firmware gives back: each stored item through its record (see above)."""
        items = self.items(mission_type)
        if mission_type == mav.MAV_MISSION_TYPE_FENCE:
            return [fence_item(i, self.autopilot) for i in items]
        if mission_type != mav.MAV_MISSION_TYPE_MISSION:
            return items
        out = []
        for item in items:
            if self.autopilot == "ardupilot" and item["seq"] == 0:
                lat, lon, alt = self.home
                out.append(dict(item, frame=mav.MAV_FRAME_GLOBAL,
                                command=mav.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                                param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                                x=round(lat * 1e7), y=round(lon * 1e7), z=alt))
                continue
            if self.autopilot == "ardupilot":
                rec = ardupilot_record(item)
                assert not isinstance(rec, int)
                out.append(ardupilot_item(rec, item["seq"]))
            else:
                rec = px4_record(item)
                assert not isinstance(rec, int)
                out.append(px4_item(rec, item["seq"]))
        return out

    def _on_mission_request_list(self, msg: Any) -> None:
        mt = msg.mission_type
        n = len(self.items(mt))
        self.conn.mav.mission_count_send(*self._target(msg), n, mt)
        self._log("list", mt, n)

    def _on_mission_request_int(self, msg: Any) -> None:
        mt = msg.mission_type
        if self._drops("down", mt, msg.seq):
            return
        items = self._downloaded(mt)
        if not 0 <= msg.seq < len(items):
            self._ack(msg, mt, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = items[msg.seq]
        self.conn.mav.mission_item_int_send(*self._target(msg), *(item[k] for k in ITEM_FIELDS))
        self._log("sent_item", mt, msg.seq)

    _on_mission_request = _on_mission_request_int

    def _on_mission_ack(self, msg: Any) -> None:
        self._log("gcs_ack", msg.mission_type, msg.type)
        self._dropped.discard(("down", msg.mission_type))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", type=int, required=True, help="UDP port MAVSDK listens on")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    args = parser.parse_args()
    with MavlinkPeer(args.connect, autopilot=args.autopilot):
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
