"""Physical validation and cost admission of the planner (services/planner/validation.py,
admission.py, planners/feasibility.py), and the airframe envelope of the schema: pure, fast."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.escape import lateral_params
from planners.feasibility import reach_time_lower_bound_s, time_limit_refusal
from planners.scenarios import default_mission
from schemas import MissionRequest
from schemas.common import MAX_REPLAN_PERIOD_S
from schemas.mission import (
    AIRSPEED_MAX_M_S,
    AIRSPEED_MIN_M_S,
    ENVELOPE_ALTITUDE_M,
    GTM_ALPHA_MAX_AIRSPEED_M_S,
    GTM_FIT_ALPHA_MAX_DEG,
    GTM_TRIM_AIRSPEED_M_S,
    level_turn_airspeed_min_m_s,
)
from services.planner.admission import AdmissionControl, AdmissionSettings
from services.planner.validation import (
    SKYTETHER_NODE_STEP_S,
    PlannerLimits,
    culled_zones,
    horizon_nodes,
    physical_error,
    planned_request,
)
from simulator.lateral import LateralState, rk4_step

BASE = json.loads(default_mission().model_dump_json())
LIMITS = PlannerLimits()


def doc(**paths: object) -> dict[str, object]:
    """The default mission with dotted paths replaced."""
    d = json.loads(json.dumps(BASE))
    for path, value in paths.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return d


# -- the airframe envelope (schemas/mission.py) against the GTM model -------------------------
def test_envelope_figures_are_the_gtm_models() -> None:
    """The mirrored figures are the simulator's: the trim airspeed, the fits' α limit reached
    at GTM_ALPHA_MAX_AIRSPEED_M_S in level flight, and the bank/altitude law of the bound."""
    from simulator.aircraft import GTM_AIRSPEED_RANGE_M_S, froude_scale
    from simulator.control.model import TRIM_AIRSPEED_M_S, trim
    from simulator.gtm import IALPHA, GtmParams

    p = GtmParams()
    assert math.isclose(GTM_TRIM_AIRSPEED_M_S, TRIM_AIRSPEED_M_S)
    assert math.isclose(AIRSPEED_MIN_M_S, GTM_AIRSPEED_RANGE_M_S[0] * 23.15 / TRIM_AIRSPEED_M_S)
    assert math.isclose(AIRSPEED_MAX_M_S, GTM_AIRSPEED_RANGE_M_S[1])
    level = trim(p, "plant", GTM_ALPHA_MAX_AIRSPEED_M_S, ENVELOPE_ALTITUDE_M)
    assert math.degrees(level.x[IALPHA]) == pytest.approx(GTM_FIT_ALPHA_MAX_DEG, abs=0.01)
    for bank, alt in ((30.0, 243.84), (45.0, 243.84), (60.0, 243.84), (45.0, 2000.0)):
        v = level_turn_airspeed_min_m_s(bank, alt)
        turn = trim(p, "plant", v, alt, phi_rad=math.radians(bank))
        assert math.degrees(turn.x[IALPHA]) == pytest.approx(GTM_FIT_ALPHA_MAX_DEG, abs=0.3)
    # the simulated airframe trims a level turn with throttle to spare across the envelope
    for v in (AIRSPEED_MIN_M_S, 23.15, 36.2, AIRSPEED_MAX_M_S):
        _lam, gtm_v = froude_scale(v)
        t = trim(p, "plant", gtm_v, ENVELOPE_ALTITUDE_M, phi_rad=math.radians(60.0))
        assert 0.0 < t.u[1] < 1.0
        assert math.degrees(t.x[IALPHA]) <= GTM_FIT_ALPHA_MAX_DEG + 0.3


@pytest.mark.parametrize(("paths", "field", "words"), [
    ({"vehicle__airspeed_m_s": 1e6}, "vehicle.airspeed_m_s", "flyable envelope"),
    ({"vehicle__airspeed_m_s": 12.0}, "vehicle.airspeed_m_s", "flyable envelope"),
    ({"vehicle__airspeed_m_s": 30.0, "vehicle__bank_limit_deg": 60.0}, "vehicle.airspeed_m_s",
     "level turn"),
    ({"altitude_m": 6000.0, "vehicle__bank_limit_deg": 60.0}, "altitude_m", "level turn"),
    ({"planner__replan_period_s": 0.0001}, "planner.replan_period_s", "node step"),
    ({"planner__replan_period_s": 0.6}, "planner.replan_period_s", "fresh"),
    ({"planner__solve_budget_s": 0.3}, "planner.solve_budget_s", "always be late"),
], ids=["airspeed 1e6", "airspeed 12", "30 m/s at 60 deg", "thin air", "replan 1e-4",
        "replan 0.6", "budget > period"])
def test_physically_impossible_requests_are_invalid_by_name(paths: dict[str, object],
                                                            field: str, words: str) -> None:
    from pydantic import ValidationError

    from schemas import first_error

    with pytest.raises(ValidationError) as info:
        MissionRequest.model_validate(doc(**paths))
    got, reason = first_error(info.value)
    assert got == field, reason
    assert words in reason
    assert MAX_REPLAN_PERIOD_S == 0.5


def test_the_envelope_admits_the_papers_aircraft_and_the_t2() -> None:
    for v in (17.0, 23.15, 41.156, 60.0):
        MissionRequest.model_validate(doc(vehicle__airspeed_m_s=v))


# -- the planner's physical validation ---------------------------------------------------------
def test_node_step_mirrors_the_skytether_nlp() -> None:
    from planners.trajectory.options import NlpOptions

    assert NlpOptions().node_step_s == SKYTETHER_NODE_STEP_S
    assert NlpOptions().horizon_factor == 1.0
    assert horizon_nodes(default_mission()) == (24, 0.25)


@pytest.mark.parametrize(("paths", "code", "field", "words"), [
    ({"map__bounds": {"x_min_m": -2000.0, "x_max_m": 3000.0, "y_min_m": -3000.0,
                      "y_max_m": 2000.0}}, "invalid_request", "map.bounds", "25.00 km²"),
    ({"planner__horizon_steps": 400, "planner__step_s": 0.1}, "invalid_request",
     "planner.horizon_steps", "160 nodes"),
    ({"planner__replan_period_s": 0.1, "planner__solve_budget_s": 0.1}, "invalid_request",
     "planner.replan_period_s",
     "node step 0.25"),
    ({"vehicle__bank_limit_deg": 2.0}, "infeasible", "vehicle.bank_limit_deg", "needs"),
    ({"wind": {"speed_m_s": 22.0, "towards_deg": 225.0}}, "infeasible",
     "planner.time_limit_s", "1093.7 s in 22 m/s of wind"),
    ({"planner__time_limit_s": 45.0}, "infeasible", "planner.time_limit_s", "54.3 s"),
    ({"start": {"x_m": 300.0, "y_m": -560.0, "heading_deg": 45.0}}, "infeasible", "start",
     "no-fly zone"),
], ids=["area", "horizon", "replan below the node step", "no room to turn", "headwind",
        "time limit", "start"])
def test_the_planner_refuses_what_it_cannot_fly_by_name(paths: dict[str, object], code: str,
                                                        field: str, words: str) -> None:
    err = physical_error(MissionRequest.model_validate(doc(**paths)), LIMITS)
    assert err is not None and err.code == code and err.field == field, err
    assert words in err.message, err.message


def test_ordinary_missions_pass_the_physical_validation() -> None:
    assert physical_error(default_mission(), LIMITS) is None
    windy = MissionRequest.model_validate(doc(wind={"speed_m_s": 10.0, "towards_deg": 60.0}))
    assert physical_error(windy, LIMITS) is None


def test_reach_bound_closed_forms() -> None:
    req = default_mission()
    d = math.hypot(req.target.x_m - req.start.x_m, req.target.y_m - req.start.y_m)
    r, v = req.planner.arrival_radius_m, req.vehicle.airspeed_m_s
    assert reach_time_lower_bound_s(req) == pytest.approx((d - r) / v)
    bearing = math.degrees(math.atan2(req.target.y_m - req.start.y_m,
                                      req.target.x_m - req.start.x_m))
    for towards, ground in ((bearing, v + 5.0), (bearing + 180.0, v - 5.0)):
        w = req.model_copy(update={"wind": req.wind.model_copy(
            update={"speed_m_s": 5.0, "towards_deg": towards})})
        assert reach_time_lower_bound_s(w) == pytest.approx((d - r) / ground, rel=1e-9)
    assert time_limit_refusal(54.0, req, "x") is None
    assert "planner.time_limit_s" in str(time_limit_refusal(400.0, req, "x"))


@settings(max_examples=12, deadline=None)
@given(wind=st.floats(0.0, 15.0), towards=st.floats(0.0, 360.0), seed=st.integers(0, 10**6))
def test_no_flight_reaches_the_target_before_the_reach_bound(wind: float, towards: float,
                                                             seed: int) -> None:
    """Random roll commands (eq. 24, 28 with wind) never enter the arrival disc before the
    bound: it is a lower bound whatever is flown."""
    req = MissionRequest.model_validate(doc(wind={"speed_m_s": wind, "towards_deg": towards}))
    bound = reach_time_lower_bound_s(req)
    p = lateral_params(req)
    wx, wy = req.wind.components_m_s
    rng = np.random.default_rng(seed)
    t = req.target
    for _ in range(3):
        s = LateralState(req.start.x_m, req.start.y_m, math.radians(req.start.heading_deg))
        cmd, k = 0.0, 0
        while (k + 1) * 0.1 < bound:
            if k % 20 == 0:
                cmd = float(rng.uniform(-p.bank_limit_rad, p.bank_limit_rad))
            s = rk4_step(s, cmd, 0.1, p, wx, wy)
            k += 1
            assert math.hypot(s.x_m - t.x_m, s.y_m - t.y_m) > req.planner.arrival_radius_m


def test_zones_that_cannot_matter_are_culled_for_the_solver() -> None:
    d = doc()
    zones = d["map"]["no_fly_zones"]  # type: ignore[index]
    z0 = dict(zones[0])
    extra = [dict(z0, id="same"), dict(z0, id="inner", radius_m=z0["radius_m"] / 2),
             {"id": "far", "x_m": 5000.0, "y_m": 5000.0, "radius_m": 10.0},
             {"id": "edge", "x_m": -60.0, "y_m": 0.0, "radius_m": 10.0}]
    d["map"]["no_fly_zones"] = [*zones, *extra]  # type: ignore[index]
    req = MissionRequest.model_validate(d)
    kept = {z.id for z in culled_zones(req, LIMITS)}
    assert kept == {z["id"] for z in zones} | {"edge"}
    assert planned_request(default_mission(), LIMITS) is not None
    assert planned_request(default_mission(), LIMITS).map == default_mission().map


# -- the cost ledger ---------------------------------------------------------------------------
def ledger(**kw: object) -> AdmissionControl:
    return AdmissionControl(AdmissionSettings(**kw))  # type: ignore[arg-type]


def quote(a: AdmissionControl, mid: str, req: MissionRequest | None = None) -> object:
    r = (req or default_mission()).model_copy(update={"mission_id": mid})
    return a.quote(r, horizon_nodes(r)[0])


def test_capacity_admits_by_cost_and_says_why_it_is_busy() -> None:
    a = ledger(workers=2)
    assert a.capacity() == 1.2
    n = 0
    while a.admit(quote(a, f"m{n}")) is None:  # type: ignore[arg-type]
        n += 1
    # a default mission (30 zones), before its own replans: (13 + 30 × 0.017) ms × 1.3 × 1.5
    # (headroom, probation) every 0.25 s
    each = (0.013 + 30 * 0.000017) * 1.3 * 1.5 / 0.25
    assert n == math.floor(1.2 / each) == 11 and a.admitted_cost() == pytest.approx(n * each)
    why = a.admit(quote(a, "one-more"))  # type: ignore[arg-type]
    assert why is not None and "capacity is 1.2 solver-s/s" in why
    a.release("m0")
    assert a.admit(quote(a, "one-more")) is None  # type: ignore[arg-type]


def test_the_capacity_follows_the_cpu_share_the_workers_get() -> None:
    """Replans of 20 ms of CPU that take 100 ms of wall time: the machine is busy with other
    work, and the planner admits that much less (not below a tenth)."""
    a = ledger()
    assert a.admit(quote(a, "m")) is None  # type: ignore[arg-type]
    for _ in range(200):
        a.observe_replan("m", 0.020, wall_s=0.100)
    assert a.cpu_share() == pytest.approx(0.2, abs=0.01)
    assert a.capacity() == pytest.approx(0.24, abs=0.01)
    assert a.configured_capacity() == 1.2


def test_late_telemetry_does_not_read_as_a_faster_fleet() -> None:
    """A ×1 vehicle whose first sample reaches the planner 0.4 s late, the rest on time."""
    a = ledger()
    assert a.admit(quote(a, "m")) is None  # type: ignore[arg-type]
    for k in range(200):
        a.observe_clock("m", 0.05 * (k + 1), 0.05 * k + (0.4 if k == 0 else 0.0))
    assert 0.95 < a.speed_of("m") < 1.15


def test_a_fleet_at_speed_k_makes_missions_k_times_dearer() -> None:
    a = ledger()
    assert a.admit(quote(a, "m")) is None  # type: ignore[arg-type]
    before = a.admitted_cost()
    for k in range(400):  # telemetry every 0.05 s of mission time, 4 times faster than the wall
        a.observe_clock("m", 0.05 * (k + 1), 0.0125 * k)
    assert a.speed_of("m") == pytest.approx(4.0, rel=1e-6)
    assert a.admitted_cost() == pytest.approx(4 * before)
    assert a.fleet_speed() == pytest.approx(4.0, rel=1e-6)
    assert quote(a, "next").speed == pytest.approx(4.0, rel=1e-6)  # type: ignore[attr-defined]


def test_a_late_mission_within_the_planners_capacity_degrades_but_flies_on() -> None:
    """Replans late on a busy machine (or dearer near the target) stretch the mission's replan
    period; while all missions together measure under the capacity it is never failed."""
    a = ledger(calibrate_solves=4)
    assert a.admit(quote(a, "m")) is None  # type: ignore[arg-type]
    for _ in range(4):
        a.observe_replan("m", 0.010)
    verdicts = [a.observe_replan("m", 0.040, wall_window_s=0.010).verdict for _ in range(60)]
    assert "degraded" in verdicts and "failed" not in verdicts
    assert a.cost("m").period_s == 0.5  # type: ignore[union-attr]


def test_budgets_follow_the_first_replans_and_overruns_degrade_then_fail_alone() -> None:
    a = ledger(capacity_s_per_s=0.3, calibrate_solves=4)
    assert a.admit(quote(a, "cheap")) is None  # type: ignore[arg-type]
    assert a.admit(quote(a, "dear")) is None  # type: ignore[arg-type]
    prior = 0.013 + 30 * 0.000017
    for _ in range(4):
        a.observe_replan("cheap", 0.008)
        a.observe_replan("dear", 0.010)
    # the budget is set from the first replans, not below the prior (the straight first leg)
    assert a.cost("cheap").budget_job_s == pytest.approx(prior * 1.3)  # type: ignore[union-attr]
    # the planner's prior follows what its missions measured against it
    ratio = 0.7 * (0.008 / prior) + 0.3 * (0.010 / prior)
    assert a.predict_job_s(default_mission(), 24) == pytest.approx(prior * ratio)
    verdicts = [a.observe_replan("dear", 0.200).verdict for _ in range(60)]
    assert "grown" in verdicts or "degraded" in verdicts
    assert verdicts[-1] == "failed" and a.cost("dear").period_s == 0.5  # type: ignore[union-attr]
    assert a.observe_replan("cheap", 0.008).verdict == "ok"  # the other one is untouched
    assert a.cost("cheap").period_s == 0.25  # type: ignore[union-attr]
