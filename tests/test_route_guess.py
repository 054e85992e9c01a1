"""The NLP's route candidate (docs/formulation.md, planner §2): the flyable lattice's route from
any state, a pure pursuit along it, and a mission the warm start alone flies through the wrong
corridor."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from planners.heading_lattice import HeadingField
from planners.trajectory.route_guess import pursue
from schemas.mission import ObjectiveWeights
from simulator.lateral import LateralParams, LateralState, rk4_step
from tests.test_guidance import small
from tests.test_heading_lattice import fly_sweep_case

PARAMS = LateralParams(23.15, 0.76, math.radians(30.0))


@given(offset=st.floats(-60.0, 60.0), heading=st.floats(-60.0, 60.0),
       wind=st.floats(0.0, 10.0), towards=st.floats(0.0, 360.0))
@settings(max_examples=25, deadline=None)
def test_pursuit_joins_a_straight_route_and_holds_it(offset, heading, wind, towards):
    """From up to 60 m beside the route and 60° off it, in up to 10 m/s of wind, the commanded
    rollout is on the line within 3 m after 30 s, the commands within the bank limit."""
    wx = wind * math.cos(math.radians(towards))
    wy = wind * math.sin(math.radians(towards))
    route_x, route_y = np.array([0.0, 2000.0]), np.array([0.0, 0.0])
    s = LateralState(0.0, offset, math.radians(heading), 0.0)
    dt = 0.25
    cmds = pursue(s, route_x, route_y, 120, dt, PARAMS, (wx, wy))
    assert np.all(np.abs(cmds) <= PARAMS.bank_limit_rad + 1e-12)
    for c in cmds:
        s = rk4_step(s, float(c), dt, PARAMS, wx, wy)
    assert abs(s.y_m) < 3.0
    assert s.x_m > 300.0


def test_the_coded_successors_are_dijkstras():
    """HeadingField keeps each state's next state in 16 bits; decoded, it is the predecessor
    Dijkstra returns on the reversed lattice, for every state (−1 where it has none)."""
    req = small(zones=[(200.0, 200.0, 40.0), (120.0, 300.0, 25.0)])
    w = ObjectiveWeights(w_target=0.3, w_connectivity=0.7)
    f = HeadingField(req, w)
    lat = f.lattice
    goals = lat.goal_states(350.0, 200.0, req.planner.arrival_radius_m)
    _d, pred, _src = dijkstra(lat.matrix(w.w_target, w.w_connectivity, True), indices=goals,
                              min_only=True, return_predecessors=True)
    decoded = np.array([f.next_state(s) for s in range(pred.size)])
    assert np.array_equal(decoded, np.where(pred >= 0, pred, -1))
    assert (pred >= 0).sum() > 5000  # a non-trivial comparison (36 % of the states here)


def test_route_from_any_state_ends_at_the_target_and_goes_round_a_zone():
    req = small(zones=[(200.0, 200.0, 40.0)])
    f = HeadingField(req, ObjectiveWeights(w_target=0.99, w_connectivity=0.01))
    route = f.route_from(60.0, 195.0, 0.0)
    assert route is not None
    x, y = route
    assert (x[0], y[0]) == (60.0, 195.0)
    assert math.hypot(x[-1] - 350.0, y[-1] - 200.0) <= req.planner.arrival_radius_m
    # round the zone, never through it
    assert np.all(np.hypot(x - 200.0, y - 200.0) > 40.0 + req.vehicle.safety_radius_m)
    # the start's own route is the same walk
    sx, sy = f.route_xy()
    assert math.hypot(sx[-1] - x[-1], sy[-1] - y[-1]) <= 2 * req.planner.arrival_radius_m


def test_a_mission_the_warm_start_flies_through_the_wrong_corridor():
    """Seed 3, no wind, Step 1: from t ≈ 3 s the warm-started solves keep a corridor east of a
    zone that both lattice routes pass west of: 30.7 s of disconnection, 16.5 % above the
    flyable envelope (``RouteOptions(enabled=False)``). With the route candidate a solve from the
    lattice route's guess wins on the NLP's own objective: 27.3 s (+7.5 %)."""
    from planners.trajectory.horizon import SkytetherHorizon

    m, env, planner = fly_sweep_case(3, 1, windy=False)
    assert m.disconnection_time_s <= 1.15 * env.disconnection_at(m.flight_time_s)
    horizon = planner.horizon
    assert isinstance(horizon, SkytetherHorizon)
    assert 1 <= horizon.route_taken <= horizon.route_tried < horizon.solves


def test_the_candidate_is_solved_only_while_the_warm_solve_left_half_the_budget():
    """From the default mission's start (far from the target) the first solve has a route
    candidate; with a budget the warm solve has used half of, it has none."""
    from planners.scenarios import default_mission
    from planners.trajectory.horizon import SkytetherHorizon
    from planners.trajectory.planner import MissionPlanner

    req = default_mission()
    start = LateralState(req.start.x_m, req.start.y_m, math.radians(req.start.heading_deg))
    tried = []
    for budget_s in (req.planner.solve_budget_s, 1e-6):
        planner = MissionPlanner(req)
        horizon = planner.horizon
        assert isinstance(horizon, SkytetherHorizon)
        horizon.request = horizon.request.model_copy(deep=True)
        horizon.request.planner.solve_budget_s = budget_s  # the built solver keeps its own
        out = planner.plan(start, 0.0)
        assert not out.stats.fallback
        tried.append(horizon.route_tried)
    assert tried == [1, 0]
