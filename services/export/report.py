"""The result of an export: what was written or uploaded, and the item-by-item read-back check."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, Field

from planners.mission_items import RawItem
from services.export.storage import MODELLED_COMMANDS, Firmware, stored_form

VALUE_TOLERANCE = 1e-6
"""Relative tolerance on params and altitude after the storage rules (32-bit floats)."""
COMMAND_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS",
                 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF",
                 31: "NAV_LOITER_TO_ALT", 178: "DO_CHANGE_SPEED",
                 5001: "NAV_FENCE_POLYGON_VERTEX_INCLUSION", 5004: "NAV_FENCE_CIRCLE_EXCLUSION"}


class Mismatch(BaseModel):
    """One field of one item that did not come back as uploaded."""

    kind: Literal["mission", "geofence"]
    seq: int | None
    field: str
    uploaded: Any
    downloaded: Any
    expected: Any = None
    """What the firmware's storage rules say should have come back (services/export/storage)."""


class UploadReport(BaseModel):
    """What happened on the autopilot. ``mission_uploaded``/``fence_uploaded`` are true only for
    a transfer the autopilot acknowledged; ``verified`` only when both read back equal."""

    url: str
    autopilot: str | None = None
    home_convention: Literal["px4", "ardupilot"] | None = None
    mission_items: int = 0
    fence_items: int = 0
    fence_uploaded: bool = False
    mission_uploaded: bool = False
    verified: bool = False
    mismatches: list[Mismatch] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    mavsdk_warnings: list[str] = Field(default_factory=list)
    connect_s: float | None = None
    fence_upload_s: float | None = None
    mission_upload_s: float | None = None
    download_s: float | None = None
    error: str | None = None


class TakeoffSummary(BaseModel):
    """The ground start: NAV_TAKEOFF, then the climb circle that joins the planned path."""

    launch_lat_deg: float
    launch_lon_deg: float
    heading_deg: float
    """Launch heading the climb-out was checked for, ° counter-clockwise from East."""
    altitude_m: float
    pitch_deg: float
    climb_centre_xy_m: tuple[float, float]
    climb_radius_m: float
    climb_flown_radius_m: float
    climb_clockwise: bool
    join_xy_m: tuple[float, float]
    join_waypoint: int
    """The first planned waypoint flown after the circle."""
    skipped_m: float
    """Planned path before the join point, not flown."""


class ExportSummary(BaseModel):
    """``skytether export --json`` and the exporter service's answer."""

    mission_id: str
    source: str
    trajectory_points: int
    waypoints: int
    tolerance_m: float
    max_deviation_m: float
    min_clearance_m: float | None
    max_corner_cut_m: float
    turn_min_clearance_m: float | None
    altitude_m: float
    ceiling_m: float
    cruise_speed_m_s: float
    turn_radius_m: float
    loiter_radius_m: float | None
    loiter_flown_radius_m: float | None = None
    loiter_clockwise: bool | None = None
    loiter_target_pass_m: float | None = None
    start: Literal["ground", "airborne"] = "ground"
    end: Literal["loiter", "rtl"] = "loiter"
    nav_firmware: Literal["px4", "ardupilot"] = "px4"
    """Whose navigation the circles were sized for."""
    takeoff: TakeoffSummary | None = None
    first_waypoint: int = 0
    last_waypoint: int = 0
    tracking_margin_m: float = 0.0
    """Clearance the legs were asked to keep from the inflated zones (autopilot tracking)."""
    mission_waypoints: int = 0
    """NAV_WAYPOINT items in the mission (the planned ones flown, plus a point where the path
    is left for the loiter)."""
    geofence_circles: int
    warnings: list[str] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    """What the mission adds to the plan: takeoff and climb, or an airborne start; the end."""
    qgc: str | None = None
    wpl: str | None = None
    plot: str | None = None
    mavsdk: UploadReport | None = None


def describe(item: RawItem) -> str:
    name = COMMAND_NAMES.get(item.command, f"command {item.command}")
    if item.is_position and (item.x or item.y):
        return f"{name} at {item.lat_deg:.7f}°, {item.lon_deg:.7f}°"
    return name


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= VALUE_TOLERANCE * max(1.0, abs(a))


FIELDS = ("frame", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z")
FIELD_NAMES = {"x": "lat_deg", "y": "lon_deg", "z": "altitude_m"}


def compare(uploaded: list[RawItem], downloaded: list[RawItem], *,
            firmware: Firmware = "px4", kind: Literal["mission", "geofence"] = "mission",
            skip_home: bool = False, notes: list[str] | None = None) -> list[Mismatch]:
    """Item-by-item check of a download against what ``firmware`` stores of each uploaded item
    (:func:`services.export.storage.stored_form`): count, command, frame, autocontinue, the four
    params, lat/lon exactly (1e-7° integers) and the altitude, all within 32-bit float
    precision. ``current`` marks the executing command and is not compared. ``skip_home``
    skips mission seq 0, ArduPilot's home. Where the firmware keeps less than was uploaded (a
    radius as whole metres), ``notes`` say so once per item."""
    notes = notes if notes is not None else []
    out: list[Mismatch] = []
    if len(uploaded) != len(downloaded):
        out.append(Mismatch(kind=kind, seq=None, field="count", uploaded=len(uploaded),
                            downloaded=len(downloaded)))
    for u, d in zip(uploaded, downloaded, strict=False):
        if skip_home and u.seq == 0:
            if (u.x, u.y) != (d.x, d.y):
                notes.append(f"{kind} seq 0 is the vehicle's home: uploaded "
                             f"{u.lat_deg:.7f}°, {u.lon_deg:.7f}°, read back "
                             f"{d.lat_deg:.7f}°, {d.lon_deg:.7f}°, {d.z:g} m")
            continue

        def bad(field: str, a: Any, b: Any, seq: int = u.seq, e: Any = None) -> None:
            out.append(Mismatch(kind=kind, seq=seq, field=FIELD_NAMES.get(field, field),
                                uploaded=a, downloaded=b, expected=e))

        if u.command != d.command:
            bad("command", u.command, d.command)
            continue
        expect = stored_form(u, firmware)
        fields = FIELDS if u.command in MODELLED_COMMANDS else ("x", "y")
        for f in fields:
            a, b, up = getattr(expect, f), getattr(d, f), getattr(u, f)
            if f in ("x", "y"):
                if a != b:
                    bad(f, up / 1e7, b / 1e7, e=a / 1e7)
            elif f in ("frame", "autocontinue"):
                if a != b:
                    bad(f, up, b, e=a)
            elif not _close(a, b):
                bad(f, up, b, e=a)
        lossy = [f"{f} {getattr(u, f):g} as {getattr(expect, f):g}"
                 for f in ("param1", "param2", "param3", "param4", "z")
                 if f in fields and not _close(getattr(u, f), getattr(expect, f))]
        if lossy:
            notes.append(f"{kind} seq {u.seq}: {firmware} stores " + ", ".join(lossy))
    return out
