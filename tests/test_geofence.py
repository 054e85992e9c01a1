"""The vehicle's geofence (planners/geofence.py): a viability guard for no-fly zones (eq. 50)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.escape import lateral_params
from planners.geofence import Geofence
from planners.scenarios import default_mission
from schemas import MissionRequest
from simulator.lateral import G, LateralState, rk4_step

TICK_S = 0.05
ZONE = (300.0, -200.0)


def one_zone_mission(radius_m: float, wind_m_s: float = 0.0, towards_deg: float = 0.0
                     ) -> MissionRequest:
    doc = default_mission().model_dump()
    doc["map"]["no_fly_zones"] = [{"id": "z", "x_m": ZONE[0], "y_m": ZONE[1],
                                   "radius_m": radius_m}]
    doc["wind"] = {"speed_m_s": wind_m_s, "towards_deg": towards_deg}
    return MissionRequest.model_validate(doc)


def fly(req: MissionRequest, s: LateralState, cmd: float, seconds: float, guarded: bool
        ) -> tuple[float, int]:
    """(least clearance to the inflated zone, ticks overridden) flying ``cmd`` for ``seconds``."""
    fence = Geofence(req)
    p = lateral_params(req)
    wx, wy = req.wind.components_m_s
    z = req.map.no_fly_zones[0]
    r = z.radius_m + req.vehicle.safety_radius_m
    least, overridden = math.inf, 0
    for _ in range(round(seconds / TICK_S)):
        c = cmd
        if guarded:
            c, o = fence.command(s, cmd, TICK_S)
            overridden += o
        s = rk4_step(s, c, TICK_S, p, wx, wy)
        least = min(least, math.hypot(s.x_m - z.x_m, s.y_m - z.y_m) - r)
    return least, overridden


def approach(req: MissionRequest, gap_m: float, bearing: float, off: float, phi: float
             ) -> LateralState:
    """A pose ``gap_m`` outside the inflated zone on ``bearing``, heading at it ± ``off``."""
    z = req.map.no_fly_zones[0]
    d = z.radius_m + req.vehicle.safety_radius_m + gap_m
    return LateralState(z.x_m + d * math.cos(bearing), z.y_m + d * math.sin(bearing),
                        bearing + math.pi + off, phi)


def test_straight_at_a_zone_is_turned_away_only_at_the_last_moment() -> None:
    req = one_zone_mission(40.0)
    start = approach(req, 200.0, 0.3, 0.0, 0.0)
    unguarded, _ = fly(req, start, 0.0, 15.0, guarded=False)
    assert unguarded < -40.0  # flies through the zone
    least, overridden = fly(req, start, 0.0, 15.0, guarded=True)
    assert least >= 0.0
    assert overridden > 0
    # it flew the given command until the last moment: the first 2 s are untouched
    fence = Geofence(req)
    p = lateral_params(req)
    s = start
    for _ in range(40):
        cmd, o = fence.command(s, 0.0, TICK_S)
        assert not o and cmd == 0.0
        s = rk4_step(s, cmd, TICK_S, p)


def test_a_safe_orbit_round_a_zone_is_never_overridden() -> None:
    """A bank-limit circle 12 m outside the inflated zone is flown untouched."""
    req = one_zone_mission(75.0)
    p = lateral_params(req)
    radius = p.airspeed_m_s**2 / (G * math.tan(p.bank_limit_rad))  # ≈ 94.6 m
    assert radius - 80.0 > 10.0
    z = req.map.no_fly_zones[0]
    start = LateralState(z.x_m + radius, z.y_m, math.pi / 2, p.bank_limit_rad)
    least, overridden = fly(req, start, p.bank_limit_rad, 30.0, guarded=True)
    assert overridden == 0
    assert least > 10.0


def test_far_from_every_zone_and_edge_the_guard_costs_nothing() -> None:
    req = one_zone_mission(20.0)
    fence = Geofence(req)
    s = LateralState(ZONE[0] + 400.0, ZONE[1], 0.0)  # heading away, 400 m off, deep inside
    assert fence.command(s, 0.3, TICK_S) == (0.3, False)
    assert fence.checks == 0


@settings(max_examples=30, deadline=None)
@given(
    radius=st.floats(15.0, 150.0),
    wind=st.floats(0.0, 10.0),
    towards=st.floats(0.0, 360.0),
    gap=st.floats(20.0, 200.0),
    bearing=st.floats(0.0, 2 * math.pi),
    off=st.floats(-0.6, 0.6),
    phi=st.floats(-0.5, 0.5),
    cmd=st.floats(-0.52, 0.52),
)
def test_no_constant_command_takes_a_guarded_aircraft_into_the_zone(
    radius: float, wind: float, towards: float, gap: float, bearing: float, off: float,
    phi: float, cmd: float,
) -> None:
    """From any pose that still has a way out, whatever it is told to fly, a guarded aircraft
    never enters the zone inflated by r_uav (eq. 50), with wind (eq. 28)."""
    req = one_zone_mission(radius, wind, towards)
    start = approach(req, gap, bearing, off, phi)
    if not Geofence(req).has_way_out(start):
        return  # no way out from here: the start check refuses such poses
    least, _ = fly(req, start, cmd, 15.0, guarded=True)
    assert least >= 0.0


def test_look_ahead_tracks_agree_with_the_simulator() -> None:
    """The guard's closed-form roll and quadrature tracks match RK4 of eq. (29) within 0.2 m
    over the whole look-ahead (the guard keeps a 0.5 m margin)."""
    import numpy as np

    req = one_zone_mission(30.0, 10.0, 60.0)
    fence = Geofence(req)
    p = lateral_params(req)
    wx, wy = req.wind.components_m_s
    steps = 10 * round(fence.lookahead_s / 0.1)  # the guard samples every 0.1 s
    for phi0 in (-0.5, 0.0, 0.4):
        for cmd in (-0.6, -0.2, 0.0, 0.3, 0.52):  # ±0.6 beyond the bank limit: saturated
            s = LateralState(100.0, -100.0, 0.7, phi0)
            xs, ys = fence.tracks(s, np.array([cmd]))
            r = s
            for _ in range(steps):
                r = rk4_step(r, cmd, 0.01, p, wx, wy)
            assert math.hypot(xs[0, -1] - r.x_m, ys[0, -1] - r.y_m) < 0.2


# -- the area, dense fields, orbits, plans (the vehicle-side invariant) ------------------------
def _flight(req: MissionRequest, seed: int, seconds: float) -> tuple[float, float, int]:
    """Fly piecewise-constant random commands (changed every 0.5–4 s: what a planner gone
    wrong might send) through the guard from the first pose with a certified escape; returns
    (least zone clearance beyond r_area + r_uav, least edge clearance, ticks overridden)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    fence = Geofence(req)
    p = lateral_params(req)
    wx, wy = req.wind.components_m_s
    b = req.map.bounds
    for _ in range(500):
        s = LateralState(float(rng.uniform(b.x_min_m + 60, b.x_max_m - 60)),
                         float(rng.uniform(b.y_min_m + 60, b.y_max_m - 60)),
                         float(rng.uniform(-math.pi, math.pi)))
        if fence.spare(s) >= 0.0:
            break
    else:
        raise AssertionError("no pose with a certified escape")
    zx = np.array([z.x_m for z in req.map.no_fly_zones])
    zy = np.array([z.y_m for z in req.map.no_fly_zones])
    zr = np.array([z.radius_m + req.vehicle.safety_radius_m for z in req.map.no_fly_zones])
    lim = p.bank_limit_rad
    zone = edge = math.inf
    overridden = 0
    cmd, change = 0.0, 0.0
    for k in range(round(seconds / TICK_S)):
        if k * TICK_S >= change:
            cmd = float(rng.choice([lim, -lim, 0.0, float(rng.uniform(-lim, lim))]))
            change = k * TICK_S + float(rng.uniform(0.5, 4.0))
        c, o = fence.command(s, cmd, TICK_S)
        overridden += o
        s = rk4_step(s, c, TICK_S, p, wx, wy)
        if zx.size:
            zone = min(zone, float((np.hypot(zx - s.x_m, zy - s.y_m) - zr).min()))
        edge = min(edge, s.x_m - b.x_min_m, b.x_max_m - s.x_m, s.y_m - b.y_min_m,
                   b.y_max_m - s.y_m)
    return zone, edge, overridden


def _field(n: int, rmin: float, rmax: float, wind: float, seed: int,
           grid_m: float | None = None) -> MissionRequest:
    import numpy as np

    rng = np.random.default_rng(seed)
    doc = default_mission().model_dump()
    b = doc["map"]["bounds"]
    if grid_m is None:
        pts = [(float(rng.uniform(b["x_min_m"], b["x_max_m"])),
                float(rng.uniform(b["y_min_m"], b["y_max_m"]))) for _ in range(n)]
    else:
        pts = [(x, y) for x in np.arange(b["x_min_m"] + 50, b["x_max_m"], grid_m)
               for y in np.arange(b["y_min_m"] + 50, b["y_max_m"], grid_m)]
    doc["map"]["no_fly_zones"] = [{"id": f"z{i}", "x_m": x, "y_m": y,
                                   "radius_m": float(rng.uniform(rmin, rmax))}
                                  for i, (x, y) in enumerate(pts)]
    doc["start"], doc["target"] = {"x_m": 1.0, "y_m": -699.0}, {"x_m": 999.0, "y_m": 299.0}
    doc["map"]["no_fly_zones"] = [z for z in doc["map"]["no_fly_zones"]
                                  if math.hypot(z["x_m"] - 1, z["y_m"] + 699) > 30
                                  and math.hypot(z["x_m"] - 999, z["y_m"] - 299) > 30]
    doc["wind"] = {"speed_m_s": wind, "towards_deg": float(rng.uniform(0, 360))}
    return MissionRequest.model_validate(doc)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 10**6), wind=st.floats(0.0, 10.0))
def test_whatever_it_is_told_a_guarded_aircraft_stays_inside_the_area(seed: int, wind: float
                                                                        ) -> None:
    req = _field(0, 1.0, 1.0, wind, seed)
    _zone, edge, _overridden = _flight(req, seed, 40.0)
    assert edge >= 0.0


@pytest.mark.parametrize(("n", "rmin", "rmax", "wind", "grid"), [
    (300, 1.0, 3.0, 0.0, None),  # 300 small zones a km²: ~58 m apart, less than a turn across
    (300, 1.0, 3.0, 6.0, None),
    (30, 15.0, 40.0, 8.0, None),
    (0, 2.0, 4.0, 4.0, 90.0),  # a grid of zones 90 m apart (the turn diameter is 190 m)
], ids=["300 small", "300 small, wind", "30 large, wind 8", "grid 90 m"])
def test_dense_zone_fields_are_never_entered_nor_the_area_left(
        n: int, rmin: float, rmax: float, wind: float, grid: float | None) -> None:
    req = _field(n, rmin, rmax, wind, 3, grid)
    for seed in (1, 2):
        zone, edge, _ = _flight(req, seed, 30.0)
        assert zone >= 0.0 and edge >= 0.0, (seed, zone, edge)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_the_zone_index_is_a_lower_bound_exact_when_the_nearest_decide(seed: int) -> None:
    import numpy as np

    from planners.geofence import ZoneIndex

    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, 1000, 3000), rng.uniform(0, 1000, 3000)
    r = np.where(rng.random(3000) < 0.01, rng.uniform(30, 80, 3000), rng.uniform(1, 6, 3000))
    idx = ZoneIndex(x, y, r)
    px, py = rng.uniform(-100, 1100, 400), rng.uniform(-100, 1100, 400)
    exact = (np.hypot(px[:, None] - x, py[:, None] - y) - r).min(axis=1)
    got = idx.clearance(px, py)
    assert np.all(got <= exact + 1e-9)
    assert np.mean(np.isclose(got, exact)) > 0.95


def test_the_orbit_law_holds_the_circle_in_wind() -> None:
    import numpy as np

    from planners.tracking import orbit_command
    from simulator.lateral import LateralParams

    p = LateralParams()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(12):
        w = float(rng.uniform(0, 12))
        om = float(rng.uniform(0, 2 * math.pi))
        wind = (w * math.cos(om), w * math.sin(om))
        d = int(rng.choice([1, -1]))
        radius = (p.airspeed_m_s + w) ** 2 / (G * math.tan(0.8 * p.bank_limit_rad))
        s = LateralState(0.0, 0.0, float(rng.uniform(-math.pi, math.pi)),
                         float(rng.uniform(-0.5, 0.5)))
        for _ in range(46):  # the entry: the still-air bank of the circle, 3 τ
            s = rk4_step(s, d * math.atan(p.airspeed_m_s**2 / (G * radius)), 0.05, p, *wind)
        chi = math.atan2(p.airspeed_m_s * math.sin(s.psi_rad) + wind[1],
                         p.airspeed_m_s * math.cos(s.psi_rad) + wind[0])
        c = (s.x_m - d * radius * math.sin(chi), s.y_m + d * radius * math.cos(chi))
        for _ in range(1600):  # 80 s, two or three turns
            s = rk4_step(s, orbit_command(s, c, radius, d, p, wind), 0.05, p, *wind)
            worst = max(worst, abs(math.hypot(s.x_m - c[0], s.y_m - c[1]) - radius))
    assert worst < 2.5  # ORBIT_BAND_M is 5 m


def test_a_loiter_orbits_inside_the_area_out_of_the_zones_in_coverage() -> None:

    from planners.tracking import coverage

    req = default_mission()
    req = req.model_copy(update={"wind": req.wind.model_copy(
        update={"speed_m_s": 6.0, "towards_deg": 30.0})})
    fence = Geofence(req)
    p = lateral_params(req)
    wx, wy = req.wind.components_m_s
    poses = [LateralState(st.x_m + 30 * math.cos(a), st.y_m + 30 * math.sin(a), a + 1.0)
             for st in req.map.base_stations for a in (0.0, 1.6, 3.2, 4.8)]
    s = next(q for q in poses if fence.loiter(q).score_m >= 0.0)
    m = fence.loiter(s)
    assert m.invariant
    covered = 0
    b = req.map.bounds
    for _ in range(2400):  # 120 s
        c, _o = fence.command(s, None, TICK_S)
        s = rk4_step(s, c, TICK_S, p, wx, wy)
        covered += coverage(req.map, s.x_m, s.y_m)[0]
        assert b.contains(s.x_m, s.y_m)
        assert req.map.zone_violation(s.x_m, s.y_m, req.vehicle.safety_radius_m) is None
    assert covered > 0


def test_a_planned_flight_is_flown_untouched() -> None:
    """The default mission, replanned every 0.25 s and flown through the guard with each
    plan's path ahead: not one tick overridden, the same flight as unguarded."""
    import numpy as np

    from planners.tracking import roll_command
    from planners.trajectory import MissionPlanner
    from schemas import Plan, SolveStats
    from services.vehicle.service import plan_path

    req = default_mission()
    planner, fence = MissionPlanner(req), Geofence(req)
    p = lateral_params(req)
    st0 = req.start
    s = LateralState(st0.x_m, st0.y_m, math.radians(st0.heading_deg))
    t, overridden = 0.0, 0
    for k in range(round(90 / TICK_S)):
        if k % 5 == 0:
            out = planner.plan(s, t)
            plan = Plan(mission_id="m", planner_id="p", sequence=k, valid_from_s=t, step_s=0.25,
                        horizon=out.horizon, solve=SolveStats(status="x", solve_ms=0.0))
        cmd = roll_command(plan.horizon, t, s, req.vehicle)
        assert cmd is not None
        c, o = fence.command(s, cmd, TICK_S, path=plan_path(plan, t, req))
        overridden += o
        s = rk4_step(s, c, TICK_S, p)
        t += TICK_S
        if math.hypot(s.x_m - req.target.x_m, s.y_m - req.target.y_m) <= 15.0:
            break
    assert overridden == 0 and t < 65.0
    assert np.isfinite(t)
