"""simulator.fleet.Fleet flies what simulator.aircraft.Aircraft flies, many aircraft at once.

Tolerance: 1e-8 on every telemetry field (metres, degrees, m/s, N, %), absolute or relative.
The fleet performs ``Aircraft``'s floating-point operations in the same order except the matrix
products (aero polynomial sums, controller gains, the QP's unconstrained step) and a few folded
constants (ρ(h) as one power of the ISA temperature, √λ applied once to the lateral rates):
last-bit differences per operation, which the stable closed loop keeps at rounding level
(measured: ≤ 1e-11 after 60 s with turbulence). 1e-8 leaves three orders of magnitude of
margin and is still a micrometre — far below anything the service or a test could see.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simulator.aircraft import Aircraft
from simulator.fleet import AircraftSpec, Fleet, FleetSettings
from simulator.lateral import LateralParams, LateralState

DT = 0.05
TOL = 1e-8


def twin(spec: AircraftSpec) -> Aircraft:
    return Aircraft(controller=spec.controller, wind=spec.wind, turbulence=spec.turbulence,
                    seed=spec.seed, start=spec.start, lateral=spec.lateral,
                    altitude_m=spec.altitude_m)  # fmt: skip


def assert_same(fleet: Fleet, key: object, ac: Aircraft) -> None:
    a, b = ac.telemetry_fields(), fleet.telemetry_fields(key)
    assert a.keys() == b.keys()
    va, vb = np.array(list(a.values())), np.array(list(b.values()))
    off = np.abs(vb - va) > TOL * np.maximum(1.0, np.abs(va))
    assert not off.any(), {n: (a[n], b[n]) for n, o in zip(a, off, strict=True) if o}
    assert fleet.control_steps(key) == ac.control_steps
    assert fleet.failures(key) == getattr(ac.controller, "failures", 0)


SPECS = {
    "mpc-calm": AircraftSpec(),
    "lqr-wind": AircraftSpec(controller="lqr", wind=(4.0, -2.0)),
    "mpc-moderate": AircraftSpec(turbulence="moderate", seed=3, wind=(-3.0, 1.0),
                                 altitude_m=150.0),
    "lqr-severe-45": AircraftSpec(controller="lqr", turbulence="severe", seed=5, altitude_m=300.0,
                                  lateral=LateralParams(airspeed_m_s=45.0)),
    "mpc-light-18": AircraftSpec(
        turbulence="light", seed=9, start=LateralState(10.0, 20.0, 1.0, 0.1), altitude_m=80.0,
        lateral=LateralParams(airspeed_m_s=18.0, bank_limit_rad=math.radians(40.0)),
    ),
}


@pytest.mark.parametrize("unconstrained_first", [True, False])
def test_a_fleet_flies_each_aircraft_as_aircraft_does(unconstrained_first: bool) -> None:
    """Five aircraft (MPC and LQR, calm and every turbulence, scaled and unscaled GTMs, three
    altitudes) for 24 s of random roll commands: one joins after 4 s, one leaves after 14 s
    and another joins in its place, one is held (not stepped) for 3 s. Every field of every
    aircraft equals its own ``Aircraft`` at every tick."""
    fleet = Fleet(FleetSettings(unconstrained_first=unconstrained_first), capacity=2)
    twins: dict[str, Aircraft] = {}
    for key in ("mpc-calm", "lqr-wind", "mpc-moderate"):
        fleet.add(key, SPECS[key])
        twins[key] = twin(SPECS[key])
    rng = np.random.default_rng(4)
    cmds: dict[str, float] = {}
    for k in range(round(24.0 / DT)):
        if k == 80:
            fleet.add("lqr-severe-45", SPECS["lqr-severe-45"])
            twins["lqr-severe-45"] = twin(SPECS["lqr-severe-45"])
        if k == 280:
            fleet.remove("lqr-wind")
            del twins["lqr-wind"]
            fleet.add("mpc-light-18", SPECS["mpc-light-18"])
            twins["mpc-light-18"] = twin(SPECS["mpc-light-18"])
        if k % 40 == 0:
            cmds = {key: float(rng.uniform(-0.8, 0.8)) for key in twins}
        held = "mpc-calm" if 160 <= k < 220 else None
        step = {key: cmds.get(key, 0.2) for key in twins if key != held}
        fleet.step(step, DT)
        for key, cmd in step.items():
            twins[key].step(cmd, DT)
        for key, ac in twins.items():
            assert_same(fleet, key, ac)
    assert sorted(fleet.keys()) == sorted(twins)  # type: ignore[type-var]
    assert len(fleet) == 4 and "lqr-wind" not in fleet


def test_a_held_aircraft_does_not_move_and_the_others_do_not_notice() -> None:
    fleet = Fleet()
    fleet.add("a", AircraftSpec(turbulence="light", seed=1))
    fleet.add("b", AircraftSpec(wind=(2.0, 0.0)))
    for _ in range(10):
        fleet.step({"a": 0.3, "b": -0.3}, DT)
    before = fleet.telemetry_fields("a")
    alone = twin(AircraftSpec(wind=(2.0, 0.0)))
    for _ in range(10):
        alone.step(-0.3, DT)
    for _ in range(30):
        fleet.step({"b": -0.3}, DT)
        alone.step(-0.3, DT)
    assert fleet.telemetry_fields("a") == before  # bit for bit
    assert_same(fleet, "b", alone)


@settings(max_examples=12, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["mpc", "lqr"]),
            st.tuples(st.floats(-12.0, 12.0), st.floats(-12.0, 12.0)),
            st.sampled_from([None, "light", "moderate", "severe"]),
            st.integers(0, 2**31 - 1),
            st.sampled_from([(23.15, 120.0), (23.15, 243.84), (45.0, 300.0)]),
            st.floats(-math.pi, math.pi),
        ),
        min_size=1,
        max_size=4,
    ),
    st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=8),
)
def test_any_commands_and_winds_fly_the_same(
    aircraft: list[tuple], commands: list[float]
) -> None:
    fleet = Fleet()
    twins = {}
    for i, (ctrl, wind, turb, seed, (v, alt), psi) in enumerate(aircraft):
        spec = AircraftSpec(controller=ctrl, wind=wind, turbulence=turb, seed=seed,
                            start=LateralState(0.0, 0.0, psi), altitude_m=alt,
                            lateral=LateralParams(airspeed_m_s=v))  # fmt: skip
        fleet.add(i, spec)
        twins[i] = twin(spec)
    for k in range(40):
        c = commands[(k // 8) % len(commands)]
        step = {i: c * (1 if i % 2 else -1) for i in twins}
        fleet.step(step, DT)
        for i, ac in twins.items():
            ac.step(step[i], DT)
    for i, ac in twins.items():
        assert_same(fleet, i, ac)


def test_steps_of_any_length_split_at_the_control_instants() -> None:
    """A 0.13 s step and a 0.01 s step cross the autopilot's instants as ``Aircraft`` does."""
    fleet = Fleet()
    fleet.add(0, AircraftSpec(turbulence="moderate", seed=2))
    ac = twin(AircraftSpec(turbulence="moderate", seed=2))
    for dt in [0.13, 0.01, 0.05, 0.2, 0.003] * 10:
        fleet.step({0: 0.4}, dt)
        ac.step(0.4, dt)
        assert_same(fleet, 0, ac)


def test_altitude_reference_and_read_outs() -> None:
    fleet = Fleet()
    fleet.add("c", AircraftSpec(altitude_m=100.0))
    ac = twin(AircraftSpec(altitude_m=100.0))
    fleet.set_altitude_ref("c", 110.0)
    ac.altitude_ref_m = 110.0
    for _ in range(round(20.0 / DT)):
        fleet.step({"c": 0.0}, DT)
        ac.step(0.0, DT)
    assert fleet.longitudinal("c").altitude_m == pytest.approx(ac.longitudinal.altitude_m,
                                                               abs=TOL)  # fmt: skip
    assert fleet.longitudinal("c").altitude_m == pytest.approx(110.0, abs=1.0)
    s, t = fleet.lateral("c"), ac.lateral
    assert (s.x_m, s.y_m, s.psi_rad, s.phi_rad) == pytest.approx(
        (t.x_m, t.y_m, t.psi_rad, t.phi_rad), abs=TOL)  # fmt: skip
    assert fleet.violated("c") == ac.controller.violated


def test_membership_errors_are_clear() -> None:
    fleet = Fleet(capacity=1)
    fleet.add("a")
    with pytest.raises(ValueError, match="already"):
        fleet.add("a")
    with pytest.raises(KeyError):
        fleet.step({"nobody": 0.0}, DT)
    with pytest.raises(KeyError):
        fleet.remove("nobody")
    with pytest.raises(ValueError, match="dt_s"):
        fleet.step({"a": 0.0}, 0.0)
    with pytest.raises(ValueError, match="controller"):
        fleet.prepare(AircraftSpec(controller="pid"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt_s"):
        Fleet(FleetSettings(dt_s=0.0))
    prepared = fleet.prepare()
    with pytest.raises(ValueError, match="another fleet"):
        Fleet().insert("b", prepared)
    fleet.insert("b", prepared)
    with pytest.raises(ValueError, match="inserted already"):
        fleet.insert("c", prepared)
    before = fleet.telemetry_fields("a")
    fleet.step({}, DT)  # nobody to step
    assert fleet.telemetry_fields("a") == before
    fleet.remove("a")
    assert fleet.keys() == ["b"] and len(fleet) == 1
