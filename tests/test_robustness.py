"""Missions the robustness benchmark found flown badly, kept as mission-level regression cases,
and a property test over random geometry (planners/robustness.py, benchmarks/robustness.py).

Each case in tests/data/robustness/ is a MissionRequest that was flown badly by an earlier
planner ("before": its metrics then). Now it must be refused at admission naming ``start``
(and then no staying-inside flight is known) or flown: arriving, out of every zone, never
outside the area, without a loop beyond its reference route, and within 30 % of its reference
objective (within 15 % for a case whose "before" records the objective gap it had)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners.guidance import GuidanceInfeasible
from planners.robustness import (
    GAP_ALL,
    GAP_GOAL,
    judge,
    random_mission,
    reference,
    refusal_failures,
)
from planners.trajectory import MissionPlanner, fly_offline
from planners.trajectory.fallback import zones_clear
from planners.trajectory.options import offline_options, with_overrides
from schemas.mission import MissionRequest
from simulator.lateral import start_state

CASES = sorted((Path(__file__).parent / "data" / "robustness").glob("*.json"))


def fly_and_judge(req: MissionRequest, gap_bound: float = GAP_ALL) -> None:
    """Offline, as the benchmark flies: IPOPT bounded by its iteration cap, not by the wall
    clock, so the flight does not depend on the machine's load."""
    try:
        planner = MissionPlanner(req, offline_options(req.planner.preset))
    except GuidanceInfeasible as exc:
        assert str(exc).startswith(("start:", "planner.max_outage_s:")), str(exc)
        try:
            ref = reference(req)
        except GuidanceInfeasible:
            return
        assert not refusal_failures(str(exc), ref)
        return
    run = fly_offline(req, planner=planner)
    ref = reference(req)
    j = judge(req, run.metrics, run.psi, run.t, ref)
    assert not j.failures, (j.failures, run.metrics)
    assert j.gap <= gap_bound and j.turn_excess_rad <= 2 * math.pi, (j.gap, j.turn_excess_rad)


@pytest.mark.slow
@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_a_mission_flown_badly_before_is_now_flown_safely_or_refused(path: Path) -> None:
    case = json.loads(path.read_text())
    before = case["before"]
    assert (not before["reached"] or before["outside_area_s"] > 0
            or before["flight_time_s"] > 90 or before.get("gap", 0.0) > GAP_GOAL)  # it failed
    fly_and_judge(MissionRequest.model_validate(case["request"]),
                  gap_bound=GAP_GOAL if "gap" in before else GAP_ALL)


def test_a_chain_of_splices_near_the_edge_leaves_the_fallback_a_way_out() -> None:
    """Held-out seed 1000463: heading at the near edge, the NLP's horizons found no way out at
    their ends for 3 s and were spliced onto the plan in force 13 times in a row; the fallback
    then had no way out 9 m from the edge and the safe turn left the area for 8 s. Now every
    replan of the first 12 s keeps a certified way out: no safe turn, nothing outside."""
    case = json.loads((Path(__file__).parent / "data" / "splice_chain_near_the_edge.json")
                      .read_text())
    assert case["before"]["outside_area_s"] > 0
    req = MissionRequest.model_validate(case["request"])
    req.planner.time_limit_s = 12.0
    run = fly_offline(req, planner=MissionPlanner(req, offline_options("skytether")))
    assert run.metrics.outside_area_s == 0.0 and run.metrics.nfz_incursions == 0
    assert not [s.status for s in run.solves if "safe turn" in s.status]


@pytest.mark.slow
@given(seed=st.integers(10_000_000, 10_999_999))
@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_any_drawn_mission_is_refused_for_a_reason_or_flown_safely(seed: int) -> None:
    """Random geometry (the benchmark's generator, seeds outside its development and held-out
    ranges): refused naming the field, or flown safely within the bound."""
    fly_and_judge(random_mission(seed).request)


def test_a_failed_first_solve_turns_round_along_the_route_from_the_start_pose() -> None:
    """Development seed 146: heading south between zones, the route turns right (west) round a
    zone. When the first solve fails (here forced: one IPOPT iteration), the first plan is the
    pursuit of the lattice route from the start, which passes the plan check; the area escape
    the fallback took before turned left (east) into a 1.2 km detour (+56 %)."""
    case = json.loads((Path(__file__).parent / "data" / "turn_round_between_zones.json")
                      .read_text())
    req = MissionRequest.model_validate(case["request"])
    options = with_overrides(offline_options("skytether"), ["nlp.max_iter=1"])
    planner = MissionPlanner(req, options)
    first = planner.plan(start_state(req.start), 0.0)
    assert first.stats.fallback and "pursuit of the route from the start" in first.stats.status
    assert first.roll_cmd[:8].max() < 0.0  # a right turn from the start
    # round towards the west (ψ falls from -88°), where the area escape turned east
    assert first.states[-1, 2] < math.radians(req.start.heading_deg) - 0.5
    assert zones_clear(first.states[:, :2], req, tol_m=0.0)


@pytest.mark.slow
def test_the_turn_round_between_zones_is_flown_along_the_route() -> None:
    case = json.loads((Path(__file__).parent / "data" / "turn_round_between_zones.json")
                      .read_text())
    assert case["before"]["gap"] > GAP_ALL
    fly_and_judge(MissionRequest.model_validate(case["request"]))


@pytest.mark.slow
def test_the_pose_priced_route_candidate_keeps_a_connectivity_first_flight_in_coverage() -> None:
    """``RouteOptions.pose_priced`` (off in force, measured in docs/benchmarks.md): on seed 38
    (W_o1 = 0.1, 14 m/s of wind) the route candidate judged by its horizon flown on into the
    lattice keeps to the coverage the reference flies through, within 15 % of it."""
    req = random_mission(38).request
    options = with_overrides(offline_options("skytether"), ["route.pose_priced=true"])
    planner = MissionPlanner(req, options)
    run = fly_offline(req, planner=planner)
    j = judge(req, run.metrics, run.psi, run.t, reference(req))
    assert not j.failures, (j.failures, run.metrics)
    assert j.gap <= GAP_GOAL, j.gap
    assert planner.horizon.route_taken >= 1
