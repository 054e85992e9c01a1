"""The vehicle's geofence (planners/geofence.py): a viability guard for no-fly zones (eq. 50)."""

from __future__ import annotations

import math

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
