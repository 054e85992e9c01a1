"""planners.heading_lattice: flyable primitives, the heading-aware cost-to-go, the flyable
envelope (docs/formulation.md, planner §2–3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from planners.guidance import lower_envelope
from planners.heading_lattice import (
    BANK_FRACTION,
    DIRS,
    EXCESS_CAP,
    NK,
    THETA,
    UNIFORM_HEADINGS,
    HeadingField,
    build_heading_lattice,
    flyable_envelope,
    ground_turn_radius,
    primitives,
)
from schemas.mission import Bounds, ObjectiveWeights, WindSpec
from simulator.lateral import G, LateralParams, LateralState, derivative
from tests.test_guidance import small

V = 23.15


@given(wind=st.floats(0.0, 10.0), towards=st.floats(0.0, 360.0))
@settings(max_examples=30, deadline=None)
def test_ground_turn_radius_is_the_tightest_curvature_the_simulator_flies(wind, towards):
    """Around a full coordinated turn at the guidance bank, the ground-track radius at each
    track direction (from the simulator's kinematics) is never below R_g of that direction,
    and equals it within 1 % (the formula is exact for the steady turn)."""
    bank = BANK_FRACTION * math.radians(30.0)
    wx = wind * math.cos(math.radians(towards))
    wy = wind * math.sin(math.radians(towards))
    p = LateralParams()
    for psi in np.linspace(0.0, 2 * math.pi, 73):
        dx, dy, dpsi, _ = derivative(LateralState(0.0, 0.0, float(psi), bank), bank, p, wx, wy)
        ax, ay = -V * math.sin(psi) * dpsi, V * math.cos(psi) * dpsi
        radius = (dx**2 + dy**2) ** 1.5 / abs(dx * ay - dy * ax)
        track = math.atan2(dy, dx)
        formula = float(ground_turn_radius(np.array(track), V, bank, wx, wy))
        assert radius == pytest.approx(formula, rel=1e-6)
    assert float(ground_turn_radius(np.array(0.0), V, bank, 0.0, 0.0)) == pytest.approx(
        V**2 / (G * math.tan(bank)))


@pytest.mark.parametrize("wind", [(0.0, 0.0), (5.0, 8.66), (-10.0, 0.0)])
def test_primitives_end_on_the_lattice_with_their_direction_and_respect_the_radius(wind):
    h = 10.0
    bank = BANK_FRACTION * math.radians(30.0)

    def radius(th):
        return ground_turn_radius(th, V, bank, *wind)

    prims = primitives(h, radius)
    for k in range(NK):
        assert 3 <= len(prims[k]) <= 5  # straight, one or two shapes each side
        for p in prims[k]:
            end_x = p.px[-1] + 0.5 * p.ds[-1] * math.cos(p.theta[-1])
            end_y = p.py[-1] + 0.5 * p.ds[-1] * math.sin(p.theta[-1])
            assert end_x == pytest.approx(p.di * h, abs=0.05)
            assert end_y == pytest.approx(p.dj * h, abs=0.05)
            turn = (THETA[p.k_end] - THETA[k] + math.pi) % (2 * math.pi) - math.pi
            swept = float(np.sum(np.diff(p.theta)))
            assert swept == pytest.approx(turn, abs=math.radians(3.0))
            # the curvature at each sample never tighter than R_g of its own direction
            curv = np.abs(np.diff(p.theta)) / (0.5 * (p.ds[1:] + p.ds[:-1]))
            mid = 0.5 * (p.theta[1:] + p.theta[:-1])
            assert np.all(curv <= 1.0 / radius(mid) * 1.01)
    assert DIRS[0] == (1, 0)


def test_the_cost_to_go_prices_the_turn_a_point_mass_would_not():
    """Empty map, time only: facing the target the lattice's cost-to-go is the straight flight
    to the arrival circle; facing away it adds at least the time of a half turn at the
    guidance's radius. The field handed to the NLP caps that excess."""
    req = small(start=(50.0, 200.0), target=(350.0, 200.0))
    w = ObjectiveWeights(w_target=1.0, w_connectivity=0.0)
    lat = build_heading_lattice(req)
    r_arr = req.planner.arrival_radius_m
    goals = lat.goal_states(350.0, 200.0, r_arr)
    raw = dijkstra(lat.matrix(1.0, 0.0, True), indices=goals, min_only=True)
    node = lat.index(100.0, 200.0)
    toward, away = raw[node * NK + 0], raw[node * NK + DIRS.index((-1, 0))]
    assert toward == pytest.approx((250.0 - r_arr) / V, rel=0.03)
    R = float(ground_turn_radius(np.array(0.0), V, BANK_FRACTION * math.radians(30), 0, 0))
    assert away - toward >= 0.8 * math.pi * R / V
    f = HeadingField(req, w, keep_route=True)
    assert f.value is not None
    cap = EXCESS_CAP * f.loop_cost
    assert f.value_at(100.0, 200.0, 0.0) == pytest.approx(toward, rel=1e-5)
    assert f.value_at(100.0, 200.0, math.pi) == pytest.approx(
        min(away, float(f.value[node // lat.nx, node % lat.nx].min()) + cap), rel=1e-5)
    _ox, _oy, h = f.excess_patch(100.0, 200.0, 5, 1)
    assert float(h.min()) == 0.0 and float(h.max()) <= cap + 1e-4
    # smoothing (least over EXCESS_SMOOTH_NODES² nodes) keeps a broad penalty: facing away
    # still costs the turn-round everywhere around the point
    back = UNIFORM_HEADINGS // 2
    assert float(h[:, :, back].min()) >= 0.8 * min(away - toward, cap)


def test_flyable_envelope_is_not_below_the_heading_free_one_when_the_start_faces_away():
    """Starting with the target behind: the flyable shortest flight pays the turn, the
    heading-free lattice does not."""
    req = small(start=(400.0, 400.0), target=(250.0, 400.0))  # start heading 0°: away
    req.map.bounds = Bounds(x_min_m=0, x_max_m=800, y_min_m=0, y_max_m=800)
    fly = flyable_envelope(req)
    free = lower_envelope(req)
    R = float(ground_turn_radius(np.array(0.0), V, BANK_FRACTION * math.radians(30), 0, 0))
    assert fly.shortest_flight_s >= free.shortest_flight_s + 0.8 * math.pi * R / V - 1.0


def test_windy_turns_are_wider_downwind():
    req = small().model_copy(update={"wind": WindSpec(speed_m_s=10.0, towards_deg=0.0)})
    bank = BANK_FRACTION * math.radians(30.0)
    r = ground_turn_radius(np.array([0.0, math.pi]), V, bank, *req.wind.components_m_s)
    assert r[0] > 3.5 * r[1]  # (V + W)² / (V − W)² ≈ 6.3


def test_a_windy_mission_that_looped_on_the_heading_free_guidance_flies_straight_through():
    """Seed 15, 10 m/s at 60°, Step 1: with the point-mass cost-to-go and the local heading
    term the planner looped mid-route (85–228 s of flight where the flyable envelope's shortest
    path is ~39 s); pricing the heading with the lattice's excess it arrives without a loop
    (judged as the robustness benchmark judges: turning beyond the reference route's) and
    within 15 % of its reference objective."""
    from planners.robustness import GAP_GOAL, judge, reference
    from planners.scenarios import default_mission
    from planners.trajectory.offline import fly_offline
    from services.cli.plan_cmd import PAPER_WIND, STEPS, _with

    req = _with(default_mission(15), weights=STEPS[0], wind=PAPER_WIND, preset="skytether")
    req.planner.solve_budget_s = 5.0  # the flight, not this machine's load, is under test
    run = fly_offline(req)
    m = run.metrics
    shortest = flyable_envelope(req, n_weights=3).shortest_flight_s
    assert m.reached and m.nfz_incursions == 0
    assert m.flight_time_s < 2.0 * shortest  # the loops flew 85 s and more
    j = judge(req, m, run.psi, run.t, reference(req))
    assert not j.failures, j.failures
    assert j.gap <= GAP_GOAL and j.turn_excess_rad < 2 * math.pi, (j.gap, j.turn_excess_rad)


def fly_sweep_case(seed: int, step: int, windy: bool, wind: WindSpec | None = None):
    """One `benchmarks/sweep.py` case (or, with ``wind``, the same map and step in that wind)
    flown offline with a 5 s solve budget (so the figures do not depend on the machine's
    load): its metrics, the flyable envelope and the planner."""
    from planners.scenarios import default_mission
    from planners.trajectory.offline import fly_offline
    from planners.trajectory.planner import MissionPlanner
    from services.cli.plan_cmd import PAPER_WIND, STEPS, _with

    req = _with(default_mission(seed), weights=STEPS[step - 1],
                wind=wind or (PAPER_WIND if windy else WindSpec()), preset="skytether")
    req.planner.solve_budget_s = 5.0
    planner = MissionPlanner(req)
    m = fly_offline(req, planner=planner).metrics
    assert m.reached and m.nfz_incursions == 0
    return m, flyable_envelope(req), planner


def test_a_step3_mission_keeps_the_shortest_flyable_route():
    """Seed 18, no wind, Step 3: with the raw heading excess (single lattice states whose few
    primitives all run into a zone, ~12 s of excess next to 0) a warm solve jumped from the
    gap the lattice routes take to a parallel corridor: +2 % of flight and 49 s of
    disconnection instead of 31. The smoothed excess keeps the route."""
    m, env, _planner = fly_sweep_case(18, 3, windy=False)
    assert m.flight_time_s <= 1.02 * env.shortest_flight_s
    assert m.disconnection_time_s <= 1.15 * env.disconnection_at(m.flight_time_s)


def test_a_windy_mission_follows_the_flyable_corridor_not_the_heading_free_one():
    """Seed 18, 10 m/s at 60°, Step 1: the heading-free cost-to-go leads through a corridor
    whose downwind turns (R_g up to 250 m) the aircraft cannot fly along it: 25.8 s of
    disconnection, 18 % above the flyable envelope. The flyable V away from the target keeps
    it within 15 %."""
    m, env, _planner = fly_sweep_case(18, 1, windy=True)
    assert m.disconnection_time_s <= 1.15 * env.disconnection_at(m.flight_time_s)


def test_the_wind_margin_of_the_guidance_leaves_flyable_gaps_open_near_the_target():
    """Seed 1, 10 m/s at 60°, Step 2: the heading-free V that leads the last turn radii must
    leave open the diagonal gap the flyable lattice takes. With the guidance clearance at
    8 m + 1.5 s × wind (23 m) it closes it: 42.6 s of flight (+9.7 % over the lattice's shortest
    route, 38.81 s) and 25.3 s of disconnection (+5.6 % over the lattice envelope). At
    0.5 s × wind (13 m): 40.4 s (+4.2 %; +4.8 % over the least-time flight, 38.58 s) and 24.0 s
    (−1.5 %); at 0.25 s × wind (10.5 m, the default) the same."""
    m, env, _planner = fly_sweep_case(1, 2, windy=True)
    assert m.flight_time_s <= 1.07 * env.shortest_flight_s
    assert m.disconnection_time_s <= 1.03 * env.disconnection_at(m.flight_time_s)


def test_a_time_first_approach_passes_a_zone_beside_the_target_as_the_flyable_route_does():
    """Seed 15, 10 m/s at 60°, Step 3: the target has a zone 90 m from it that the flyable route
    passes 5.5 m from. A Dubins approach term (measured and rejected: docs/formulation.md,
    planner §2) kept the plan's line of sight to the target clear of the zone and swung it 35 m
    wide: 39.75 s of flight
    (+1.3 % over the lattice's shortest route, +2.2 % over the least-time flight, 38.88 s) and
    30.6 s of disconnection (+16 % over the lattice envelope). Without it, guidance wind margin
    0.5 s: 39.34 s (+0.2 %; +1.2 % over the least-time flight) and 30.1 s (+10.5 %); at the
    default 0.25 s: 39.38 s (+1.3 %) and 30.2 s (+11.1 %)."""
    m, env, _planner = fly_sweep_case(15, 3, windy=True)
    assert m.flight_time_s <= 1.015 * env.shortest_flight_s
    assert m.disconnection_time_s <= 1.15 * env.disconnection_at(m.flight_time_s)


def test_a_time_first_flight_stays_near_the_least_time_one_past_a_zone_before_the_target():
    """Seed 13, 10 m/s at 60°, Step 3: the least-time flight (38.69 s, 30.8 s disconnected)
    passes a zone 306 m before the target 7.0 m from its edge, inside a station's coverage.
    With the guidance clearance at 8 m + 0.5 s × wind the flight passes it 29.9 m off: 38.99 s
    and 34.0 s, 15.5 % above the envelope; at 0.25 s × wind (the default) 26.8 m off, 38.94 s
    and 33.3 s (+12.2 %)."""
    m, env, _planner = fly_sweep_case(13, 3, windy=True)
    assert m.flight_time_s <= 1.02 * env.shortest_flight_s
    assert m.disconnection_time_s <= 1.15 * env.disconnection_at(m.flight_time_s)


def test_a_crosswind_approach_does_not_circle_the_target():
    """Seed 6, 10 m/s towards 330°, Step 3 (a wind the sweep does not fly): with a Dubins
    approach term (rejected, docs/formulation.md planner §2) the approach circles beside the
    target, 152 s of flight (10.7 s outside the area) against a shortest flyable route of
    53.5 s; without it 53.4 s. That term loops four more of the 160 flights of that check
    (docs/benchmarks.md, "Approach term off")."""
    m, env, _planner = fly_sweep_case(6, 3, windy=True,
                                      wind=WindSpec(speed_m_s=10.0, towards_deg=330.0))
    assert m.flight_time_s <= 1.05 * env.shortest_flight_s
    assert m.outside_area_s == 0.0


@given(zx=st.floats(80.0, 320.0), zy=st.floats(80.0, 320.0), zr=st.floats(10.0, 60.0),
       wind=st.floats(0.0, 10.0), towards=st.floats(0.0, 360.0))
@settings(max_examples=8, deadline=None)
def test_no_lattice_edge_passes_through_an_inflated_zone_or_leaves_the_area(zx, zy, zr, wind,
                                                                            towards):
    """Every scored edge, rebuilt from its primitive, keeps its samples beyond r_zone + r_uav +
    margin (to the 2 m raster's rounding) and inside the area; edges near the zone exist."""
    # the request refuses zones near the start (50, 200) or the target (350, 200)
    assume(min(math.hypot(zx - 50.0, zy - 200.0), math.hypot(zx - 350.0, zy - 200.0))
           > zr + 40.0)
    req = small(zones=[(zx, zy, zr)]).model_copy(
        update={"wind": WindSpec(speed_m_s=wind, towards_deg=towards)})
    margin = 2.0
    lat = build_heading_lattice(req, margin_m=margin, bank_fraction=1.0)
    bank = math.radians(req.vehicle.bank_limit_deg)
    prims = primitives(lat.h, lambda th: ground_turn_radius(th, V, bank,
                                                             *req.wind.components_m_s))
    k = lat.src % NK
    n0, n1 = lat.src // NK, lat.dst // NK
    di = n1 % lat.nx - n0 % lat.nx
    dj = n1 // lat.nx - n0 // lat.nx
    x0, y0 = lat.xy(n0)
    keep_out = zr + req.vehicle.safety_radius_m + margin - math.sqrt(2.0)
    checked = 0
    for kk in range(NK):
        for p in prims[kk]:
            sel = (k == kk) & (di == p.di) & (dj == p.dj) & (lat.dst % NK == p.k_end)
            px = x0[sel][:, None] + p.px[None, :]
            py = y0[sel][:, None] + p.py[None, :]
            assert np.all(np.hypot(px - zx, py - zy) >= keep_out)
            b = req.map.bounds
            assert np.all((px >= b.x_min_m - 1) & (px <= b.x_max_m + 1)
                          & (py >= b.y_min_m - 1) & (py <= b.y_max_m + 1))
            checked += int(sel.sum())
    assert checked == lat.src.size  # every edge is one of the primitives
    near = np.hypot(x0 - zx, y0 - zy) < keep_out + 30.0
    assert near.any()
