"""LQR and MPC (simulator/control) on the GTM plant model: the step goals as tests
(docs/formulation.md, longitudinal §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simulator.control.experiments import experiment, metrics, run, scenario
from simulator.control.limits import Limits
from simulator.control.lqr import LqrController
from simulator.control.model import linear_model, trim
from simulator.control.mpc import MpcController
from simulator.gtm import GtmParams, PlantFloat, sensed_state

P = GtmParams()
LIN = linear_model(P, "plant")
TP = trim(P, "plant")


@pytest.fixture(scope="module")
def step_metrics() -> dict[str, dict]:
    return {c: metrics(tr) for c, tr in experiment("step").items()}


def test_lqr_gain_solves_the_care() -> None:
    c = LqrController(LIN)
    A, B, Q, R, Pm = LIN.A, LIN.B, c.Q, c.R, c.P
    care = A.T @ Pm + Pm @ A - Pm @ B @ np.linalg.solve(R, B.T) @ Pm + Q
    assert np.max(np.abs(care)) < 1e-8 * max(1.0, np.max(np.abs(Q)))
    np.testing.assert_allclose(c.K, np.linalg.solve(R, B.T @ Pm), rtol=1e-12)
    assert np.all(np.linalg.eigvals(Pm) > 0)
    assert np.max(np.linalg.eigvals(A - B @ c.K).real) < 0  # eq. (17) stabilizes
    assert np.max(np.abs(np.linalg.eigvals(LIN.Ad - LIN.Bd @ c.K))) < 1  # also sampled at Ts


def test_lqr_feedforward_reaches_the_reference_on_its_own_model() -> None:
    c = LqrController(LIN, limits=Limits(elevator_rate_rad_s=1e3, throttle_rate_s=1e3))
    x = LIN.x_trim.copy()
    ref = LIN.C @ LIN.x_trim + np.array([1.0, math.radians(1.0)])
    for _ in range(600):
        u = c.step(x, ref)
        x = LIN.x_trim + LIN.Ad @ (x - LIN.x_trim) + LIN.Bd @ (u - LIN.u_trim)
    np.testing.assert_allclose(LIN.C @ x, ref, atol=1e-6)


def test_mpc_is_offset_free_on_its_model_with_a_constant_input_disturbance() -> None:
    c = MpcController(LIN)
    d = np.array([math.radians(0.5), -0.03])  # an unknown elevator bias and throttle loss
    x = LIN.x_trim.copy()
    ref = LIN.C @ LIN.x_trim + np.array([1.0, math.radians(1.0)])
    for _ in range(800):
        u = c.step(x, ref)
        x = LIN.x_trim + LIN.Ad @ (x - LIN.x_trim) + LIN.Bd @ (u - LIN.u_trim + d)
    np.testing.assert_allclose(LIN.C @ x, ref, atol=1e-6)
    np.testing.assert_allclose(c.d_hat, d, atol=1e-6)


def test_state_disturbance_model_is_offset_free_under_model_mismatch() -> None:
    """Controllers linearized on the paper's design model fly the plant: the 5-state disturbance
    removes the offset the 2-input disturbance model leaves (the plant's thrust curve differs)."""
    design = linear_model(P, "design")
    sc = scenario("step")
    sse = {}
    for dm in ("input", "state"):
        tr = run(MpcController(design, disturbance_model=dm), sc, P, TP, design.dt_s)  # type: ignore[arg-type]
        sse[dm] = abs(metrics(tr)["V"]["steady_state_error"])
    assert sse["state"] < 1e-3 < 0.05 < sse["input"]


def test_mpc_step_meets_the_goals(step_metrics: dict[str, dict]) -> None:
    """Goals on the plant model (docs/formulation.md, longitudinal §3): V settles ≤ 2.0 s,
    θ ≤ 4.5 s, overshoot ≤ 2 %."""
    m = step_metrics["mpc"]
    assert m["V"]["settling_s"] is not None and m["V"]["settling_s"] <= 2.0
    assert m["theta"]["settling_s"] is not None and m["theta"]["settling_s"] <= 4.5
    assert m["V"]["overshoot_pct"] <= 2.0
    assert m["theta"]["overshoot_pct"] <= 2.0
    assert m["constraint_violations"] == 0
    assert abs(m["V"]["steady_state_error"]) < 0.01
    assert abs(m["theta"]["steady_state_error"]) < 0.01  # degrees


def test_mpc_beats_lqr_on_the_step(step_metrics: dict[str, dict]) -> None:
    mpc, lqr = step_metrics["mpc"], step_metrics["lqr"]
    for ch in ("V", "theta"):
        assert mpc[ch]["settling_s"] < lqr[ch]["settling_s"]
        assert mpc[ch]["rms_error"] < lqr[ch]["rms_error"]
    assert lqr["input_violations"] > 0  # its raw command needed the limiter; the MPC's never


def test_mpc_rejects_steady_wind_without_offset_and_lqr_does_not() -> None:
    m = {c: metrics(tr) for c, tr in experiment("wind").items()}
    assert m["mpc"]["V"]["steady_state_error"] < 0.01
    assert m["mpc"]["V"]["steady_state_error"] < m["lqr"]["V"]["steady_state_error"]
    assert m["mpc"]["V"]["settling_s"] is not None
    assert m["mpc"]["constraint_violations"] == 0


def test_sine_tracking_mpc_lags_less_than_lqr() -> None:
    m = {c: metrics(tr) for c, tr in experiment("sine").items()}
    assert m["mpc"]["V"]["phase_lag_deg"] < m["lqr"]["V"]["phase_lag_deg"]
    assert m["mpc"]["V"]["rms_error"] < m["lqr"]["V"]["rms_error"]
    assert m["mpc"]["theta"]["rms_error"] < m["lqr"]["theta"]["rms_error"]


def test_gust_run_is_seeded() -> None:
    a = experiment("gust", ("mpc",), seed=3)["mpc"]
    b = experiment("gust", ("mpc",), seed=3)["mpc"]
    c = experiment("gust", ("mpc",), seed=4)["mpc"]
    assert np.array_equal(a.y, b.y) and not np.allclose(a.y, c.y)


@settings(max_examples=25, deadline=None)
@given(
    dx=st.tuples(st.floats(-6, 6), st.floats(-0.05, 0.05), st.floats(-0.3, 0.3),
                 st.floats(-0.1, 0.1), st.floats(-15, 40)),
    ref=st.tuples(st.floats(31, 58), st.floats(-0.15, 0.25)),
    u0=st.tuples(st.floats(-0.5, 0.5), st.floats(0, 1)),
    horizon=st.sampled_from([5, 10, 30]),
)  # fmt: skip
def test_mpc_never_violates_input_or_rate_bounds(
    dx: tuple[float, ...], ref: tuple[float, float], u0: tuple[float, float], horizon: int
) -> None:
    lim = Limits()
    c = MpcController(LIN, lim, horizon=horizon)
    c.reset(np.array(u0))
    plant = PlantFloat(P)
    x = TP.x.copy()
    x[:5] += np.array(dx)
    u_prev = np.array(u0)
    du = lim.du_max(LIN.dt_s) + 1e-9
    for _ in range(60):
        u = c.step(sensed_state(x, 0.0, 0.0), np.array(ref))
        assert np.all(u >= lim.u_min - 1e-9) and np.all(u <= lim.u_max + 1e-9), u
        assert np.all(np.abs(u - u_prev) <= du), (u, u_prev)
        assert not c.violated
        u_prev = u
        x = plant.rk4(x, u, (0.0, 0.0, 0.0), LIN.dt_s)
        if not (20.0 < x[0] < 80.0 and abs(x[1]) < 0.6):
            break  # left the fits' domain: the bounds held up to here


def test_lqi_option_removes_the_lqr_step_offset() -> None:
    """Integral action (not the paper's LQR): zero offset, but more V overshoot (measured)."""
    sc = scenario("step")
    lqr = metrics(run(LqrController(LIN), sc, P, TP, LIN.dt_s))
    lqi_ctrl = LqrController(LIN, integral=True)
    lqi = metrics(run(lqi_ctrl, sc, P, TP, LIN.dt_s))
    assert lqi_ctrl.Ki.shape == (2, 2) and np.any(lqi_ctrl.Ki != 0)
    assert abs(lqi["V"]["steady_state_error"]) < 0.005 < abs(lqr["V"]["steady_state_error"])
    assert lqi["V"]["overshoot_pct"] > lqr["V"]["overshoot_pct"]
