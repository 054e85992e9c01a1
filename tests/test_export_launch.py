"""Ground start (NAV_TAKEOFF, climb circle tangent to the plan), airborne start, RTL end, and
the radius the autopilot flies (planners/launch.py, planners/autopilot_nav.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_export_support import default_zones, request, s_curve

from planners.autopilot_nav import ARDUPLANE, PX4, density_ratio, eas2tas
from planners.mission_items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_MISSION,
    ExportError,
    ExportSettings,
    MissionExport,
    build_export,
)
from schemas import Bounds, NoFlyZone


@pytest.fixture(scope="module")
def path() -> np.ndarray:
    return s_curve()


def check_climb(ex: MissionExport) -> None:
    """Every geometric promise of the climb circle."""
    to = ex.takeoff
    assert to is not None
    c = to.climb
    req_b = ex_bounds[ex.mission_id]
    cx, cy = c.centre_xy
    qx, qy = c.join_xy
    assert math.hypot(qx - cx, qy - cy) == pytest.approx(c.flown_radius_m)
    a = np.array([ex.waypoints[c.join_leg].x_m, ex.waypoints[c.join_leg].y_m])
    b = np.array([ex.waypoints[c.join_leg + 1].x_m, ex.waypoints[c.join_leg + 1].y_m])
    u = (b - a) / np.linalg.norm(b - a)
    radial = np.array([cx - qx, cy - qy])
    assert float(radial @ u) == pytest.approx(0.0, abs=1e-6)  # tangent at Q
    cross = u[0] * radial[1] - u[1] * radial[0]
    assert (cross < 0) == c.clockwise  # clockwise: the centre is on the right of the leg
    disc = c.flown_radius_m + ex.nav.margin_m
    assert req_b.contains(cx, cy, margin_m=disc - 1e-9)


ex_bounds: dict[str, Bounds] = {}


def ring_clear(ex: MissionExport, zones: list[NoFlyZone]) -> None:
    """No inflated zone meets the ring the aircraft flies while it climbs."""
    assert ex.takeoff is not None
    c, m = ex.takeoff.climb, ex.nav.margin_m
    inner = min(ex.takeoff.circle.radius_m, c.flown_radius_m) - m
    for z in zones:
        d = math.hypot(z.x_m - c.centre_xy[0], z.y_m - c.centre_xy[1])
        rz = z.radius_m + 5.0
        assert d + rz < inner or d - rz > c.flown_radius_m + m


def test_ground_start_items(path: np.ndarray) -> None:
    req = request(default_zones(path), altitude_m=100.0)
    ex_bounds[req.mission_id] = req.map.bounds
    ex = build_export(req, [tuple(p) for p in path], ExportSettings(firmware="ardupilot"))
    items = ex.mission_items(home_item=True)
    assert [i.command for i in items[:5]] == [
        MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_NAV_LOITER_TO_ALT, MAV_CMD_NAV_WAYPOINT]
    takeoff, speed, climb, first = items[1:5]
    assert takeoff.current == 1 and (takeoff.param1, takeoff.z) == (15.0, 30.0)
    assert speed.frame == MAV_FRAME_MISSION and speed.param2 == pytest.approx(23.15)
    assert ex.takeoff is not None
    assert abs(climb.param2) == 95.0 and (climb.param2 < 0) == (not ex.takeoff.climb.clockwise)
    assert climb.param4 == 1.0 and climb.z == 100.0  # leave at the tangent point, at altitude
    join = ex.waypoints[ex.takeoff.climb.join_leg + 1]
    assert (first.lat_deg, first.lon_deg) == pytest.approx((join.lat_deg, join.lon_deg),
                                                           abs=1e-7)
    assert items[-1].command == MAV_CMD_NAV_LOITER_UNLIM
    check_climb(ex)
    ring_clear(ex, req.map.no_fly_zones)


def test_airborne_start_and_rtl_end(path: np.ndarray) -> None:
    req = request(altitude_m=100.0)
    ex = build_export(req, [tuple(p) for p in path],
                      ExportSettings(start="airborne", end="rtl"))
    items = ex.mission_items()
    assert ex.takeoff is None and items[0].command == MAV_CMD_NAV_WAYPOINT
    assert items[0].current == 1 and items[1].command == MAV_CMD_DO_CHANGE_SPEED
    assert [i.command for i in items[-2:]] == [MAV_CMD_NAV_LOITER_TURNS,
                                               MAV_CMD_NAV_RETURN_TO_LAUNCH]
    assert items[-2].param1 == 2.0 and items[-2].param3 == 95.0
    assert items[-1].frame == MAV_FRAME_MISSION  # PX4 takes RTL in frame 2 only
    assert any(n.startswith("airborne start") for n in ex.notes)
    assert any(n.startswith("end rtl") for n in ex.notes)


def test_no_room_for_the_climb_is_refused_with_the_way_out() -> None:
    from schemas import MissionMap

    req = request(altitude_m=100.0)
    small = req.model_copy(update={"map": MissionMap(
        bounds=Bounds(x_min_m=0.0, x_max_m=180.0, y_min_m=-700.0, y_max_m=-520.0),
        origin=req.map.origin)})
    small = small.model_copy(update={"target": small.target.model_copy(
        update={"x_m": 150.0, "y_m": -550.0})})
    line = [(30.0 + k, -670.0 + k) for k in range(0, 121, 2)]
    with pytest.raises(ExportError) as err:
        build_export(small, line)
    assert err.value.field == "start" and "--start airborne" in str(err.value)
    assert build_export(small, line, ExportSettings(start="airborne", loiter=False)).takeoff \
        is None


def test_takeoff_altitude_above_the_mission_is_refused(path: np.ndarray) -> None:
    with pytest.raises(ExportError, match=r"^takeoff_altitude_m: 150 m"):
        build_export(request(altitude_m=100.0), [tuple(p) for p in path],
                     ExportSettings(takeoff_altitude_m=150.0))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(0, 12), heading=st.floats(0.0, 90.0),
       firmware=st.sampled_from(["ardupilot", "px4"]), altitude=st.floats(40.0, 400.0))
def test_climb_circle_is_always_safe_or_refused(path: np.ndarray, seed: int, n: int,
                                                 heading: float, firmware: str,
                                                 altitude: float) -> None:
    rng = np.random.default_rng(seed)
    zones = [NoFlyZone(id=f"z{k}", x_m=float(rng.uniform(0, 1000)),
                       y_m=float(rng.uniform(-700, 300)), radius_m=float(rng.uniform(5, 30)))
             for k in range(n)]
    zones = [z for z in zones if float(np.min(np.hypot(path[:, 0] - z.x_m, path[:, 1] - z.y_m)))
             > z.radius_m + 10.0]
    req = request(zones, altitude_m=altitude)
    req = req.model_copy(update={"start": req.start.model_copy(update={"heading_deg": heading})})
    ex_bounds[req.mission_id] = req.map.bounds
    try:
        ex = build_export(req, [tuple(p) for p in path],
                          ExportSettings(firmware=firmware, ceiling_m=500.0))  # type: ignore[arg-type]
    except ExportError as exc:
        assert exc.field == "start"
        return
    check_climb(ex)
    assert ex.takeoff is not None
    ring_clear(ex, zones)
    lo = ex.loiter
    if lo is not None:  # the target loiter holds for the flown radius too
        assert req.map.bounds.contains(lo.x_m, lo.y_m,
                                       margin_m=lo.flown_radius_m + ex.nav.margin_m - 1e-9)


def test_flown_radius_model() -> None:
    assert density_ratio(0.0) == 1.0 and eas2tas(0.0) == 1.0
    assert eas2tas(1043.84) == pytest.approx(1.052, abs=1e-3)  # ISA at the default mission
    # ArduPlane's L1 scales the command by (TAS/EAS)²; PX4 does not
    assert ARDUPLANE.tracked_radius_m(95.0, 1043.84, 23.15) == pytest.approx(
        95.0 * eas2tas(1043.84) ** 2)
    assert ARDUPLANE.flown_radius_m(95.0, 2000.0, 23.15) > \
        ARDUPLANE.flown_radius_m(95.0, 0.0, 23.15)
    assert PX4.tracked_radius_m(95.0, 1043.84, 23.15) == 95.0
    # below the bank-limited turn radius, the bank limit wins
    assert PX4.tracked_radius_m(10.0, 0.0, 23.15) == pytest.approx(
        23.15**2 / (9.80665 * math.tan(math.radians(50.0))))
