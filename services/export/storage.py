"""What an autopilot gives back for an item it stored: each firmware's storage rules.

An autopilot does not keep MISSION_ITEM_INT messages; it keeps its own command records and
rebuilds an item on download. The read-back check compares the download with
:func:`stored_form` of what was uploaded, so a correct upload verifies exactly and a changed
item does not. The rules below are read from the firmwares' source (docs/export.md,
"Storage rules", names the files):

ArduPilot (ArduPlane 4.x, ``AP_Mission::mavlink_int_to_mission_cmd`` and
``mission_cmd_to_mavlink_int``; fence: ``MissionItemProtocol_Fence``):

- Mission seq 0 is home; on download it is the vehicle's real home.
- A command without a location (DO_CHANGE_SPEED, RETURN_TO_LAUNCH, ...) comes back with frame 0
  and x = y = z = 0. A command with a location comes back in frame 3 when its altitude was
  relative (frames 3, 6), 10 above terrain (10, 11), else 0 (0, 2, 5); the altitude is kept in
  whole centimetres (truncated).
- ``autocontinue`` comes back 1; ``current`` is 1 only on the command being executed.
- Params are the fields of the command record: NAV_WAYPOINT keeps the acceptance radius
  (param2) and pass-by distance (param3) as whole metres, at most 255; LOITER_UNLIM and
  LOITER_TO_ALT keep the radius as whole metres with its sign as the direction; NAV_TAKEOFF
  keeps the pitch as whole degrees; DO_CHANGE_SPEED keeps the speed type as a byte and the speed
  and throttle as 32-bit floats. Everything else comes back 0.
- Fence items come back in frame 0 with z = 0, ``current`` = ``autocontinue`` = 0; param1 is the
  vertex count (polygons) or the radius as a 32-bit float (circles).

PX4 (``MavlinkMissionManager::parse_mavlink_mission_item`` / ``format_mavlink_mission_item``,
MISSION_ITEM_INT mode as MAVSDK uses it):

- No home item. A command without a location must be sent in frame 2 (MAV_FRAME_MISSION) and
  comes back with its params, x, y and z as sent. A command with a location comes back in
  frame 6 (relative altitude) or 5, with only the params that command stores: NAV_WAYPOINT
  param1, param2, param4 (yaw); LOITER_UNLIM param3 (signed radius), param4; NAV_TAKEOFF
  param4 only (the pitch is not stored); LOITER_TO_ALT param1 and param4 as 0/1, param2.
- Fence items come back in frame 5 with ``autocontinue`` 0; param1 the vertex count (rounded)
  or the radius.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from typing import Literal

from planners.mission_items import RawItem

Firmware = Literal["px4", "ardupilot"]

CMD_WAYPOINT = 16
CMD_LOITER_UNLIM = 17
CMD_LOITER_TURNS = 18
CMD_RETURN_TO_LAUNCH = 20
CMD_LAND = 21
CMD_TAKEOFF = 22
CMD_LOITER_TO_ALT = 31
CMD_DO_CHANGE_SPEED = 178
FENCE_POLYGON = (5001, 5002)
FENCE_CIRCLE = (5003, 5004)

ARDUPILOT_LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 188, 189,
                                         191, 195, 201, 84, 85, 94})
"""``AP_Mission::stored_in_location``: the mission commands stored with a position."""
PX4_POSITION_COMMANDS = frozenset({16, 17, 19, 21, 22, 31, 84, 85, 201, 195})
"""Commands PX4 accepts in a global frame (``parse_mavlink_mission_item``)."""

RELATIVE_FRAMES = (3, 6)
TERRAIN_FRAMES = (10, 11)


def f32(x: float) -> float:
    """The value after a round trip through a C ``float``."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _uint(x: float, bits: int) -> int:
    """A C float → unsigned conversion of a value in range: truncation towards zero."""
    return max(0, min((1 << bits) - 1, int(f32(x))))


def _ardupilot_mission(item: RawItem) -> RawItem:
    cmd = item.command
    p = [0.0, 0.0, 0.0, 0.0]
    if cmd == CMD_WAYPOINT:
        p[1] = float(min(255, _uint(item.param2, 16)))
        p[2] = float(min(255, _uint(item.param3, 16)))
    elif cmd == CMD_LOITER_UNLIM:
        p[2] = math.copysign(float(_uint(abs(item.param3), 16)), -1.0 if item.param3 < 0 else 1.0)
    elif cmd == CMD_LOITER_TO_ALT:
        p[1] = math.copysign(float(_uint(abs(item.param2), 16)), -1.0 if item.param2 < 0 else 1.0)
        p[3] = 1.0 if item.param4 > 0 else 0.0
    elif cmd == CMD_LOITER_TURNS:
        turns = item.param1 * 256.0 if 0 < item.param1 < 1 else item.param1
        low = min(255, _uint(turns, 16))
        radius = abs(item.param3)
        big = radius > 255
        high = min(255, _uint(radius * 0.1 if big else radius, 8))
        p[0] = low / 256.0 if 0 < item.param1 < 1 else float(low)
        p[2] = float(high) * (10.0 if big else 1.0) * (-1.0 if item.param3 < 0 else 1.0)
        p[3] = 1.0 if item.param4 > 0 else 0.0
    elif cmd == CMD_TAKEOFF:
        p[0] = float(_uint(item.param1, 16))
    elif cmd == CMD_LAND:
        p[0] = float(_uint(item.param1, 16))
        p[3] = -1.0 if item.param4 < 0 else 1.0
    elif cmd == CMD_DO_CHANGE_SPEED:
        p[0] = float(_uint(item.param1, 8))
        p[1] = f32(item.param2)
        p[2] = f32(item.param3)
    if cmd not in ARDUPILOT_LOCATION_COMMANDS:
        return replace(item, frame=0, current=0, autocontinue=1, param1=p[0], param2=p[1],
                       param3=p[2], param4=p[3], x=0, y=0, z=0.0)
    frame = (3 if item.frame in RELATIVE_FRAMES else 10 if item.frame in TERRAIN_FRAMES else 0)
    z_cm = int(f32(f32(item.z) * 100.0))  # float product, truncated into int32 centimetres
    return replace(item, frame=frame, current=0, autocontinue=1, param1=p[0], param2=p[1],
                   param3=p[2], param4=p[3], z=f32(f32(z_cm) * f32(0.01)))


def _ardupilot_fence(item: RawItem) -> RawItem:
    p1 = float(_uint(item.param1, 8)) if item.command in FENCE_POLYGON else (
        f32(item.param1) if item.command in FENCE_CIRCLE else 0.0)
    return replace(item, frame=0, current=0, autocontinue=0, param1=p1, param2=0.0, param3=0.0,
                   param4=0.0, z=0.0)


def _px4_yaw(deg: float) -> float:
    """param4 through ``wrap_2pi(radians(·))`` and back to degrees, in float."""
    if math.isnan(deg):
        return deg
    return f32(math.degrees(f32(math.radians(deg) % (2 * math.pi))))


def _px4_mission(item: RawItem) -> RawItem:
    cmd = item.command
    if item.frame == 2:
        return replace(item, current=0, param1=f32(item.param1), param2=f32(item.param2),
                       param3=f32(item.param3), param4=f32(item.param4), z=f32(item.z))
    p = [0.0, 0.0, 0.0, 0.0]
    if cmd == CMD_WAYPOINT:
        p = [f32(item.param1), f32(item.param2), 0.0, _px4_yaw(item.param4)]
    elif cmd == CMD_LOITER_UNLIM:
        p = [0.0, 0.0, f32(item.param3), _px4_yaw(item.param4)]
    elif cmd in (CMD_TAKEOFF, CMD_LAND):
        p = [0.0, 0.0, 0.0, _px4_yaw(item.param4)]
    elif cmd == CMD_LOITER_TO_ALT:
        p = [1.0 if item.param1 > 0 else 0.0, f32(item.param2), 0.0,
             1.0 if item.param4 > 0 else 0.0]
    frame = 6 if item.frame in RELATIVE_FRAMES else 5
    return replace(item, frame=frame, current=0, param1=p[0], param2=p[1], param3=p[2],
                   param4=p[3], z=f32(item.z))


def _px4_fence(item: RawItem) -> RawItem:
    p1 = float(int(f32(item.param1) + 0.5)) if item.command in FENCE_POLYGON else f32(item.param1)
    return replace(item, frame=5, current=0, autocontinue=0, param1=p1, param2=0.0, param3=0.0,
                   param4=0.0, z=f32(item.z))


MODELLED_COMMANDS = frozenset({CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS,
                               CMD_RETURN_TO_LAUNCH, CMD_LAND, CMD_TAKEOFF, CMD_LOITER_TO_ALT,
                               CMD_DO_CHANGE_SPEED, *FENCE_POLYGON, *FENCE_CIRCLE})
"""Commands whose every field the rules predict; for others only command and position are
compared."""


def stored_form(item: RawItem, firmware: Firmware) -> RawItem:
    """The item as ``firmware`` gives it back on download (``current`` always 0: the
    comparison ignores it, since it marks the executing command)."""
    fence = item.mission_type == 1
    if firmware == "ardupilot":
        return _ardupilot_fence(item) if fence else _ardupilot_mission(item)
    return _px4_fence(item) if fence else _px4_mission(item)


def px4_frame_ok(item: RawItem) -> bool:
    """PX4 refuses a command without a location unless its frame is MAV_FRAME_MISSION (2)."""
    if item.mission_type != 0:
        return True
    return item.frame == 2 or item.command in PX4_POSITION_COMMANDS
