"""The operating area as a hard bound (eq. 49): a start pose no turn keeps inside is refused; a
flight that can stay inside does; the way-out test agrees with the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planners.escape import AREA_MARGIN_M, AreaEscape, check_start_escape, turn_tracks
from planners.guidance import GuidanceInfeasible
from planners.trajectory import MissionPlanner, fly_offline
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

AREA = Bounds(x_min_m=0, x_max_m=1000, y_min_m=0, y_max_m=1000)


def mission(start=(500.0, 500.0, 0.0), target=(900.0, 500.0), wind=(0.0, 0.0), zones=(),
            weights=(0.5, 0.5), bounds=AREA) -> MissionRequest:
    return MissionRequest(
        mission_id="a", vehicle_id="v",
        start=StartPose(x_m=start[0], y_m=start[1], heading_deg=start[2]),
        target=Point2(x_m=target[0], y_m=target[1]),
        weights=ObjectiveWeights(w_target=weights[0], w_connectivity=weights[1]),
        wind=WindSpec(speed_m_s=wind[0], towards_deg=wind[1]),
        map=MissionMap(bounds=bounds, no_fly_zones=[
            NoFlyZone(id=f"z{i}", x_m=x, y_m=y, radius_m=r) for i, (x, y, r) in enumerate(zones)]))


def test_a_start_heading_straight_at_a_near_edge_is_refused_naming_start():
    """40 m from the east edge heading east: the 95 m turn circle leaves the area whichever way
    it turns, so no flight stays inside: refused, field ``start``; 150 m from it, admitted."""
    bad = mission(start=(960.0, 500.0, 0.0), target=(300.0, 500.0))
    reason = check_start_escape(bad)
    assert reason is not None and reason.startswith("start:") and "area" in reason
    with pytest.raises(GuidanceInfeasible, match=r"^start:"):
        MissionPlanner(bad)
    assert check_start_escape(mission(start=(850.0, 500.0, 0.0), target=(300.0, 500.0))) is None


def test_the_way_out_agrees_with_the_simulated_turns():
    """Per command, the way-out clearance is the least edge distance of the closed-form track up
    to where it points inward; checked against the turns flown step by step."""
    req = mission(start=(900.0, 500.0, 20.0), target=(300.0, 500.0), wind=(9.0, 10.0))
    area = AreaEscape(req)
    s = LateralState(900.0, 500.0, math.radians(20.0), 0.0)
    clear = area.clearances(s)
    xs, ys, _psi = turn_tracks(s, area.cmds, area.t, area.params, area.wind)
    from simulator.lateral import rk4_step

    for i, u in enumerate(area.cmds):
        q = s
        for k in range(1, 60):
            q = rk4_step(q, float(u), 0.1, area.params, *area.wind)
            assert math.hypot(q.x_m - xs[i, k], q.y_m - ys[i, k]) < 0.05
    hold = area.hold_times(s)
    for i in range(area.cmds.size):
        if math.isfinite(hold[i]):
            k = round(hold[i] / 0.1)
            edge = np.minimum(1000.0 - xs[i, : k + 1], ys[i, : k + 1])
            assert clear[i] == pytest.approx(float(edge.min()) - AREA_MARGIN_M, abs=1e-9)


def test_strong_wind_towards_the_near_edge_makes_a_start_unflyable():
    """200 m from the east edge heading east: in still air the turn back advances ~115 m (the
    95 m radius and the roll-in), so it is admitted; with 14 m/s blowing east the ground radius
    downwind is (v + W)²/(g tan φ) ≈ 244 m and every turn drifts out: refused."""
    assert check_start_escape(mission(start=(800.0, 500.0, 0.0), target=(300.0, 500.0))) is None
    windy = mission(start=(800.0, 500.0, 0.0), target=(300.0, 500.0), wind=(14.0, 0.0))
    assert check_start_escape(windy) is not None


@pytest.mark.slow
def test_a_target_near_the_edge_is_reached_without_leaving_the_area():
    """A target 20 m from the north edge approached from the south in a crosswind: the flight
    arrives, and no sample lies outside the area (eq. 49 hard until arrival)."""
    req = mission(start=(200.0, 300.0, 60.0), target=(700.0, 980.0), wind=(10.0, 90.0),
                  zones=[(600.0, 850.0, 25.0), (760.0, 900.0, 15.0)], weights=(0.99, 0.01))
    run = fly_offline(req)
    m = run.metrics
    assert m.reached and m.nfz_incursions == 0 and m.outside_area_s == 0.0
    assert float(np.max(run.y[run.t <= m.flight_time_s])) <= 1000.0


@given(x=st.floats(30.0, 970.0), y=st.floats(30.0, 970.0), heading=st.floats(-180.0, 180.0),
       wind=st.floats(0.0, 14.0), towards=st.floats(-180.0, 180.0))
@settings(max_examples=40, deadline=None)
def test_an_admitted_start_has_a_turn_that_stays_inside(x, y, heading, wind, towards):
    """Whenever the start is admitted, some constant command from it, flown by the simulator,
    stays inside the area until its ground track points back in (or it is deep inside)."""
    req = mission(start=(x, y, heading), target=(500.0 if x > 700 or x < 300 else 950.0, 500.0),
                  wind=(wind, towards))
    assume(check_start_escape(req) is None)
    area = AreaEscape(req)
    s = LateralState(x, y, math.radians(heading), 0.0)
    assume(not area.deep(s))
    from simulator.lateral import rk4_step

    ok = False
    for u, hold in zip(area.cmds, area.hold_times(s), strict=True):
        if not math.isfinite(hold):
            continue
        q, inside = s, True
        for _ in range(round(hold / 0.05)):
            q = rk4_step(q, float(u), 0.05, area.params, *area.wind)
            inside &= 0.0 < q.x_m < 1000.0 and 0.0 < q.y_m < 1000.0
        ok |= inside
    assert ok
