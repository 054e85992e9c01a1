"""planners/mission_items.py: ENU → WGS84 items, altitude, acceptance rule, geofence, loiter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_export_support import ORIGIN, TARGET, default_zones, request, s_curve

from planners import geo
from planners.mission_items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    ExportError,
    ExportSettings,
    acceptance_radii,
    build_export,
)

AIRBORNE = ExportSettings(start="airborne")
"""The planned waypoints from the first one on, as the tests of the mapping need them."""


@pytest.fixture(scope="module")
def path() -> np.ndarray:
    return s_curve()


def test_waypoints_land_where_the_trajectory_is(path: np.ndarray) -> None:
    req = request(default_zones(path))
    ex = build_export(req, [tuple(p) for p in path], AIRBORNE)
    assert len(ex.waypoints) == ex.simplification.count
    flown = [i for i in ex.mission_items() if i.command == MAV_CMD_NAV_WAYPOINT]
    if ex.loiter is not None and ex.loiter.exit_xy is not None:
        flown = flown[:-1]  # the point where the path is left for the loiter circle
    for wp, item in zip(ex.waypoints[ex.first_waypoint:ex.last_waypoint + 1], flown,
                        strict=True):
        e, n, _ = geo.wgs84_to_enu(item.lat_deg, item.lon_deg, ORIGIN)
        # the 1e-7° integer encoding is ~1.1 cm of latitude
        assert math.hypot(e - wp.x_m, n - wp.y_m) < 0.02
        assert item.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT
        assert item.z == req.altitude_m == 243.84


def test_mission_item_sequence_px4_and_ardupilot(path: np.ndarray) -> None:
    req = request(default_zones(path))
    ex = build_export(req, [tuple(p) for p in path], AIRBORNE)
    px4 = ex.mission_items(home_item=False)
    ap = ex.mission_items(home_item=True)
    assert [i.seq for i in px4] == list(range(len(px4)))
    assert [i.seq for i in ap] == list(range(len(ap)))
    assert len(ap) == len(px4) + 1
    assert sum(i.current for i in px4) == 1 and px4[0].current == 1
    assert sum(i.current for i in ap) == 1 and ap[1].current == 1
    home = ap[0]
    assert (home.frame, home.command) == (MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT)
    assert (home.lat_deg, home.lon_deg, home.z) == pytest.approx((39.7508, 30.4819, 800.0))
    # the first real waypoint survives behind the home item
    assert (ap[1].x, ap[1].y) == (px4[0].x, px4[0].y)
    assert px4[1].command == MAV_CMD_DO_CHANGE_SPEED
    assert px4[1].param2 == pytest.approx(req.vehicle.airspeed_m_s)
    loiter = px4[-1]
    assert loiter.command == MAV_CMD_NAV_LOITER_UNLIM
    assert ex.loiter is not None
    lat, lon, _ = geo.enu_to_wgs84(ex.loiter.x_m, ex.loiter.y_m, ORIGIN)
    assert (loiter.x, loiter.y) == (round(lat * 1e7), round(lon * 1e7))
    # explicit radius and direction: + is clockwise
    assert loiter.param3 == math.ceil(req.vehicle.turn_radius_m) == 95
    # the flown circle passes within the arrival radius of the target
    tx, ty = TARGET
    d = math.hypot(ex.loiter.x_m - tx, ex.loiter.y_m - ty)
    assert abs(d - ex.loiter.flown_radius_m) == pytest.approx(ex.loiter.target_pass_m)


def test_acceptance_radius_rule() -> None:
    pts = [(0.0, 0.0), (300.0, 0.0), (340.0, 0.0), (340.0, 500.0)]
    r = acceptance_radii(pts, turn_radius_m=94.6, arrival_radius_m=15.0)
    assert r == [94.0, 20.0, 20.0, 15.0]  # whole metres, rounded down: ArduPlane keeps bytes
    assert acceptance_radii([(0.0, 0.0), (0.5, 0.0), (0.5, 9.0)], 94.6, 15.0)[0] == 1.0
    assert acceptance_radii([(0.0, 0.0), (900.0, 0.0)], 400.0, 15.7) == [255.0, 15.0]
    # with a floor (twice the tracking margin), short legs still get reachable circles
    assert acceptance_radii(pts, 94.6, 15.0, floor_m=30.0) == [94.0, 30.0, 30.0, 15.0]
    assert acceptance_radii(pts, 25.0, 15.0, floor_m=30.0)[1] == 25.0  # never above R


def test_geofence_is_inflated_zones_and_bounds(path: np.ndarray) -> None:
    zones = default_zones(path)
    req = request(zones)
    ex = build_export(req, [tuple(p) for p in path])
    fence = ex.fence_items()
    poly = [i for i in fence if i.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    circles = [i for i in fence if i.command == MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert len(poly) == 4 and all(i.param1 == 4 for i in poly)
    assert len(circles) == len(zones)
    for item, z in zip(circles, zones, strict=True):
        assert item.param1 == pytest.approx(z.radius_m + req.vehicle.safety_radius_m)
        e, n, _ = geo.wgs84_to_enu(item.lat_deg, item.lon_deg, ORIGIN)
        assert math.hypot(e - z.x_m, n - z.y_m) < 0.02
    assert all(i.mission_type == 1 for i in fence) and sum(i.current for i in fence) == 1


def test_altitude_ceiling_warns_or_refuses(path: np.ndarray) -> None:
    xy = [tuple(p) for p in path]
    ex = build_export(request(), xy)
    assert any("exceeds the ceiling 120 m" in w for w in ex.warnings)
    with pytest.raises(ExportError) as err:
        build_export(request(), xy, ExportSettings(strict=True))
    assert err.value.field == "altitude_m" and "--strict" in str(err.value)
    low = build_export(request(altitude_m=100.0), xy, ExportSettings(strict=True))
    assert low.altitude_m == 100.0 and not any("ceiling" in w for w in low.warnings)
    over = build_export(request(), xy, ExportSettings(altitude_m=90.0, ceiling_m=80.0))
    assert over.altitude_m == 90.0 and "ceiling 80 m" in over.warnings[0]


def test_no_origin_and_no_waypoints_are_clear_errors(path: np.ndarray) -> None:
    with pytest.raises(ExportError, match=r"^map\.origin: the map has no geodetic origin"):
        build_export(request(origin=None), [tuple(p) for p in path])
    with pytest.raises(ExportError, match=r"^plan\.horizon: no waypoints"):
        build_export(request(altitude_m=100.0), [(30.0, -670.0)])


def test_short_trajectory_gets_no_loiter_and_says_why(path: np.ndarray) -> None:
    ex = build_export(request(altitude_m=100.0), [tuple(p) for p in path[:300]], AIRBORNE)
    assert ex.loiter is None
    assert any("from the target" in w for w in ex.warnings)
    assert all(i.command != MAV_CMD_NAV_LOITER_UNLIM for i in ex.mission_items())
    no = build_export(request(altitude_m=100.0), [tuple(p) for p in path],
                      ExportSettings(loiter=False, start="airborne"))
    assert no.loiter is None and all("airborne start" in w for w in no.warnings)


def test_trajectory_through_a_zone_warns_or_refuses() -> None:
    from schemas import NoFlyZone

    straight = [(30.0 + k * 9.4, -670.0 + k * 9.4) for k in range(101)]
    zone = NoFlyZone(id="zx", x_m=500.0, y_m=-195.0, radius_m=10.0)
    ex = build_export(request([zone], altitude_m=100.0), straight)
    assert any("enters an inflated no-fly zone" in w for w in ex.warnings)
    with pytest.raises(ExportError, match="enters an inflated no-fly zone"):
        build_export(request([zone], altitude_m=100.0), straight, ExportSettings(strict=True))


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-70, 70), lon=st.floats(-179, 179), alt=st.floats(0, 3000),
       x=st.floats(-900, 900), y=st.floats(-900, 900))
def test_wgs84_round_trip_anywhere(lat: float, lon: float, alt: float, x: float,
                                   y: float) -> None:
    from schemas import GeodeticOrigin

    origin = GeodeticOrigin(lat_deg=lat, lon_deg=lon, alt_m=alt)
    req = request(origin=origin, altitude_m=50.0)
    ex = build_export(req, [(0.0, 0.0), (x, y)], ExportSettings(loiter=False, start="airborne"))
    for wp, item in zip(ex.waypoints[ex.first_waypoint:ex.last_waypoint + 1],
                        [i for i in ex.mission_items() if i.command == 16],
                        strict=True):
        e, n, _ = geo.wgs84_to_enu(item.lat_deg, item.lon_deg, origin)
        assert math.hypot(e - wp.x_m, n - wp.y_m) < 0.03


def test_loiter_near_the_map_edge_holds_the_flown_radius() -> None:
    from planners.autopilot_nav import ARDUPLANE
    from planners.scenarios import default_mission

    req = default_mission()  # the target lies less than a turn radius inside the bounds
    b, t = req.map.bounds, req.target
    assert t.x_m > b.x_max_m - 95.0 and t.y_m > b.y_max_m - 95.0
    straight = [(req.start.x_m + k / 100 * (t.x_m - req.start.x_m),
                 req.start.y_m + k / 100 * (t.y_m - req.start.y_m)) for k in range(101)]
    ex = build_export(req, straight, ExportSettings(ceiling_m=300.0, firmware="ardupilot",
                                                    start="airborne"))
    lo = ex.loiter
    assert lo is not None and lo.radius_m == 95.0
    alt = req.map.origin.alt_m + req.altitude_m  # type: ignore[union-attr]
    assert lo.flown_radius_m == pytest.approx(ARDUPLANE.flown_radius_m(95.0, alt, 23.15))
    assert lo.flown_radius_m > 110.0  # 95 m × (TAS/EAS)² × (1 + overshoot) at 1,044 m AMSL
    # the circle actually flown, plus the margin, stays inside the fence (the bounds)
    assert b.contains(lo.x_m, lo.y_m, margin_m=lo.flown_radius_m + ARDUPLANE.margin_m - 1e-9)
    # and clear of every inflated zone
    for z in req.map.no_fly_zones:
        d = math.hypot(z.x_m - lo.x_m, z.y_m - lo.y_m)
        rz = z.radius_m + req.vehicle.safety_radius_m
        assert d + rz < lo.radius_m - ARDUPLANE.margin_m or \
            d - rz > lo.flown_radius_m + ARDUPLANE.margin_m
    assert any("loiter centre is" in w and "stays inside the map bounds" in w
               for w in ex.warnings)
    # the waypoints near the corner are left out: the turn onto the circle would leave the fence
    wp = ex.waypoints[ex.last_waypoint]
    x, y = lo.exit_xy if lo.exit_xy is not None else (wp.x_m, wp.y_m)
    edge = min(x - b.x_min_m, b.x_max_m - x, y - b.y_min_m, b.y_max_m - y)
    assert edge >= req.vehicle.turn_radius_m + ARDUPLANE.margin_m


def test_turn_check_models_corners_as_arcs() -> None:
    from planners.mission_items import turn_check
    from schemas import NoFlyZone

    corner = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)]
    free = turn_check(corner, 10.0, [], 0.0)
    assert free.max_corner_cut_m == pytest.approx(10.0 * (math.sqrt(2) - 1))
    assert free.min_clearance_m is None
    # 4 m from both legs, radius 3.5: the polyline clears it, the 10 m arc does not
    zone = NoFlyZone(id="inner", x_m=96.0, y_m=4.0, radius_m=3.5)
    hit = turn_check(corner, 10.0, [zone], 0.0)
    assert hit.min_clearance_m == pytest.approx(10.0 - math.hypot(6.0, 6.0) - 3.5, abs=1e-9)
    assert (hit.worst_waypoint, hit.worst_zone) == (1, "inner")
    # legs too short for R: the arc shrinks to fit, the cut with it
    short = turn_check([(0.0, 0.0), (5.0, 0.0), (5.0, 5.0)], 94.6, [], 0.0)
    assert short.max_corner_cut_m == pytest.approx(5.0 * (math.sqrt(2) - 1))
    R = request().vehicle.turn_radius_m  # 94.65 m: the arc's midpoint is 27.7 m off the legs
    off = R - R / math.sqrt(2)
    zone = NoFlyZone(id="inner", x_m=500.0 - off, y_m=-600.0 + off, radius_m=10.0)
    ex = build_export(request([zone], altitude_m=100.0),
                      [(30.0, -600.0), (500.0, -600.0), (500.0, -100.0)],
                      ExportSettings(loiter=False, start="airborne"))
    assert ex.simplification.min_clearance_m == pytest.approx(off - 15.0)  # legs clear it
    assert ex.turns.min_clearance_m == pytest.approx(-15.0, abs=1e-6)
    assert any("the turn at waypoint 1 comes 15.0 m into" in w and "'inner'" in w
               for w in ex.warnings)


@settings(max_examples=60, deadline=None)
@given(r=st.floats(1, 200), a0=st.floats(-math.pi, math.pi), sweep=st.floats(0.01, 3.1),
       side=st.sampled_from([-1.0, 1.0]), px=st.floats(-400, 400), py=st.floats(-400, 400))
def test_arc_distance_matches_dense_sampling(r: float, a0: float, sweep: float, side: float,
                                             px: float, py: float) -> None:
    from planners.mission_items import _arc_distance

    centre = np.array([3.0, -7.0])
    start = r * np.array([math.cos(a0), math.sin(a0)])
    exact = float(_arc_distance(np.array([[px, py]]), centre, r, start, side, sweep)[0])
    t = np.linspace(0.0, sweep, 20_001)
    arc = centre + r * np.column_stack([np.cos(a0 + side * t), np.sin(a0 + side * t)])
    sampled = float(np.min(np.hypot(arc[:, 0] - px, arc[:, 1] - py)))
    chord = r * sweep / 20_000
    assert exact <= sampled + 1e-9
    assert exact >= sampled - chord - 1e-9
