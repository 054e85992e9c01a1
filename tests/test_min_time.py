"""planners.min_time: the continuous least-time flight that anchors the flyable envelope's
shortest end (docs/formulation.md, planner §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planners.dubins import dubins_to_point
from planners.heading_lattice import flyable_envelope
from planners.metrics import mission_metrics
from planners.min_time import fly_min_time
from schemas.mission import Bounds, WindSpec
from tests.test_guidance import small

V = 23.15


def test_an_open_map_is_flown_straight_to_the_arrival_disc():
    req = small()  # start (50, 200) heading 0°, target (350, 200), nothing in the way
    best = fly_min_time(req, np.array([200.0]), np.array([200.0]), 300.0 / V)
    assert best is not None
    assert best.metrics.flight_time_s == pytest.approx((300.0 - 15.0) / V, rel=1e-3)
    assert float(np.abs(best.phi_rad).max()) < math.radians(0.5)


def test_a_target_behind_costs_the_dubins_turn_plus_the_roll_lag():
    """Start facing away from a target 150 m behind: no faster than the Dubins path at the
    bank limit (its arc and then the straight to the disc), and slower by at most the two
    roll transitions (≈ τ each for the first-order roll lag, eq. 24)."""
    req = small(start=(400.0, 400.0), target=(250.0, 400.0))
    req.map.bounds = Bounds(x_min_m=0, x_max_m=800, y_min_m=0, y_max_m=800)
    env = flyable_envelope(req)
    dubins = (float(dubins_to_point(np.array([-150.0]), np.array([0.0]),
                                    req.vehicle.turn_radius_m)[0]) - 15.0) / V
    tau = req.vehicle.roll_time_constant_s
    assert dubins <= env.shortest_flight_s <= dubins + 2 * tau + 0.2
    # and the lattice alone, whose turns are two shapes per 22.5° corner, is slower
    assert env.shortest_flight_s < flyable_envelope(req, least_time=False).shortest_flight_s


def test_the_least_time_flight_of_a_seeded_windy_map_is_safe_and_beats_the_lattice():
    """Seed 8, 10 m/s towards 60°: the sweep's planner flew 38.59 s there, faster than the
    lattice's shortest route (38.81 s); the least-time flight is faster still and is scored
    from its re-flown trajectory: arrived, clear of every zone, within the bank limit."""
    from planners.scenarios import default_mission
    from services.cli.plan_cmd import PAPER_WIND, STEPS, _with

    req = _with(default_mission(8), weights=STEPS[2], wind=PAPER_WIND, preset="skytether")
    lattice = flyable_envelope(req, least_time=False)
    env = flyable_envelope(req)
    assert env.shortest_flight_s < min(38.59, lattice.shortest_flight_s)
    lead = min(env.points, key=lambda p: p.flight_time_s)
    assert lead.flight_time_s == pytest.approx(env.shortest_flight_s)
    assert lead.source == "least_time"
    assert {p.source for p in lattice.points} == {"lattice"}
    # the hull keeps the lattice's better-connected routes beyond it
    assert env.disconnection_at(45.0) <= lattice.disconnection_at(45.0) + 1e-9


@given(
    zx=st.floats(150.0, 250.0), zy=st.floats(140.0, 260.0), zr=st.floats(10.0, 40.0),
    wind=st.floats(0.0, 10.0), towards=st.floats(0.0, 360.0),
)
@settings(max_examples=10, deadline=None)
def test_least_time_flights_are_safe_and_no_faster_than_the_straight_line(zx, zy, zr, wind,
                                                                           towards):
    """One zone near the straight line, any steady wind: when the solve converges, the
    re-flown flight reaches the disc, stays r_uav clear of the zone and inside the bank limit,
    and takes no less than the straight line at the best ground speed."""
    req = small(zones=[(zx, zy, zr)]).model_copy(
        update={"wind": WindSpec(speed_m_s=wind, towards_deg=towards)})
    env = flyable_envelope(req, n_weights=3)
    lead = min(env.points, key=lambda p: p.flight_time_s)
    assert lead.flight_time_s >= (300.0 - 15.0) / (V + wind) - 1e-6
    best = fly_min_time(req, np.array([50.0, 350.0]), np.array([200.0, 200.0]), 300.0 / V)
    assume(best is not None)  # a straight-line guess through the zone may not converge
    assert best is not None
    m = mission_metrics(best.t_s, best.x_m, best.y_m, best.phi_rad, req)
    assert m.reached and m.nfz_incursions == 0 and m.min_nfz_clearance_m >= 0.0
    assert float(np.abs(best.phi_rad).max()) <= math.radians(30.0) + 1e-6
    assert m.flight_time_s >= (300.0 - 15.0) / (V + wind) - 1e-6
