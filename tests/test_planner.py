"""planners.trajectory: dynamics, receding horizon, fallback, presets (docs/formulation.md,
planner §1–4a)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners.ahp import ahp_weights
from planners.casadi_model import rk4
from planners.guidance import GuidanceInfeasible
from planners.scenarios import generate_map
from planners.trajectory import MissionPlanner, fly_offline
from schemas.mission import (
    Bounds,
    MissionMap,
    MissionRequest,
    NoFlyZone,
    ObjectiveWeights,
    PlannerSettings,
    Point2,
    StartPose,
    WindSpec,
)
from simulator.lateral import G, LateralState

V = 23.15
SMALL = Bounds(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=500)
PROPERTY = Bounds(x_min_m=0, x_max_m=700, y_min_m=0, y_max_m=700)
"""Property maps: 700 m across, room for the 95 m turn radius (on 500 m maps hypothesis found
seed 137, W_o1 = 0.25, heading 17° missing the target within 60 s; see the report)."""


def small_request(zones=(), *, target=(430.0, 250.0), start=(40.0, 250.0), heading=0.0,
                  seed=None, weights=(0.5, 0.5), wind=None, preset="skytether",
                  time_limit=60.0, bounds=SMALL) -> MissionRequest:
    st_pose = StartPose(x_m=start[0], y_m=start[1], heading_deg=heading)
    tgt = Point2(x_m=target[0], y_m=target[1])
    if seed is not None:
        mp = generate_map(seed, bounds=bounds, n_stations=8, n_zones=8, keep_clear=(st_pose, tgt))
    else:
        mp = MissionMap(bounds=bounds, no_fly_zones=[
            NoFlyZone(id=f"z{i}", x_m=x, y_m=y, radius_m=r) for i, (x, y, r) in enumerate(zones)])
    return MissionRequest(
        mission_id="t", vehicle_id="v", start=st_pose, target=tgt, map=mp,
        weights=ObjectiveWeights(w_target=weights[0], w_connectivity=weights[1]),
        wind=wind or WindSpec(),
        planner=PlannerSettings(preset=preset, time_limit_s=time_limit),
    )


def test_ahp_table1_gives_the_papers_weights():
    w = ahp_weights(9.0)
    assert w.w_target == pytest.approx(0.9) and w.w_connectivity == pytest.approx(0.1)


@pytest.mark.parametrize("phi_deg", [10.0, -30.0])
def test_rk4_constant_bank_is_the_closed_form_circle(phi_deg):
    """φ = φ_cmd held: a circle of radius v²/(g tan φ) about the closed-form centre."""
    phi = math.radians(phi_deg)
    xs = [ca.DM([0.0, 0.0, 0.3, phi])]
    sx = ca.SX.sym("x", 4)
    step = ca.Function("s", [sx], [rk4(sx, phi, 0.05, V, 0.76, ca.DM([0.0, 0.0]))])
    for _ in range(400):
        xs.append(step(xs[-1]))
    R = V**2 / (G * math.tan(phi))  # signed: positive turns left
    cx, cy = -R * math.sin(0.3), R * math.cos(0.3)
    for k in (100, 250, 400):
        s = np.asarray(xs[k]).ravel()
        assert math.hypot(s[0] - cx, s[1] - cy) == pytest.approx(abs(R), abs=1e-4)
        omega = G * math.tan(phi) / V
        assert s[2] == pytest.approx(0.3 + omega * 0.05 * k, abs=1e-9)


def test_straight_line_through_a_zone_goes_round_it():
    req = small_request(zones=[(235.0, 250.0, 25.0)], weights=(0.99, 0.01))
    run = fly_offline(req)
    m = run.metrics
    assert m.reached and m.nfz_incursions == 0
    assert m.min_nfz_clearance_m is not None and m.min_nfz_clearance_m >= 0.0
    d = np.hypot(run.x - 235.0, run.y - 250.0)
    assert d.min() >= 25.0 + req.vehicle.safety_radius_m
    assert m.flight_time_s > (390.0 - 15.0) / V  # longer than the blocked straight line


def test_target_ringed_by_zones_is_a_clear_error_not_an_incursion():
    ring = [(430.0 + 45 * math.cos(a), 250.0 + 45 * math.sin(a), 14.0)
            for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    with pytest.raises(GuidanceInfeasible, match="no route"):
        MissionPlanner(small_request(zones=ring))
    out = subprocess.run(
        [sys.executable, "-m", "services.cli.main", "plan", "--weights", "0.1,0.8"],
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert out.stderr.strip().count("\n") == 0 and "w_connectivity" in out.stderr


def test_solver_failure_falls_back_counted_and_safe():
    """Iteration limit 1: every solve fails; the commands stay defined and the run stays out
    of the zones (shifted solution, then the best constant turn)."""
    from planners.trajectory.options import NlpOptions, SkytetherOptions

    req = small_request(zones=[(235.0, 250.0, 25.0)], time_limit=20.0)
    planner = MissionPlanner(req, SkytetherOptions(nlp=NlpOptions(max_iter=1)))
    run = fly_offline(req, planner=planner)
    assert run.metrics.fallbacks == run.metrics.solves > 0
    assert planner.fallbacks_total == run.metrics.fallbacks
    assert all(s.fallback for s in run.solves)
    assert np.all(np.isfinite(run.roll_cmd))
    assert np.all(np.abs(run.roll_cmd) <= math.radians(30.0) + 1e-12)
    assert run.metrics.nfz_incursions == 0
    last = planner.last
    assert last is not None
    assert math.isfinite(last.roll_cmd_rad(last.end_s + 100.0))
    assert abs(last.roll_cmd_rad(last.end_s + 100.0)) == pytest.approx(math.radians(30.0))


def test_an_offline_flight_does_not_depend_on_the_solve_budget_but_the_service_does():
    """Offline (``NlpOptions.realtime`` False, what ``fly_offline`` and ``skytether plan`` use)
    the iteration cap alone bounds a solve: a 0.1 ms budget flies exactly what the default
    budget flies. In real time (the planner service) the same budget stops every solve."""
    from planners.trajectory.options import NlpOptions, SkytetherOptions

    req = small_request(zones=[(235.0, 250.0, 25.0)], time_limit=30.0)
    tight = req.model_copy(deep=True)
    tight.planner.solve_budget_s = 1e-4
    a, b = fly_offline(req), fly_offline(tight)
    assert a.metrics.reached and a.metrics.fallbacks == b.metrics.fallbacks == 0
    assert np.array_equal(a.x, b.x) and np.array_equal(a.roll_cmd, b.roll_cmd)
    service = MissionPlanner(tight, SkytetherOptions(nlp=NlpOptions(realtime=True)))
    out = service.plan(LateralState(req.start.x_m, req.start.y_m,
                                    math.radians(req.start.heading_deg)), 0.0)
    assert out.stats.fallback and "Time" in out.stats.status


def test_missions_on_one_map_share_one_built_nlp_and_each_flies_its_own_target():
    """The NLP is built once per map and horizon: the target is a parameter, so two
    missions on one map with different targets and starts use one solver and both arrive."""
    from planners.trajectory.horizon_nlp import nlp_key
    from planners.trajectory.options import NlpOptions

    a = small_request(zones=[(235.0, 250.0, 25.0)], target=(430.0, 250.0))
    b = small_request(zones=[(235.0, 250.0, 25.0)], target=(420.0, 420.0), start=(60.0, 80.0),
                      heading=45.0)
    b.map = a.map
    pa, pb = MissionPlanner(a), MissionPlanner(b)
    assert pa.horizon.nlp is pb.horizon.nlp  # type: ignore[attr-defined]
    other = small_request(zones=[(235.0, 250.0, 25.0)], wind=WindSpec(speed_m_s=6.0))
    o = NlpOptions()
    assert nlp_key(other, o) != nlp_key(a, o)  # the wind class sizes the reachable patch
    assert nlp_key(a, NlpOptions(rate_weight=0.03)) != nlp_key(a, o)  # every option keys it
    for req, planner in ((a, pa), (b, pb)):
        m = fly_offline(req, planner=planner).metrics
        assert m.reached and m.nfz_incursions == 0


def test_fallback_rechecks_the_shifted_plan_from_the_measured_state():
    """A solver failure with the aircraft off its last plan: the shifted previous commands,
    flown from where the aircraft really is, would enter the zone, so the fallback is a
    certified continuation or the safe turn instead; whichever is chosen, its rollout from the
    measured state clears every zone."""
    from planners.trajectory.fallback import rollout, zones_clear

    # the target far away: near it a failed solve is answered by a capture (test_capture.py)
    wide = Bounds(x_min_m=0, x_max_m=1000, y_min_m=0, y_max_m=500)
    req = small_request(zones=[(235.0, 250.0, 25.0)], weights=(0.99, 0.01), start=(120.0, 250.0),
                        target=(900.0, 250.0), bounds=wide)
    planner = MissionPlanner(req)
    first = planner.plan(LateralState(req.start.x_m, req.start.y_m, 0.0), 0.0)
    assert not first.stats.fallback

    def broken(*_a, **_k):
        raise RuntimeError("injected evaluation error")

    planner.horizon.solve = broken  # type: ignore[method-assign]
    t = 1.0
    k = round(t / first.dt_s)
    node = first.states[k]
    unsafe = None
    for dy in np.arange(-60.0, 61.0, 5.0):
        s = LateralState(float(node[0]), float(node[1] + dy), float(node[2]), float(node[3]))
        fine: list[tuple[float, float]] = []
        rollout(s, first.roll_cmd[k:], first.dt_s, req, fine)
        if not zones_clear(np.array(fine), req, tol_m=0.0):
            unsafe = s
            break
    assert unsafe is not None  # some drift makes the old commands unsafe
    out = planner.plan(unsafe, t)
    assert out.stats.fallback and "shifted previous solution" not in out.stats.status
    assert "certified continuation" in out.stats.status or "safe turn" in out.stats.status
    fine = []
    rollout(unsafe, out.roll_cmd, out.dt_s, req, fine)
    assert zones_clear(np.array(fine), req, tol_m=0.0)
    # on its own path the shifted plan is still the fallback of choice
    planner.last = first
    out2 = planner.plan(LateralState(*map(float, first.states[k])), t)
    assert "shifted previous solution" in out2.stats.status


def test_a_plan_that_ends_with_no_way_out_of_a_zone_is_not_flown():
    """Recursive safety (`paper` preset): a solver answer whose 6 s rollout is clear but ends
    56 m short of a zone, heading at it (no turn avoids it from there), is rejected for the
    fallback; the same answer with the zone 200 m farther is flown."""
    from planners.trajectory.base import HorizonSolution
    from planners.trajectory.fallback import rollout, zones_clear

    start = LateralState(40.0, 250.0, 0.0)  # heading East: the 6 s horizon ends at x ≈ 179 m
    for zone_x, rejected in ((270.0, True), (470.0, False)):
        req = small_request(zones=[(zone_x, 250.0, 30.0)], target=(650.0, 250.0),
                            bounds=PROPERTY, preset="paper")
        planner = MissionPlanner(req)
        dt, n = planner.dt_s, planner.horizon.M
        cmds = np.zeros(n)
        answer = HorizonSolution(states=rollout(start, cmds, dt, req), roll_cmd=cmds, dt_s=dt,
                                 status="Solve_Succeeded", success=True, iterations=3,
                                 solve_ms=1.0, objective=0.0)
        planner.horizon.solve = lambda *_a, _r=answer, **_k: _r  # type: ignore[method-assign]
        fine: list[tuple[float, float]] = []
        rollout(start, cmds, dt, req, fine)
        assert zones_clear(np.array(fine), req, tol_m=0.0)  # the horizon itself is clear
        out = planner.plan(start, 0.0)
        assert out.stats.fallback is rejected, zone_x
        fine = []
        rollout(start, out.roll_cmd, out.dt_s, req, fine)
        assert zones_clear(np.array(fine), req, tol_m=0.0)


def test_a_solved_plan_without_a_way_out_is_flown_one_period_then_along_the_plan_in_force():
    """`skytether`: a solver answer whose horizon stays inside the area but ends heading at the
    east edge too close to turn back has no way out. With a certified plan in force it is
    flown for one replan period and then along that plan (the splice), and the whole of what
    is flown passes the plan check; with no plan in force the same answer is a fallback."""
    from planners.trajectory.base import HorizonSolution
    from planners.trajectory.fallback import rollout
    from planners.trajectory.planner import NO_WAY_OUT

    wide = Bounds(x_min_m=0, x_max_m=1000, y_min_m=0, y_max_m=500)
    req = small_request(start=(835.0, 250.0), heading=0.0, target=(200.0, 250.0), bounds=wide)
    planner = MissionPlanner(req)
    s0 = LateralState(req.start.x_m, req.start.y_m, 0.0)
    first = planner.plan(s0, 0.0)
    assert not first.stats.fallback
    dt, n = planner.dt_s, planner.horizon.M
    s1 = LateralState(*map(float, first.states[1]))
    straight = np.zeros(n)
    ahead = rollout(s1, straight, dt, req)
    answer = HorizonSolution(states=ahead, roll_cmd=straight, dt_s=dt, status="Solve_Succeeded",
                             success=True, iterations=3, solve_ms=1.0, objective=0.0)
    assert planner._check(s1, straight, dt, 0.0, 0.0)[1] == NO_WAY_OUT  # inside, no way out
    planner.horizon.solve = lambda *_a, **_k: answer  # type: ignore[method-assign]
    out = planner.plan(s1, dt)
    assert not out.stats.fallback and out.spliced and planner.spliced == 1
    assert out.roll_cmd[0] == 0.0 and np.allclose(out.roll_cmd[1:n - 1], [
        first.roll_cmd_rad(dt + k * dt) for k in range(1, n - 1)])
    assert planner._check(s1, out.roll_cmd, dt, 0.0, 0.0)[1] is None
    # no plan in force to fall back on: the same answer is not flown
    planner.last = None
    assert planner.plan(s1, dt).stats.fallback


def test_a_shifted_plan_carries_the_continuation_that_made_its_way_out():
    """`skytether`: a passing plan keeps the certified continuation beyond its end; shifted by
    a period it is the plan's remaining commands, then that continuation, and the rest of the
    continuation is what the shifted plan may show as its way out."""
    wide = Bounds(x_min_m=0, x_max_m=1000, y_min_m=0, y_max_m=500)
    req = small_request(start=(300.0, 250.0), heading=0.0, target=(900.0, 250.0), bounds=wide)
    planner = MissionPlanner(req)
    first = planner.plan(LateralState(req.start.x_m, req.start.y_m, 0.0), 0.0)
    n, dt = planner.horizon.M, planner.dt_s
    assert not first.stats.fallback and first.tail_cmd is not None and first.tail_cmd.size >= n
    shifted = planner._shifted(first, LateralState(*map(float, first.states[1])), dt, n)
    assert shifted is not None
    cmds, known = shifted
    assert np.array_equal(cmds[: n - 1], first.roll_cmd[1:])
    assert cmds[n - 1] == first.tail_cmd[0]
    assert known is not None and np.array_equal(known, first.tail_cmd[1:])
    # flown from where the aircraft is, the shifted plan passes the check it would be flown by
    assert planner._check(LateralState(*map(float, first.states[1])), cmds, dt, 0.0, 0.0,
                          known=known)[1] is None


def test_a_start_heading_into_a_zone_it_cannot_avoid_is_refused_by_name():
    """22 m from a 15 m zone (r_uav 5 m), heading at it: every turn enters it within a second,
    so the planner refuses the mission naming ``start`` instead of flying into the zone."""
    from planners.escape import check_start_escape, start_escape_clearance

    bad = small_request(zones=[(250.0, 250.0, 15.0)], start=(228.0, 250.0), heading=0.0)
    assert start_escape_clearance(bad) < 0
    with pytest.raises(GuidanceInfeasible, match=r"^start: every turn"):
        MissionPlanner(bad)
    ok = small_request(zones=[(250.0, 250.0, 15.0)], start=(228.0, 250.0), heading=180.0)
    assert check_start_escape(ok) is None and start_escape_clearance(ok) > 0


def test_plan_outcome_api():
    req = small_request(seed=3)
    planner = MissionPlanner(req)
    s = LateralState(req.start.x_m, req.start.y_m, 0.0)
    out = planner.plan(s, 2.0)
    assert out.horizon[0].t_s == 2.0 and out.horizon[0].x_m == req.start.x_m
    assert len(out.horizon) == out.roll_cmd.size + 1
    ts = [h.t_s for h in out.horizon]
    assert np.allclose(np.diff(ts), out.dt_s)
    assert out.roll_cmd_rad(2.0) == pytest.approx(math.radians(out.horizon[0].roll_cmd_deg))
    assert not out.stats.fallback and out.stats.solve_ms > 0
    assert not planner.arrived(s)
    assert planner.arrived(LateralState(req.target.x_m + 10.0, req.target.y_m, 0.0))


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), w=st.floats(0.05, 0.95),
       wind=st.tuples(st.floats(0.0, 8.0), st.floats(-180.0, 180.0)),
       heading=st.floats(-180.0, 180.0))
def test_property_small_maps_arrive_without_incursion(seed, w, wind, heading):
    """80 m from the west edge, any heading: refused naming ``start`` where no turn keeps the
    aircraft inside (heading at the edge), otherwise flown to the target without an incursion
    and without leaving the area."""
    req = small_request(seed=seed, weights=(w, 1 - w), heading=heading, bounds=PROPERTY,
                        start=(80.0, 350.0), target=(620.0, 350.0), time_limit=90.0,
                        wind=WindSpec(speed_m_s=wind[0], towards_deg=wind[1]))
    try:
        planner = MissionPlanner(req)
    except GuidanceInfeasible as exc:
        assert str(exc).startswith("start:") and abs(abs(heading) - 180.0) < 90.0
        return
    run = fly_offline(req, planner=planner)
    m = run.metrics
    assert m.nfz_incursions == 0 and m.outside_area_s == 0.0
    assert m.reached, m
    assert np.all(np.isfinite(run.roll_cmd))


def test_paper_preset_builds_and_flies_a_short_mission():
    req = small_request(preset="paper", weights=(0.99, 0.01), target=(300.0, 330.0),
                        time_limit=40.0)
    req.planner.solve_budget_s = 2.0
    run = fly_offline(req)
    assert run.metrics.nfz_incursions == 0
    assert run.metrics.reached
    assert len(run.solves) >= 10


def test_default_mission_via_cli_json():
    out = subprocess.run([sys.executable, "-m", "services.cli.main", "plan", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout)
    assert set(m) == {"reached", "flight_time_s", "disconnection_time_s", "longest_outage_s",
                      "path_length_m", "min_nfz_clearance_m", "nfz_incursions", "solves",
                      "solve_ms", "fallbacks", "outside_area_s"}
    assert m["reached"] and m["nfz_incursions"] == 0 and m["outside_area_s"] == 0.0
    straight = (math.hypot(900.0, 900.0) - 15.0) / V
    assert straight < m["flight_time_s"] < 1.25 * straight
    assert m["disconnection_time_s"] < m["flight_time_s"]


def test_dubins_to_point_closed_forms():
    """Turn, then straight; a point inside the turning circle goes round the opposite one."""
    from planners.dubins import dubins_to_point

    R = 95.0

    def d(f: float, left: float) -> float:
        return float(dubins_to_point(np.array(f), np.array(left), R))

    assert d(500.0, 0.0) == pytest.approx(500.0)
    assert d(R, R) == pytest.approx(0.5 * math.pi * R)  # a quarter circle
    assert d(R, -R) == pytest.approx(0.5 * math.pi * R)  # mirrored
    assert d(0.0, 2 * R) == pytest.approx(math.pi * R)  # a half circle
    assert d(-500.0, 0.0) > 500.0 + math.pi * R  # behind: turn round first
    assert d(0.0, 10.0) > 1.8 * math.pi * R  # abeam inside the circle: a loop


def test_zone_slots_keep_their_zone_while_it_stays_among_the_nearest():
    """The K zone slots are parameters of one built NLP whose warm start carries multipliers per
    slot: a zone keeps its slot while it stays among the K nearest reachable zones, a new zone
    takes a free slot (reported as changed), and empty slots lie far away."""
    from planners.trajectory.horizon_nlp import FAR
    from planners.trajectory.options import NlpOptions

    ZONE_SLOTS = NlpOptions().zone_slots

    zones = [(60.0 + 40.0 * i, 130.0 + 240.0 * (i % 2), 12.0) for i in range(11)]
    req = small_request(zones=zones, bounds=SMALL)
    hz = MissionPlanner(req).horizon
    r_pad = req.vehicle.safety_radius_m
    before: list[int] = [-1] * ZONE_SLOTS
    seen_change = 0
    for x in np.linspace(40.0, 460.0, 43):
        rows, changed = hz.zone_slots(float(x), 250.0)  # type: ignore[attr-defined]
        slots = list(hz._slot_zone)  # type: ignore[attr-defined]
        gaps = sorted((math.hypot(zx - x, zy - 250.0) - zr - r_pad - 1.0, i)
                      for i, (zx, zy, zr) in enumerate(zones))
        reach = hz.nlp.reach_m  # type: ignore[attr-defined]
        want = set([i for g, i in gaps if g <= reach][:ZONE_SLOTS])  # gaps: nearest first
        assert {i for i in slots if i >= 0} == want
        for j, i in enumerate(slots):
            if i >= 0:
                assert rows[0, j] == zones[i][0] and rows[1, j] == zones[i][1]
                if before[j] >= 0 and before[j] in want:
                    assert i == before[j]  # kept its slot
            else:
                assert rows[0, j] == FAR
        assert changed == [j for j in range(ZONE_SLOTS) if slots[j] != before[j]]
        seen_change += len(changed)
        before = slots
    assert seen_change > ZONE_SLOTS  # zones came and went along the way


def test_a_solve_is_skipped_only_while_the_aircraft_is_on_its_plan():
    """Event-triggered replanning (ReplanOptions.skip_on_plan): on the plan, with enough of it
    left and far from the target, every other solve is skipped; a drift of 5 m, or a skip just
    taken, makes the next one due."""
    from planners.trajectory.options import ReplanOptions, SkytetherOptions

    req = small_request(zones=[(235.0, 250.0, 25.0)], target=(430.0, 450.0), start=(40.0, 60.0),
                        heading=45.0)
    planner = MissionPlanner(req, SkytetherOptions(replan=ReplanOptions(skip_on_plan=True)))
    s = LateralState(req.start.x_m, req.start.y_m, math.radians(45.0))
    first = planner.plan(s, 0.0)
    k = 1
    on = LateralState(*map(float, first.states[k]))
    assert planner.on_plan(on, first.t0_s + k * first.dt_s)
    assert not planner.on_plan(on, first.t0_s + k * first.dt_s)  # at most one skip in a row
    planner.plan(on, first.t0_s + k * first.dt_s)
    nxt = planner.last
    assert nxt is not None
    off = LateralState(float(nxt.states[1][0]) + 5.0, float(nxt.states[1][1]),
                       float(nxt.states[1][2]), float(nxt.states[1][3]))
    assert not planner.on_plan(off, nxt.t0_s + nxt.dt_s)
    run = fly_offline(req, planner=MissionPlanner(
        req, SkytetherOptions(replan=ReplanOptions(skip_on_plan=True))))
    m = run.metrics
    assert m.reached and m.nfz_incursions == 0 and m.outside_area_s == 0.0
    assert 0 < m.solves < round(m.flight_time_s / req.planner.replan_period_s)
