"""GTM T-2 models (simulator/gtm.py), ISA, trim/linearization/ZOH, Dryden turbulence."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from simulator.atmosphere import FT_M, density_kg_m3
from simulator.control.model import (
    TRIM_AIRSPEED_M_S,
    TRIM_ALTITUDE_M,
    discretize,
    linear_model,
    linearize,
    trim,
)
from simulator.gtm import (
    IALPHA,
    IQ,
    GtmParams,
    PlantFloat,
    design_coefficients,
    dynamics,
    jacobians,
    rk4_step,
)
from simulator.turbulence import DrydenTurbulence, dryden_scales

P = GtmParams()


def test_isa_density_at_sea_level_and_800_ft() -> None:
    assert density_kg_m3(0.0) == pytest.approx(1.225, abs=1e-6)
    assert density_kg_m3(800 * FT_M) == pytest.approx(1.1966, abs=2e-4)  # ISA table value
    assert abs(TRIM_AIRSPEED_M_S - 41.156) < 1e-3


def test_design_coefficients_come_from_the_polynomials() -> None:
    c = design_coefficients(P)
    assert abs(c.CL0 - 0.0596) < 1e-4
    assert c.CLa == pytest.approx(5.246, abs=1e-3)
    assert abs(c.CD0 - 0.0289) < 1e-4
    assert abs(c.CM0 - 0.1516) < 1e-9
    assert c.CMa == pytest.approx(-1.498, abs=1e-9)  # the stable sign
    assert c.CMde == pytest.approx(-1.887, abs=1e-9)
    assert c.CMq == pytest.approx(-20.62, abs=1e-9)  # per q·c̄/V: half the q̂ coefficient
    assert 0.10 < c.k < 0.13  # a least-squares polar fit (≈ 0.113 is also quoted)


@pytest.mark.parametrize("model", ["design", "plant"])
@pytest.mark.parametrize("phi_deg", [0.0, 30.0])
def test_trim_residual_is_below_1e_9(model: str, phi_deg: float) -> None:
    tp = trim(P, model, TRIM_AIRSPEED_M_S, TRIM_ALTITUDE_M, phi_rad=math.radians(phi_deg))  # type: ignore[arg-type]
    assert tp.residual < 1e-9
    assert tp.x[IQ] == 0.0
    assert 0.0 < tp.u[1] < 1.0 and abs(tp.u[0]) < math.radians(30.0)


def test_a_banked_level_turn_needs_more_angle_of_attack_and_thrust() -> None:
    level = trim(P, "plant")
    bank = trim(P, "plant", phi_rad=math.radians(30.0))
    assert bank.x[IALPHA] > level.x[IALPHA] + math.radians(0.5)
    assert bank.x[4] > level.x[4]  # more drag at the higher lift, more thrust


def test_published_45_m_s_trim_and_eigenvalues_reproduce() -> None:
    """Chakraborty, Seiler & Balas (2011): V = 45 m/s, ρ = 1.224 kg/m³ → α = θ = 0.04924 rad,
    δe = 0.04892 rad, δth = 14.33 %, eigenvalues −3.819 ± 6.444i, −0.0181 ± 0.267i."""
    h = brentq(lambda z: float(density_kg_m3(z)) - 1.224, -200.0, 200.0)
    tp = trim(P, "plant", 45.0, h)
    assert tp.x[IALPHA] == pytest.approx(0.04924, rel=5e-3)
    assert tp.x[3] == pytest.approx(0.04924, rel=5e-3)
    assert tp.u[0] == pytest.approx(0.04892, rel=5e-3)
    assert 100 * tp.u[1] == pytest.approx(14.33, rel=5e-3)
    a, _ = linearize(P, tp)
    eig = np.linalg.eigvals(a[:4, :4])  # the published 4-state model has no engine lag
    for ref in (-3.819 + 6.444j, -0.0181 + 0.267j):
        nearest = eig[np.argmin(np.abs(eig - ref))]
        assert abs(nearest - ref) / abs(ref) < 0.03, (nearest, ref)
    # with the engine lag the 5-state model keeps those modes and adds −1/τ
    eig5 = np.linalg.eigvals(a[:5, :5])
    assert np.min(np.abs(eig5 + 1.0 / P.engine_time_constant_s)) < 1e-9


@pytest.mark.parametrize("model", ["design", "plant"])
def test_casadi_jacobian_equals_finite_differences(model: str) -> None:
    f = dynamics(P, model)  # type: ignore[arg-type]
    rng = np.random.default_rng(3)
    tp = trim(P, model)  # type: ignore[arg-type]
    points = [(tp.x, tp.u, tp.w)] + [
        (tp.x + rng.normal(0, [2.0, 0.03, 0.1, 0.03, 5.0, 20.0]),
         tp.u + rng.normal(0, [0.05, 0.05]), np.array([0.5, -0.3, 0.2]))
        for _ in range(3)
    ]  # fmt: skip
    for x, u, w in points:
        A, B = (np.asarray(m) for m in jacobians(P, model)(x, u, w))  # type: ignore[arg-type]
        for M, z, other in ((A, x, u), (B, u, x)):
            for j in range(len(z)):
                h = 1e-6 * max(1.0, abs(z[j]))
                zp, zm = z.copy(), z.copy()
                zp[j] += h
                zm[j] -= h
                if M is A:
                    fp, fm = f(zp, other, w), f(zm, other, w)
                else:
                    fp, fm = f(other, zp, w), f(other, zm, w)
                fd = (np.asarray(fp) - np.asarray(fm)).ravel() / (2 * h)
                np.testing.assert_allclose(M[:, j], fd, rtol=1e-5, atol=1e-6)


def test_pitch_stiffness_is_stable() -> None:
    a, _ = linearize(P, trim(P, "plant"))
    assert a[IQ, IALPHA] < 0.0  # Cm_α = −1.498: nose-down moment for more α


def test_zoh_discretization_is_exact() -> None:
    lin = linear_model(P, "plant", 0.05)
    ad, bd, *_ = scipy.signal.cont2discrete((lin.A, lin.B, lin.C, np.zeros((2, 2))), 0.05, "zoh")
    np.testing.assert_allclose(lin.Ad, ad, atol=1e-12)
    np.testing.assert_allclose(lin.Bd, bd, atol=1e-12)
    a2, b2 = discretize(lin.A, lin.B, 0.1)
    np.testing.assert_allclose(a2, lin.Ad @ lin.Ad, atol=1e-10)  # semigroup property
    np.testing.assert_allclose(b2, lin.Ad @ lin.Bd + lin.Bd, atol=1e-10)


state = st.tuples(
    st.floats(30, 60), st.floats(-0.08, 0.26), st.floats(-1, 1), st.floats(-0.4, 0.4),
    st.floats(0, 170), st.floats(0, 2000),
)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(x=state, u=st.tuples(st.floats(-0.5, 0.5), st.floats(0, 1)),
       w=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-1.0, 1.0)))  # fmt: skip
def test_float_plant_equals_the_casadi_plant(
    x: tuple[float, ...], u: tuple[float, float], w: tuple[float, float, float]
) -> None:
    ref = np.asarray(dynamics(P, "plant")(x, u, w)).ravel()
    np.testing.assert_allclose(PlantFloat(P).rhs(x, u, w), ref, rtol=1e-12, atol=1e-10)


def test_float_rk4_equals_the_casadi_rk4() -> None:
    tp = trim(P, "plant")
    x = tp.x + np.array([1.0, 0.02, 0.1, -0.02, 3.0, 5.0])
    u, w = np.array([0.01, 0.3]), np.array([0.5, 0.2, 0.3])
    ref = np.asarray(rk4_step(P, "plant")(x, u, w, 0.05)).ravel()
    np.testing.assert_allclose(PlantFloat(P).rk4(x, u, w, 0.05), ref, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("intensity", ["light", "moderate"])
def test_dryden_filters_have_the_mil_f_8785c_variance(intensity: str) -> None:
    s = dryden_scales(intensity, 800 * FT_M)  # type: ignore[arg-type]
    assert s.length_w_m == pytest.approx(800 * FT_M)
    assert s.sigma_w_m_s == pytest.approx(0.1 * (15 if intensity == "light" else 30) * 0.514444,
                                          rel=1e-4)  # fmt: skip
    turb = DrydenTurbulence(intensity, dt_s=0.05, seed=0)  # type: ignore[arg-type]
    for filt, sigma in ((turb._u, s.sigma_u_m_s), (turb._w, s.sigma_w_m_s)):
        var = float(filt.c @ filt.p_inf @ filt.c)  # exact stationary variance of the samples
        assert var == pytest.approx(sigma**2, rel=1e-3)


def test_dryden_is_seeded() -> None:
    a = [DrydenTurbulence(seed=7).sample() for _ in range(1)]
    t1, t2, t3 = DrydenTurbulence(seed=7), DrydenTurbulence(seed=7), DrydenTurbulence(seed=8)
    s1 = np.array([t1.sample() for _ in range(200)])
    s2 = np.array([t2.sample() for _ in range(200)])
    s3 = np.array([t3.sample() for _ in range(200)])
    assert a and np.array_equal(s1, s2)
    assert not np.allclose(s1, s3)
    long = DrydenTurbulence("moderate", dt_s=0.05, seed=1)
    samples = np.array([long.sample() for _ in range(60_000)])
    sc = long.scales
    assert np.std(samples[:, 0]) == pytest.approx(sc.sigma_u_m_s, rel=0.15)
    assert np.std(samples[:, 1]) == pytest.approx(sc.sigma_w_m_s, rel=0.15)
