"""A planned trajectory as MAVLink mission and geofence items (pure: no I/O, no MAVSDK).

Rules (docs/formulation.md, export section):

- Waypoints are the simplified trajectory (planners/simplify.py; legs keep the autopilot's
  tracking margin from the inflated zones wherever the trajectory does), placed on the Earth
  through the map origin (planners/geo.py, pymap3d ENU → WGS84), at ``altitude_m`` relative to
  home (MAV_FRAME_GLOBAL_RELATIVE_ALT = 3). Home is the launch point (ground start) or the map
  origin (airborne start), at the origin's altitude.
- Acceptance radius of waypoint i: r_i = ⌊min(R, max(½·min(ℓ_{i−1}, ℓ_i), 2·m_track))⌋, at least
  1 m, where R = v² / (g tan φ_max) is the still-air turn radius (paper eq. 24–26 with
  |φ| ≤ φ_max, eq. 47), ℓ the adjacent leg lengths and m_track the tracking margin; whole metres
  as ArduPlane stores them. The last waypoint takes the mission's arrival radius.
- Ground start: NAV_TAKEOFF, DO_CHANGE_SPEED to v, NAV_LOITER_TO_ALT on a circle tangent to the
  planned path (planners/launch.py); airborne start: DO_CHANGE_SPEED after the first waypoint.
- The target carries MAV_CMD_NAV_LOITER_UNLIM of radius ⌈R⌉ (explicit direction) when the
  trajectory ends within the arrival radius of it, centred so that the circle the autopilot
  flies (planners/autopilot_nav.py) stays inside the bounds and clear of the inflated zones; the
  path is left for it where the turn onto it stays inside the fence.
- Turns: each corner flown as a tangent arc of radius R must keep eq. (50) too; a corner that
  does not is a warning (autopilots round corners their own way: this is the check's model).
- Geofence: each no-fly zone is an exclusion circle of radius r_area + r_UAV (eq. 50); the map
  bounds (eq. 49) are an inclusion polygon.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from planners import geo
from planners.autopilot_nav import NAV_MODELS, Firmware, NavModel
from planners.launch import Climb, TakeoffModel, plan_climb
from planners.simplify import DEFAULT_TOLERANCE_M, Simplified, leg_clearance, simplify_path
from schemas.mission import Bounds, MissionRequest, NoFlyZone

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LOITER_TO_ALT = 31
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004

MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3

MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_FIXED_WING = 1

MAX_ACCEPTANCE_M = 255.0
"""ArduPlane keeps a waypoint's acceptance radius in one byte (AP_Mission, NAV_WAYPOINT)."""
RTL_LOITER_TURNS = 2.0
"""Turns flown at the target before returning to launch (``end = "rtl"``)."""
DEFAULT_CEILING_M = 120.0
"""Altitude ceiling above ground: the common regulatory limit (120 m, about 400 ft)."""
MIN_ACCEPTANCE_M = 1.0


class ExportError(ValueError):
    """A mission that cannot be exported; ``field`` names the input at fault."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.reason = message


@dataclass(frozen=True)
class RawItem:
    """One MAVLink MISSION_ITEM_INT: x, y are degrees × 1e7, z metres (frame-dependent)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def is_position(self) -> bool:
        return self.frame != MAV_FRAME_MISSION


@dataclass(frozen=True)
class ExportWaypoint:
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    acceptance_m: float


@dataclass(frozen=True)
class Loiter:
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    radius_m: float
    """Commanded radius: whole metres (ArduPlane stores it so), sign-free."""
    flown_radius_m: float
    """What the autopilot's navigation flies for that command (planners/autopilot_nav.py)."""
    clockwise: bool = True
    after_waypoint: int = -1
    """Index of the last planned waypoint flown before the circle (-1: all of them)."""
    target_pass_m: float = 0.0
    """How far the flown circle passes from the target."""
    exit_xy: tuple[float, float] | None = None
    """A point on the leg after ``after_waypoint`` where the path is left (an extra waypoint)."""
    exit_wgs84: tuple[float, float] | None = None

    @property
    def signed_radius_m(self) -> float:
        """MAVLink's loiter radius: positive clockwise, negative counter-clockwise."""
        return self.radius_m if self.clockwise else -self.radius_m


@dataclass(frozen=True)
class Takeoff:
    """NAV_TAKEOFF then NAV_LOITER_TO_ALT (planners/launch.py)."""

    launch_lat_deg: float
    launch_lon_deg: float
    takeoff_lat_deg: float
    takeoff_lon_deg: float
    altitude_m: float
    pitch_deg: float
    climb: Climb
    circle: Loiter


@dataclass(frozen=True)
class ExclusionCircle:
    zone_id: str
    lat_deg: float
    lon_deg: float
    radius_m: float


@dataclass(frozen=True)
class ExportSettings:
    tolerance_m: float = DEFAULT_TOLERANCE_M
    ceiling_m: float = DEFAULT_CEILING_M
    strict: bool = False
    """Refuse (instead of warn) on an altitude above the ceiling or a leg inside a zone."""
    loiter: bool = True
    altitude_m: float | None = None
    """Override of the request's altitude above home."""
    start: Literal["ground", "airborne"] = "ground"
    """``ground``: NAV_TAKEOFF and a climb circle before the planned path; ``airborne``: the
    mission starts at the first planned waypoint, for a vehicle already flying there."""
    takeoff_altitude_m: float = 30.0
    takeoff_pitch_deg: float = 15.0
    end: Literal["loiter", "rtl"] = "loiter"
    """``loiter``: NAV_LOITER_UNLIM at the target; ``rtl``: two turns there, then
    NAV_RETURN_TO_LAUNCH."""
    firmware: Firmware = "px4"
    """Whose navigation the circles are sized for (planners/autopilot_nav.py)."""
    takeoff_model: TakeoffModel = TakeoffModel()  # noqa: RUF009 (frozen: shared safely)
    tracking_margin_m: float | None = None
    """Clearance the legs keep from the inflated zones for the autopilot's tracking error;
    None: the firmware's figure (planners/autopilot_nav.py)."""

    def tracking_margin(self) -> float:
        if self.tracking_margin_m is not None:
            return self.tracking_margin_m
        return NAV_MODELS[self.firmware].tracking_margin_m


@dataclass(frozen=True)
class MissionExport:
    """Everything the exporters need, in WGS84."""

    mission_id: str
    home: tuple[float, float, float]
    """(lat°, lon°, alt m AMSL) of home, the map origin."""
    altitude_m: float
    cruise_speed_m_s: float
    turn_radius_m: float
    waypoints: tuple[ExportWaypoint, ...]
    """The planned waypoints; with a takeoff, those from ``first_waypoint`` on are flown."""
    loiter: Loiter | None
    takeoff: Takeoff | None
    end: Literal["loiter", "rtl"]
    fence_circles: tuple[ExclusionCircle, ...]
    fence_polygon: tuple[tuple[float, float], ...]
    simplification: Simplified
    turns: TurnCheck
    warnings: tuple[str, ...]
    notes: tuple[str, ...]
    """What the mission does beyond the plan (takeoff and climb, or an airborne start)."""
    nav: NavModel

    @property
    def first_waypoint(self) -> int:
        """Index of the first planned waypoint in the mission (after the climb circle)."""
        return 0 if self.takeoff is None else self.takeoff.climb.join_leg + 1

    @property
    def last_waypoint(self) -> int:
        """Index of the last planned waypoint in the mission (the loiter may start earlier)."""
        lo = self.loiter
        if lo is None or lo.after_waypoint < 0:
            return len(self.waypoints) - 1
        return max(lo.after_waypoint, self.first_waypoint)

    def mission_items(self, home_item: bool = False) -> list[RawItem]:
        """The mission; ``home_item`` puts home at seq 0 (ArduPilot's convention)."""
        items: list[RawItem] = []

        def add(frame: int, command: int, params: tuple[float, float, float, float],
                lat: float = 0.0, lon: float = 0.0, z: float = 0.0) -> None:
            items.append(RawItem(len(items), frame, command, 0, 1, *params,
                                 round(lat * 1e7), round(lon * 1e7), z, MISSION_TYPE_MISSION))

        if home_item:
            add(MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), *self.home)
        speed = (0.0, self.cruise_speed_m_s, -1.0, 0.0)
        to = self.takeoff
        if to is not None:
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF,
                (to.pitch_deg, 0.0, 0.0, 0.0), to.takeoff_lat_deg, to.takeoff_lon_deg,
                to.altitude_m)
            add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, speed)
            # param4 = 1: leave the circle from the tangent point, straight to the next item
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LOITER_TO_ALT,
                (0.0, to.circle.signed_radius_m, 0.0, 1.0), to.circle.lat_deg,
                to.circle.lon_deg, self.altitude_m)
        for k, wp in enumerate(self.waypoints[self.first_waypoint:self.last_waypoint + 1]):
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT,
                (0.0, wp.acceptance_m, 0.0, 0.0), wp.lat_deg, wp.lon_deg, self.altitude_m)
            if k == 0 and to is None:
                add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, speed)
        lo = self.loiter
        if lo is not None and lo.exit_wgs84 is not None:
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT,
                (0.0, self.waypoints[self.last_waypoint].acceptance_m, 0.0, 0.0),
                *lo.exit_wgs84, self.altitude_m)
        if lo is not None and self.end == "loiter":
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LOITER_UNLIM,
                (0.0, 0.0, lo.signed_radius_m, 0.0), lo.lat_deg, lo.lon_deg, self.altitude_m)
        elif lo is not None:
            add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LOITER_TURNS,
                (RTL_LOITER_TURNS, 0.0, lo.signed_radius_m, 0.0), lo.lat_deg, lo.lon_deg,
                self.altitude_m)
        if self.end == "rtl":
            add(MAV_FRAME_MISSION, MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0, 0.0))
        first = 1 if home_item else 0
        items[first] = replace(items[first], current=1)  # MAVSDK wants exactly one current item
        return items

    def fence_items(self) -> list[RawItem]:
        """Inclusion polygon of the bounds, then one exclusion circle per no-fly zone (eq. 50)."""
        items: list[RawItem] = []
        n = len(self.fence_polygon)
        for lat, lon in self.fence_polygon:
            items.append(RawItem(len(items), MAV_FRAME_GLOBAL,
                                 MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 0, float(n), 0.0,
                                 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0,
                                 MISSION_TYPE_FENCE))
        for c in self.fence_circles:
            items.append(RawItem(len(items), MAV_FRAME_GLOBAL, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                                 0, 0, c.radius_m, 0.0, 0.0, 0.0, round(c.lat_deg * 1e7),
                                 round(c.lon_deg * 1e7), 0.0, MISSION_TYPE_FENCE))
        if items:  # as MAVSDK's own QGC import does: first item current, no autocontinue
            items[0] = replace(items[0], current=1)
        return items


@dataclass(frozen=True)
class TurnCheck:
    """Corners flown as tangent arcs of radius R (or the largest that fits the legs)."""

    max_corner_cut_m: float
    """Largest distance the arc passes inside a corner: R_k·(sec(Δχ_k/2) − 1)."""
    min_clearance_m: float | None
    """Smallest dist(arc, zone centre) − (r_area + r_UAV); None without zones."""
    worst_waypoint: int | None
    worst_zone: str | None


def _arc_distance(p: NDArray[np.float64], centre: NDArray[np.float64], r: float,
                  start: NDArray[np.float64], side: float, sweep: float) -> NDArray[np.float64]:
    """Exact distances of points ``p`` to the arc of radius r about ``centre`` that starts at
    ``centre + start`` and sweeps ``sweep`` rad (counter-clockwise when ``side`` > 0)."""
    rel = p - centre
    a0 = math.atan2(start[1], start[0])
    ang = (side * (np.arctan2(rel[:, 1], rel[:, 0]) - a0)) % (2 * math.pi)
    on_arc = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - r)
    ends = [centre + r * np.array([math.cos(a0 + side * t), math.sin(a0 + side * t)])
            for t in (0.0, sweep)]
    to_end = np.minimum(*(np.hypot(*(p - e).T) for e in ends))
    return np.where(ang <= sweep, on_arc, to_end)


def turn_check(points: Sequence[tuple[float, float]], turn_radius_m: float,
               zones: Sequence[NoFlyZone], inflate_m: float) -> TurnCheck:
    """Eq. (50) on the turns: each interior waypoint flown as a tangent arc of radius R
    (eq. 24–26 at the bank limit), shrunk when the tangent length exceeds a neighbouring leg."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    centres = np.array([[z.x_m, z.y_m] for z in zones], dtype=np.float64).reshape(-1, 2)
    radii = np.array([z.radius_m + inflate_m for z in zones], dtype=np.float64)
    cut, best, where, which = 0.0, np.inf, None, None
    for k in range(1, len(pts) - 1):
        a, b, c = pts[k - 1], pts[k], pts[k + 1]
        la, lc = float(np.linalg.norm(b - a)), float(np.linalg.norm(c - b))
        if la == 0.0 or lc == 0.0:
            continue
        u, v = (b - a) / la, (c - b) / lc
        turn = math.acos(max(-1.0, min(1.0, float(u @ v))))
        if turn < 1e-9 or turn > math.pi - 1e-9:
            continue
        half = math.tan(turn / 2)
        r = min(turn_radius_m, min(la, lc) / half)
        cut = max(cut, r * (1 / math.cos(turn / 2) - 1))
        side = 1.0 if u[0] * v[1] - u[1] * v[0] > 0 else -1.0
        start = b - u * r * half
        centre = start + side * np.array([-u[1], u[0]]) * r
        if len(radii):
            d = _arc_distance(centres, centre, r, start - centre, side, turn) - radii
            j = int(np.argmin(d))
            if float(d[j]) < best:
                best, where, which = float(d[j]), k, zones[j].id
    return TurnCheck(cut, None if not len(radii) else (float(best) if where is not None
                                                       else None), where, which)


def acceptance_radii(points: Sequence[tuple[float, float]], turn_radius_m: float,
                     arrival_radius_m: float, floor_m: float = 0.0) -> list[float]:
    """r_i = max(1 m, ⌊min(R, max(½ min(adjacent legs), floor), 255 m)⌋); the last point takes
    the arrival radius (also in whole metres, rounded down). Whole metres because ArduPlane
    keeps no more (one byte per radius), so what is uploaded is what is stored and read back.
    ``floor`` (twice the tracking margin) keeps a waypoint reachable by a track that strays
    from its legs: on short legs neighbouring circles then overlap, and the autopilot
    completes them in turn."""
    legs = [math.dist(a, b) for a, b in itertools.pairwise(points)]
    out = []
    for i in range(len(points)):
        near = [legs[k] for k in (i - 1, i) if 0 <= k < len(legs)]
        half = min(0.5 * ell for ell in near) if near else turn_radius_m
        r = min(turn_radius_m, MAX_ACCEPTANCE_M, max(half, floor_m))
        out.append(max(MIN_ACCEPTANCE_M, float(math.floor(r))))
    if out:
        out[-1] = max(MIN_ACCEPTANCE_M, float(math.floor(min(arrival_radius_m,
                                                                MAX_ACCEPTANCE_M))))
    return out


def build_export(
    request: MissionRequest,
    trajectory_xy: Sequence[tuple[float, float]],
    settings: ExportSettings = ExportSettings(),
) -> MissionExport:
    """The mission and geofence of ``request`` flying the dense ``trajectory_xy`` (ENU, m)."""
    try:
        origin = geo.require_origin(request.map)
    except geo.NoOriginError as exc:
        raise ExportError("map.origin", "the map has no geodetic origin (lat, lon, alt), so the "
                          "mission cannot be placed on the Earth") from exc
    if len(trajectory_xy) < 2:
        raise ExportError("plan.horizon", f"no waypoints: the trajectory has {len(trajectory_xy)} "
                          "point(s), at least 2 are needed")
    warnings: list[str] = []
    altitude = request.altitude_m if settings.altitude_m is None else settings.altitude_m
    if altitude > settings.ceiling_m:
        msg = (f"mission altitude {altitude:g} m above home exceeds the ceiling "
               f"{settings.ceiling_m:g} m above ground")
        if settings.strict:
            raise ExportError("altitude_m", msg + " (refused with --strict)")
        warnings.append(msg)
    zones = request.map.no_fly_zones
    inflate = request.vehicle.safety_radius_m
    track = settings.tracking_margin()
    # Legs keep the tracking margin from the inflated zones wherever the trajectory does.
    simp = simplify_path(trajectory_xy, settings.tolerance_m, zones, inflate, margin_m=track)
    if simp.min_clearance_m is not None and simp.min_clearance_m < 0.0:
        msg = (f"the trajectory itself enters an inflated no-fly zone by "
               f"{-simp.min_clearance_m:.3f} m")
        if settings.strict:
            raise ExportError("plan.horizon", msg + " (refused with --strict)")
        warnings.append(msg)
    elif simp.min_clearance_m is not None and simp.min_clearance_m < track:
        warnings.append(f"the trajectory passes {simp.min_clearance_m:.1f} m from an inflated "
                        f"no-fly zone, less than the {track:g} m the autopilot's track may stray "
                        f"from its legs: plan with vehicle.safety_radius_m ≥ {inflate + track:g} "
                        "m (a bare request is planned so)")
    R = request.vehicle.turn_radius_m
    turns = turn_check(simp.points, R, zones, inflate)
    if turns.min_clearance_m is not None and turns.min_clearance_m < 0.0:
        warnings.append(f"flown as a {R:.1f} m-radius arc, the turn at waypoint "
                        f"{turns.worst_waypoint} comes {-turns.min_clearance_m:.1f} m into the "
                        f"inflated no-fly zone {turns.worst_zone!r}")
    radii = acceptance_radii(simp.points, R, request.planner.arrival_radius_m, 2.0 * track)
    waypoints = []
    for (x, y), r in zip(simp.points, radii, strict=True):
        lat, lon, _ = geo.enu_to_wgs84(x, y, origin)
        waypoints.append(ExportWaypoint(x, y, lat, lon, r))
    notes: list[str] = []
    nav = NAV_MODELS[settings.firmware]
    alt_amsl = origin.alt_m + altitude
    v = request.vehicle.airspeed_m_s
    radius_cmd = float(math.ceil(R))
    flown = nav.flown_radius_m(radius_cmd, alt_amsl, v)
    loiter = _loiter(request, simp, radius_cmd, flown, nav.margin_m, warnings) \
        if settings.loiter else None
    takeoff = None
    if settings.start == "ground":
        takeoff = _takeoff(request, simp, settings, radius_cmd, flown, nav.margin_m, origin,
                           altitude)
        c = takeoff.climb
        notes.append(
            f"takeoff on heading {c.heading_deg:g}° (counter-clockwise from East) to "
            f"{settings.takeoff_altitude_m:g} m, climb to {altitude:g} m on a {radius_cmd:g} m "
            f"circle ({flown:.1f} m flown), join the planned path {c.skipped_m:.0f} m after its "
            f"start, before waypoint {c.join_leg + 1}")
    else:
        notes.append("airborne start: the mission begins at the first planned waypoint; "
                        f"the vehicle must already fly at {altitude:g} m above home near it")
    if settings.end == "rtl":
        notes.append("end rtl: after the target the autopilot returns to launch and circles "
                        "home at its own radius (ArduPlane RTL_RADIUS or WP_LOITER_RAD, PX4 "
                        "RTL_LOITER_RAD): that circle is not checked against the fence")
    home = (origin.lat_deg, origin.lon_deg, origin.alt_m)
    if takeoff is not None:
        home = (takeoff.launch_lat_deg, takeoff.launch_lon_deg, origin.alt_m)
    circles = []
    for z in zones:
        lat, lon, _ = geo.enu_to_wgs84(z.x_m, z.y_m, origin)
        circles.append(ExclusionCircle(z.id, lat, lon, z.radius_m + inflate))
    b = request.map.bounds
    corners = [(b.x_min_m, b.y_min_m), (b.x_max_m, b.y_min_m), (b.x_max_m, b.y_max_m),
               (b.x_min_m, b.y_max_m)]
    polygon = tuple(geo.enu_to_wgs84(x, y, origin)[:2] for x, y in corners)
    return MissionExport(
        mission_id=request.mission_id,
        home=home,
        altitude_m=altitude,
        cruise_speed_m_s=request.vehicle.airspeed_m_s,
        turn_radius_m=R,
        waypoints=tuple(waypoints),
        loiter=loiter,
        takeoff=takeoff,
        end=settings.end,
        fence_circles=tuple(circles),
        fence_polygon=polygon,
        simplification=simp,
        turns=turns,
        warnings=tuple(warnings),
        notes=tuple(notes),
        nav=nav,
    )


def _takeoff(request: MissionRequest, simp: Simplified, settings: ExportSettings,
             radius_cmd: float, flown: float, margin: float, origin: geo.GeodeticOrigin,
             altitude: float) -> Takeoff:
    """NAV_TAKEOFF from the start pose and the climb circle joining the path (planners/launch.py);
    an ExportError when none fits (``--start airborne`` then says what the vehicle must do)."""
    if not 0.0 < settings.takeoff_altitude_m <= altitude:
        raise ExportError("takeoff_altitude_m", f"{settings.takeoff_altitude_m:g} m must be > 0 "
                          f"and at most the mission altitude {altitude:g} m")
    s = request.start
    climb = plan_climb(simp.points, (s.x_m, s.y_m), s.heading_deg, request.map.bounds,
                       request.map.no_fly_zones, request.vehicle.safety_radius_m, flown, margin,
                       settings.takeoff_model.climb_out_m(settings.takeoff_altitude_m),
                       radius_cmd)
    if isinstance(climb, str):
        raise ExportError("start", climb + " (a vehicle already in the air: --start airborne)")
    launch = geo.enu_to_wgs84(s.x_m, s.y_m, origin)
    to = geo.enu_to_wgs84(*climb.takeoff_xy, origin)
    centre = geo.enu_to_wgs84(*climb.centre_xy, origin)
    circle = Loiter(climb.centre_xy[0], climb.centre_xy[1], centre[0], centre[1], radius_cmd,
                    flown, climb.clockwise)
    return Takeoff(launch[0], launch[1], to[0], to[1], settings.takeoff_altitude_m,
                   float(round(settings.takeoff_pitch_deg)), climb, circle)


def _circle_clear(cx: float, cy: float, r_lo: float, r_hi: float, zones: Sequence[NoFlyZone],
                  inflate: float) -> NoFlyZone | None:
    """The first inflated zone that meets the ring r_lo ≤ |p − c| ≤ r_hi, or None."""
    for z in zones:
        d = math.hypot(z.x_m - cx, z.y_m - cy)
        rz = z.radius_m + inflate
        if not (d + rz < r_lo or d - rz > r_hi):
            return z
    return None


def _loiter(request: MissionRequest, simp: Simplified, radius: float, flown: float,
            margin: float, warnings: list[str]) -> Loiter | None:
    R_turn = request.vehicle.turn_radius_m
    """Loiter at the target, or None (with a warning) when the trajectory stops short of it or
    no centre near it keeps the flown circle inside the bounds and clear of the zones.

    The ring the aircraft may occupy is [min(radius, flown) − margin, flown + margin]: it
    captures the commanded circle from either side and settles on the flown radius."""
    t = request.target
    end = simp.points[-1]
    gap = math.hypot(end[0] - t.x_m, end[1] - t.y_m)
    if gap > request.planner.arrival_radius_m:
        warnings.append(f"the trajectory ends {gap:.1f} m from the target (arrival radius "
                        f"{request.planner.arrival_radius_m:g} m): no loiter item at the target")
        return None
    b = request.map.bounds
    outer = flown + margin
    inner = max(0.0, min(radius, flown) - margin)
    if b.x_max_m - b.x_min_m < 2 * outer or b.y_max_m - b.y_min_m < 2 * outer:
        warnings.append(f"the loiter circle (flown radius {flown:.1f} m + {margin:g} m) does not "
                        "fit inside the map bounds, i.e. the inclusion fence: no loiter item")
        return None
    zones = request.map.no_fly_zones
    inflate = request.vehicle.safety_radius_m
    centres = np.array([[z.x_m, z.y_m] for z in zones], dtype=np.float64).reshape(-1, 2)
    radii = np.array([z.radius_m + inflate for z in zones], dtype=np.float64)
    # The feasible centre (10 m grid, out to 300 m) whose flown circle passes nearest the
    # target; ties go to the centre nearest the target.
    best: tuple[float, float, float, float] | None = None
    for dx in range(-300, 301, 10):
        for dy in range(-300, 301, 10):
            cx, cy = t.x_m + dx, t.y_m + dy
            if not (b.x_min_m + outer <= cx <= b.x_max_m - outer
                    and b.y_min_m + outer <= cy <= b.y_max_m - outer):
                continue
            d = math.hypot(dx, dy)
            key = (abs(d - flown), d)
            if best is not None and key >= best[:2]:
                continue
            if _circle_clear(cx, cy, inner, outer, zones, inflate) is not None:
                continue
            best = (key[0], key[1], cx, cy)
    if best is None:
        warnings.append(f"no loiter centre within 300 m of the target keeps the flown circle "
                        f"({flown:.1f} m) inside the bounds and clear of the inflated zones: "
                        "no loiter item")
        return None
    passing, moved, cx, cy = best
    last, exit_xy = _exit_point(simp.points, (cx, cy), outer, b, R_turn + margin)
    leave = exit_xy if exit_xy is not None else simp.points[last]
    clear = leg_clearance(np.array(leave), np.array([cx, cy]), centres, radii)
    if len(clear) and float(np.min(clear)) < 0.0:
        warnings.append(f"the leg from the planned path to the loiter centre crosses inflated "
                        f"zone {zones[int(np.argmin(clear))].id!r}: no loiter item")
        return None
    if moved > 0.05:
        warnings.append(f"the loiter centre is {moved:.1f} m from the target so that the circle "
                        f"the autopilot flies (radius {flown:.1f} m for {radius:g} m commanded, "
                        f"+ {margin:g} m) stays inside the map bounds and clear of the inflated "
                        f"zones; it passes {passing:.1f} m from the target")
    if last < len(simp.points) - 1:
        left = sum(math.dist(a, c) for a, c in itertools.pairwise([leave,
                                                                   *simp.points[last + 1:]]))
        warnings.append(f"the mission leaves the planned path for the loiter circle after "
                        f"waypoint {last}"
                        + ("" if exit_xy is None else f" at ({leave[0]:.0f}, {leave[1]:.0f}) m")
                        + ": the last "
                        f"{left:.0f} m of the planned path end within {R_turn + margin:.0f} m "
                        "(turn radius + margin) of the map bounds or inside the circle, where "
                        "the turn onto the circle would leave the fence")
    if passing > request.planner.arrival_radius_m:
        warnings.append(f"the loiter circle passes {passing:.1f} m from the target, more than "
                        f"the arrival radius {request.planner.arrival_radius_m:g} m")
    origin = geo.require_origin(request.map)
    lat, lon, _ = geo.enu_to_wgs84(cx, cy, origin)
    exit_wgs = None if exit_xy is None else geo.enu_to_wgs84(*exit_xy, origin)[:2]
    return Loiter(cx, cy, lat, lon, radius, flown, True, last, passing, exit_xy, exit_wgs)


def _exit_point(points: Sequence[tuple[float, float]], centre: tuple[float, float],
                outer: float, b: Bounds, edge: float) -> tuple[int, tuple[float, float] | None]:
    """Where the aircraft leaves the planned path for the loiter circle: the last point of the
    path (5 m steps back from its end) outside the loiter disc and at least ``edge`` (turn
    radius + margin) inside the bounds, so that the turn onto the circle stays in the fence.

    Returns (k, p): the path is flown to waypoint k, then to p (None: p is waypoint k itself,
    or the whole path is flown)."""

    def ok(x: float, y: float) -> bool:
        inside = min(x - b.x_min_m, b.x_max_m - x, y - b.y_min_m, b.y_max_m - y)
        return math.dist((x, y), centre) > outer and inside >= edge

    n = len(points)
    if ok(*points[-1]):
        return n - 1, None
    for k in range(n - 2, -1, -1):
        a, c = np.asarray(points[k]), np.asarray(points[k + 1])
        length = float(np.linalg.norm(c - a))
        for s in np.arange(length, 0.0, -5.0):
            p = a + (c - a) * (s / length)
            if ok(float(p[0]), float(p[1])):
                return k, (float(p[0]), float(p[1]))
        if ok(*points[k]):
            return k, None
    return 0, None
