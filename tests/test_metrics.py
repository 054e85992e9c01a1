"""planners.metrics: the integration rule holds at any sampling rate (docs/formulation.md,
planner §5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.metrics import mission_metrics
from schemas.mission import (
    BaseStation,
    Bounds,
    MissionMap,
    MissionRequest,
    NoFlyZone,
    Point2,
    StartPose,
)

V = 23.15


def request(stations=(), zones=(), target=(900.0, 0.0)) -> MissionRequest:
    return MissionRequest(
        mission_id="m", vehicle_id="v",
        start=StartPose(x_m=0.0, y_m=0.0, heading_deg=0.0),
        target=Point2(x_m=target[0], y_m=target[1]),
        map=MissionMap(
            bounds=Bounds(x_min_m=-100, x_max_m=1000, y_min_m=-500, y_max_m=500),
            base_stations=[BaseStation(id=f"b{i}", x_m=x, y_m=y, coverage_radius_m=r)
                           for i, (x, y, r) in enumerate(stations)],
            no_fly_zones=[NoFlyZone(id=f"z{i}", x_m=x, y_m=y, radius_m=r)
                          for i, (x, y, r) in enumerate(zones)],
        ),
    )


def straight(rate_hz: float, y0: float = 0.0, t_end: float = 45.0):
    t = np.arange(0.0, t_end + 1e-9, 1.0 / rate_hz)
    return t, V * t, np.full_like(t, y0), np.zeros_like(t)


@settings(max_examples=25, deadline=None)
@given(rate=st.sampled_from([1.0, 5.0, 20.0, 100.0]), offset=st.floats(0.0, 55.0),
       cx=st.floats(200.0, 600.0))
def test_disconnection_is_the_chord_outside_coverage_at_any_rate(rate, offset, cx):
    """A straight pass through one disc: covered time = chord / v, whatever the sampling."""
    req = request(stations=[(cx, offset, 60.0)])
    t, x, y, phi = straight(rate)
    m = mission_metrics(t, x, y, phi, req)
    assert m.reached
    chord = 2 * math.sqrt(60.0**2 - offset**2)
    flight = (900.0 - 15.0) / V
    assert m.flight_time_s == pytest.approx(flight, abs=1e-6)
    assert m.disconnection_time_s == pytest.approx(flight - chord / V, abs=0.02)
    assert m.longest_outage_s == pytest.approx(max(cx - chord / 2, 885.0 - cx - chord / 2) / V,
                                               abs=0.02)
    assert m.path_length_m == pytest.approx(885.0, abs=1e-6)


def test_arrival_between_samples_cannot_be_overflown():
    """At 1 Hz the samples straddle the 15 m arrival disc: still reached, at the entry time."""
    req = request(target=(500.0, 10.0))
    t, x, y, phi = straight(1.0)
    m = mission_metrics(t, x, y, phi, req)
    assert m.reached
    entry = (500.0 - math.sqrt(15.0**2 - 10.0**2)) / V
    assert m.flight_time_s == pytest.approx(entry, abs=1e-6)


def test_not_reached_uses_the_whole_trajectory():
    req = request(target=(500.0, 100.0))
    t, x, y, phi = straight(20.0)
    m = mission_metrics(t, x, y, phi, req)
    assert not m.reached
    assert m.flight_time_s == pytest.approx(t[-1])


@pytest.mark.parametrize("rate", [20.0, 100.0])
def test_clearance_and_incursions(rate):
    """Two zones crossed (two incursions) and one passed at a known distance."""
    zones = [(200.0, 0.0, 15.0), (400.0, 10.0, 15.0), (600.0, 40.0, 15.0)]
    req = request(zones=zones)
    t, x, y, phi = straight(rate)
    m = mission_metrics(t, x, y, phi, req)
    assert m.nfz_incursions == 2
    assert m.min_nfz_clearance_m == pytest.approx(-20.0, abs=1e-6)
    clear = mission_metrics(t, x, y + 200.0, phi, request(zones=zones, target=(900.0, 200.0)))
    assert clear.nfz_incursions == 0
    assert clear.min_nfz_clearance_m == pytest.approx(200.0 - 40.0 - 20.0, abs=1e-6)


def test_time_at_bank_limit_and_solve_percentiles():
    req = request()
    t, x, y, phi = straight(100.0)
    phi[(t >= 10.0) & (t < 13.0)] = math.radians(30.0)
    m = mission_metrics(t, x, y, phi, req, solve_ms=[1.0, 2.0, 3.0, 100.0], fallbacks=2)
    assert m.time_at_bank_limit_s == pytest.approx(3.0, abs=0.02)
    assert m.solves == 4 and m.fallbacks == 2
    assert m.solve_ms["max"] == 100.0 and m.solve_ms["p50"] == pytest.approx(2.5)


def test_bad_arrays_are_rejected():
    req = request()
    with pytest.raises(ValueError, match="t_s"):
        mission_metrics([], [], [], [], req)
    with pytest.raises(ValueError, match="decrease"):
        mission_metrics([0.0, 1.0, 0.5], [0, 1, 2], [0, 0, 0], [0, 0, 0], req)


@pytest.mark.parametrize("rate", [5.0, 20.0, 100.0])
def test_time_outside_the_operating_area(rate):
    """A straight pass along y = 550 with the area ending at y = 500: outside all the way; the
    same pass at y = 0 is inside all the way; a diagonal that leaves at y = 500 is outside from
    the crossing on (eq. 49)."""
    t, x, y, phi = straight(rate)
    assert mission_metrics(t, x, y, phi, request()).outside_area_s == 0.0
    far = mission_metrics(t, x, y + 550.0, phi, request(target=(900.0, 0.0)))
    assert far.outside_area_s == pytest.approx(far.flight_time_s, abs=1e-9)
    ty = 600.0 * t / t[-1]  # climbs north from y = 0 to 600 over the flight
    m = mission_metrics(t, x, ty, phi, request(target=(900.0, -400.0)))
    assert m.outside_area_s == pytest.approx(t[-1] * (600.0 - 500.0) / 600.0, abs=0.02)
