"""Target capture (planners/trajectory/capture.py): candidates that provably enter the arrival
disc, and a committed capture whose cost falls at every replan, so no flight circles the target."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.trajectory.capture import Capture
from planners.trajectory.fallback import rollout
from schemas.mission import (
    Bounds,
    MissionMap,
    MissionRequest,
    NoFlyZone,
    ObjectiveWeights,
    Point2,
    StartPose,
    WindSpec,
)
from simulator.lateral import LateralState

AREA = Bounds(x_min_m=-600, x_max_m=600, y_min_m=-600, y_max_m=600)
W = ObjectiveWeights(w_target=0.5, w_connectivity=0.5)


def request(zones=(), wind=(0.0, 0.0), target=(0.0, 0.0)) -> MissionRequest:
    return MissionRequest(
        mission_id="c", vehicle_id="v", start=StartPose(x_m=-500, y_m=-500),
        target=Point2(x_m=target[0], y_m=target[1]), weights=W,
        wind=WindSpec(speed_m_s=wind[0], towards_deg=wind[1]),
        map=MissionMap(bounds=AREA, no_fly_zones=[
            NoFlyZone(id=f"z{i}", x_m=x, y_m=y, radius_m=r) for i, (x, y, r) in enumerate(zones)]))


def enters_disc(req: MissionRequest, s: LateralState, cmds: np.ndarray, dt: float) -> bool:
    """The commands flown by the simulator's RK4 (0.05 s sub-steps) pass within the arrival
    radius (each sub-step's end point: the capture keeps 2 m inside it)."""
    fine: list[tuple[float, float]] = []
    rollout(s, cmds, dt, req, fine)
    t = req.target
    return any(math.hypot(x - t.x_m, y - t.y_m) <= req.planner.arrival_radius_m for x, y in fine)


def test_a_target_inside_the_turning_circle_is_captured_by_a_go_around():
    """60 m to the left of an aircraft flying north at the bank limit's 95 m radius, the target
    lies inside the left turning circle: pursuit alone would orbit it; the best capture flies
    away first and comes back, and what it commands really enters the disc."""
    req = request()
    cap = Capture(req, W, 0.25)
    s = LateralState(60.0, 0.0, math.pi / 2, 0.0)
    pursuit = cap._simulate(s, [("pursuit", np.zeros(0), False)])[0]
    assert pursuit is None  # circles without entering within the limit
    best, _ = cap.best(s)
    assert best is not None and best.kind != "pursuit"
    assert enters_disc(req, s, best.cmds, 0.25)
    # no capture is slower than the turning circle's own bound: one circle plus the way back
    R = req.vehicle.turn_radius_m
    assert best.arrive_s < (2 * math.pi * R + 4 * R) / req.vehicle.airspeed_m_s


def test_the_committed_capture_costs_less_at_every_replan():
    """Flying the committed capture and re-choosing at every replan (the committed one among the
    candidates), the best cost falls by at least the cost of the time flown: a decreasing
    measure, so the flight arrives."""
    req = request(zones=[(150.0, 40.0, 20.0)], wind=(8.0, 200.0))
    cap = Capture(req, W, 0.25)
    s = LateralState(300.0, -50.0, 0.0, 0.0)  # flying away from the target
    best, _ = cap.best(s)
    assert best is not None
    costs = [best.cost_s]
    commit = best.cmds
    for _ in range(200):
        nodes = rollout(s, commit[:1], 0.25, req)
        s = LateralState(*map(float, nodes[-1]))
        commit = commit[1:]
        if commit.size == 0:
            break
        best, named = cap.best(s, [("committed", commit)])
        assert best is not None and named["committed"] is not None
        assert best.cost_s <= costs[-1] - 0.25 * W.w_target + 1e-6
        costs.append(best.cost_s)
        commit = best.cmds
    assert commit.size == 0 or math.hypot(s.x_m, s.y_m) <= 16.0
    assert len(costs) < 200


def test_a_capture_never_passes_through_a_zone_or_out_of_the_area():
    """A zone between the aircraft and the target: pursuit would cross it, so the capture goes
    round; every sub-step of what it commands keeps r_area + r_uav and stays inside."""
    req = request(zones=[(0.0, 120.0, 30.0)])
    cap = Capture(req, W, 0.25)
    s = LateralState(0.0, 300.0, -math.pi / 2, 0.0)
    straight = cap._simulate(s, [("pursuit", np.zeros(0), False)])[0]
    assert straight is None
    best, _ = cap.best(s)
    assert best is not None
    fine: list[tuple[float, float]] = []
    rollout(s, best.cmds, 0.25, req, fine)
    pts = np.array(fine)
    z = req.map.no_fly_zones[0]
    assert np.hypot(pts[:, 0] - z.x_m, pts[:, 1] - z.y_m).min() >= z.radius_m + 5.0
    assert AREA.x_min_m < pts[:, 0].min() and pts[:, 0].max() < AREA.x_max_m


@given(x=st.floats(-400, 400), y=st.floats(-400, 400), heading=st.floats(-180, 180),
       wind=st.floats(0, 12), towards=st.floats(-180, 180))
@settings(max_examples=15, deadline=None)
def test_from_anywhere_near_the_target_some_capture_enters_the_disc(x, y, heading, wind, towards):
    """Within 400 m of a target in the open, in up to 12 m/s of wind, some candidate captures,
    and its commands flown by the simulator enter the disc."""
    req = request(wind=(wind, towards))
    cap = Capture(req, W, 0.25)
    s = LateralState(x, y, math.radians(heading), 0.0)
    best, _ = cap.best(s)
    assert best is not None
    assert enters_disc(req, s, best.cmds, 0.25)


@pytest.mark.parametrize("weights", [(0.99, 0.01), (0.1, 0.9)])
def test_costs_follow_the_objective(weights):
    """The capture's cost is Σ (W_o1 + W_o2·o) Δt: without stations o = 1, so it is the arrival
    time, whatever the weights."""
    req = request()
    w = ObjectiveWeights(w_target=weights[0], w_connectivity=weights[1])
    cap = Capture(req, w, 0.25)
    best, _ = cap.best(LateralState(-300.0, 0.0, 0.0, 0.0))
    assert best is not None
    assert best.cost_s == pytest.approx(best.arrive_s, abs=1e-9)
    assert best.arrive_s == pytest.approx((300.0 - 13.0) / 23.15, abs=0.05)
