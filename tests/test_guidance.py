"""planners.guidance: lattice cost-to-go, routes and the lower envelope (docs/formulation.md,
planner §3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planners.guidance import Guidance, GuidanceInfeasible, ground_speed, lower_envelope
from planners.scenarios import default_mission
from schemas.mission import (
    BaseStation,
    Bounds,
    MissionMap,
    MissionRequest,
    NoFlyZone,
    ObjectiveWeights,
    Point2,
    StartPose,
    WindSpec,
)

V = 23.15


def small(zones=(), stations=(), start=(50.0, 200.0), target=(350.0, 200.0)) -> MissionRequest:
    return MissionRequest(
        mission_id="m", vehicle_id="v",
        start=StartPose(x_m=start[0], y_m=start[1], heading_deg=0.0),
        target=Point2(x_m=target[0], y_m=target[1]),
        map=MissionMap(
            bounds=Bounds(x_min_m=0, x_max_m=400, y_min_m=0, y_max_m=400),
            base_stations=[BaseStation(id=f"b{i}", x_m=x, y_m=y, coverage_radius_m=r)
                           for i, (x, y, r) in enumerate(stations)],
            no_fly_zones=[NoFlyZone(id=f"z{i}", x_m=x, y_m=y, radius_m=r)
                          for i, (x, y, r) in enumerate(zones)],
        ),
    )


def test_ground_speed_head_tail_and_cross_wind():
    assert ground_speed(np.array(0.0), V, 10.0, 0.0) == pytest.approx(V + 10)
    assert ground_speed(np.array(math.pi), V, 10.0, 0.0) == pytest.approx(V - 10)
    assert ground_speed(np.array(math.pi / 2), V, 10.0, 0.0) == pytest.approx(
        math.sqrt(V**2 - 100))


def test_straight_route_when_nothing_is_in_the_way():
    g = Guidance(small(), ObjectiveWeights(w_target=0.99, w_connectivity=0.01))
    assert g.route.flight_time_s == pytest.approx(300.0 / V, rel=1e-6)
    # the cost-to-go falls along the route and is W_o1 · time + W_o2 · outage at the start
    vals = [g.value.ravel()[n] for n in g.route_nodes]
    assert all(a > b for a, b in itertools.pairwise(vals))
    assert vals[0] == pytest.approx(0.99 * g.route.flight_time_s
                                    + 0.01 * g.route.disconnection_time_s, rel=1e-6)


def test_route_goes_round_a_zone_on_the_straight_line():
    req = small(zones=[(200.0, 200.0, 25.0)])
    g = Guidance(req, ObjectiveWeights(w_target=0.99, w_connectivity=0.01))
    x, y = g.route_xy()
    d = np.hypot(x - 200.0, y - 200.0)
    assert d.min() >= 25.0 + req.vehicle.safety_radius_m
    assert g.route.flight_time_s > 300.0 / V


def test_connectivity_weight_buys_coverage_with_flight_time():
    """A station off the line: W_o2 = 0.9 detours through it, W_o1 = 0.99 does not."""
    req = small(stations=[(200.0, 300.0, 60.0)])
    fast = Guidance(req, ObjectiveWeights(w_target=0.99, w_connectivity=0.01)).route
    conn = Guidance(req, ObjectiveWeights(w_target=0.1, w_connectivity=0.9)).route
    assert conn.disconnection_time_s < fast.disconnection_time_s - 1.0
    assert conn.flight_time_s > fast.flight_time_s


def test_target_ringed_by_zones_is_a_clear_error():
    ring = [(350.0 + 45 * math.cos(a), 200.0 + 45 * math.sin(a), 14.0)
            for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    with pytest.raises(GuidanceInfeasible, match="target"):
        Guidance(small(zones=ring, target=(350.0, 200.0)),
                 ObjectiveWeights(w_target=0.5, w_connectivity=0.5))


def test_lower_envelope_of_the_default_map():
    req = default_mission()
    env = lower_envelope(req)
    straight = (math.hypot(900.0, 900.0) - req.planner.arrival_radius_m) / V
    assert straight <= env.shortest_flight_s <= 1.03 * straight
    assert np.all(np.diff(env.hull_t) > 0) and np.all(np.diff(env.hull_d) < 0)
    # convex: slopes increase (become less negative)
    slopes = np.diff(env.hull_d) / np.diff(env.hull_t)
    assert np.all(np.diff(slopes) >= -1e-9)
    assert env.disconnection_at(env.shortest_flight_s - 1.0) == pytest.approx(env.hull_d[0])
    assert env.disconnection_at(1e6) == pytest.approx(env.hull_d[-1])
    for p in env.points:  # every supported route lies on or above the hull
        assert p.disconnection_time_s >= env.disconnection_at(p.flight_time_s) - 1e-6


def test_max_outage_bound_met_or_a_clear_infeasible_reason():
    """Stations along the line leave 80 m (3.5 s) gaps: a 5 s bound is met, 1 s is not."""
    stations = [(100.0, 200.0, 60.0), (220.0, 200.0, 40.0), (330.0, 200.0, 40.0)]
    base = small(stations=stations)
    w = ObjectiveWeights(w_target=0.9, w_connectivity=0.1)
    ok = base.model_copy(update={"planner": base.planner.model_copy(
        update={"max_outage_s": 5.0})})
    g = Guidance(ok, w)
    assert g.outage_bound_met is True and g.route.longest_outage_s <= 5.0
    tight = base.model_copy(update={"planner": base.planner.model_copy(
        update={"max_outage_s": 1.0})})
    with pytest.raises(GuidanceInfeasible, match=r"planner\.max_outage_s"):
        Guidance(tight, w)


def test_missions_on_one_map_and_wind_share_one_scored_lattice():
    """The lattice is scored once per map, wind and margin; each mission only searches it."""
    a = default_mission()
    b = a.model_copy(update={"target": a.target.model_copy(update={"x_m": 600.0})})
    ga = Guidance(a, ObjectiveWeights(w_target=0.1, w_connectivity=0.9))
    gb = Guidance(b, ObjectiveWeights(w_target=0.9, w_connectivity=0.1))
    assert ga.lattice is gb.lattice
    assert not ga.lattice.time_s.flags.writeable  # shared, so read-only
    assert ga.goal != gb.goal and not np.array_equal(ga.value, gb.value)
    windy = a.model_copy(update={"wind": WindSpec(speed_m_s=8.0, towards_deg=30.0)})
    assert Guidance(windy, ObjectiveWeights(w_target=0.1, w_connectivity=0.9)).lattice \
        is not ga.lattice
