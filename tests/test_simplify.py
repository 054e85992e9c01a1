"""planners/simplify.py: worst deviation ≤ tolerance, legs clear of the inflated zones (eq. 50)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_export_support import default_zones, s_curve, zone_inside_bend

from planners.simplify import simplify_path
from schemas import NoFlyZone


def seg_dist(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Plain-Python point–segment distance (independent of the module under test)."""
    ax, ay = a
    bx, by = b
    px, py = p
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


def deviations(path: np.ndarray, idx: tuple[int, ...]) -> list[float]:
    """Distance of each dense point (and each dense segment midpoint) to its covering leg."""
    out = []
    for i, j in itertools.pairwise(idx):
        a, b = tuple(path[i]), tuple(path[j])
        for k in range(i, j + 1):
            out.append(seg_dist(tuple(path[k]), a, b))
            if k < j:
                out.append(seg_dist(tuple((path[k] + path[k + 1]) / 2), a, b))
    return out


def leg_clearances(points: tuple[tuple[float, float], ...], zones: list[NoFlyZone],
                   inflate: float) -> list[float]:
    return [seg_dist((z.x_m, z.y_m), a, b) - (z.radius_m + inflate)
            for a, b in itertools.pairwise(points) for z in zones]


def test_straight_line_with_small_noise_becomes_two_points() -> None:
    rng = np.random.default_rng(3)
    x = np.linspace(0, 1000, 900)
    path = np.column_stack([x, 0.5 * x + rng.normal(0, 1.0, x.size)])
    path[0], path[-1] = (0, 0), (1000, 500)
    s = simplify_path(path, tolerance_m=5.0)
    assert s.indices == (0, len(path) - 1)
    assert s.max_deviation_m == pytest.approx(max(deviations(path, s.indices)))
    assert 0 < s.max_deviation_m <= 5.0


def test_right_angle_keeps_the_corner() -> None:
    path = np.array([(float(k), 0.0) for k in range(101)]
                    + [(100.0, float(k)) for k in range(1, 101)])
    s = simplify_path(path, tolerance_m=1.0)
    assert s.points == ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0))
    assert s.max_deviation_m == pytest.approx(0.0, abs=1e-9)


def test_zone_inside_a_bend_forces_extra_waypoints() -> None:
    path = s_curve()
    zone = zone_inside_bend(path, 0.25, radius_m=20.0, inflate_m=5.0, gap_m=1.0)
    plain = simplify_path(path, tolerance_m=5.0)
    # Without the zone the straight legs cut the inflated disc (that is what the test is about).
    assert min(leg_clearances(plain.points, [zone], 5.0)) < 0.0
    safe = simplify_path(path, tolerance_m=5.0, zones=[zone], inflate_m=5.0)
    assert min(leg_clearances(safe.points, [zone], 5.0)) >= -1e-9
    assert safe.min_clearance_m == pytest.approx(min(leg_clearances(safe.points, [zone], 5.0)))
    assert safe.count > plain.count
    assert max(deviations(path, safe.indices)) <= 5.0 + 1e-9


def test_paper_like_curve_reduces_to_few_waypoints() -> None:
    path = s_curve()
    zones = default_zones(path)
    s = simplify_path(path, 5.0, zones, 5.0)
    assert s.dense_count == len(path) > 1000
    assert 3 <= s.count < 40
    assert max(deviations(path, s.indices)) <= 5.0 + 1e-9
    assert min(leg_clearances(s.points, zones, 5.0)) >= -1e-9


def test_trajectory_inside_a_zone_is_reported_not_hidden() -> None:
    path = np.column_stack([np.linspace(0, 100, 101), np.zeros(101)])
    zone = NoFlyZone(id="z", x_m=50.0, y_m=3.0, radius_m=5.0)
    s = simplify_path(path, 5.0, [zone], inflate_m=5.0)
    assert s.min_clearance_m == pytest.approx(3.0 - 10.0)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="no points"):
        simplify_path(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="tolerance_m"):
        simplify_path([(0.0, 0.0), (1.0, 1.0)], tolerance_m=-1.0)
    one = simplify_path([(2.0, 3.0)])
    assert one.points == ((2.0, 3.0),) and one.count == 1


@st.composite
def curves_and_zones(draw: st.DrawFn) -> tuple[np.ndarray, list[NoFlyZone], float, float]:
    """A random smooth curve (sum of sinusoids) and random zones that the dense curve clears."""
    n = draw(st.integers(50, 600))
    amps = draw(st.lists(st.floats(-80, 80), min_size=1, max_size=3))
    t = np.linspace(0, 1, n)
    y = sum(a * np.sin((k + 1) * np.pi * t + k) for k, a in enumerate(amps))
    path = np.column_stack([800 * t, y])
    inflate = draw(st.floats(0, 10))
    zones = []
    for k in range(draw(st.integers(0, 8))):
        at = draw(st.integers(0, n - 1))
        off = draw(st.floats(-60, 60))
        r = draw(st.floats(2, 30))
        c = path[at] + np.array([0.0, off])
        # keep only zones the dense polyline clears (a planner's trajectory does)
        if all(seg_dist((c[0], c[1]), tuple(path[i]), tuple(path[i + 1])) > r + inflate
               for i in range(n - 1)):
            zones.append(NoFlyZone(id=f"z{k}", x_m=float(c[0]), y_m=float(c[1]), radius_m=r))
    tol = draw(st.floats(0.1, 20))
    return path, zones, inflate, tol


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(curves_and_zones())
def test_properties(case: tuple[np.ndarray, list[NoFlyZone], float, float]) -> None:
    path, zones, inflate, tol = case
    s = simplify_path(path, tol, zones, inflate)
    assert s.indices[0] == 0 and s.indices[-1] == len(path) - 1
    assert all(a < b for a, b in zip(s.indices, s.indices[1:], strict=False))
    assert s.points == tuple((float(path[k, 0]), float(path[k, 1])) for k in s.indices)
    devs = deviations(path, s.indices)
    assert max(devs) <= tol + 1e-9  # dense points *and* the segments between them
    if zones:
        clear = leg_clearances(s.points, zones, inflate)
        assert min(clear) >= -1e-9
        assert s.min_clearance_m == pytest.approx(min(clear), abs=1e-9)
    else:
        assert s.min_clearance_m is None


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(1, 10), margin=st.floats(1.0, 30.0),
       amplitude=st.floats(-200, 200))
def test_legs_keep_the_tracking_margin_where_the_trajectory_does(seed: int, n: int,
                                                                 margin: float,
                                                                 amplitude: float) -> None:
    """With ``margin_m``, a leg keeps min(margin, the clearance of the dense points it replaces)
    from every inflated zone: never closer to a zone than the trajectory, and the margin where
    the trajectory has it (legs between two consecutive dense points are the trajectory)."""
    path = s_curve(amplitude_m=amplitude, step_m=5.0)
    rng = np.random.default_rng(seed)
    zones = []
    for k in range(n):
        c = rng.uniform((0, -700), (1000, 300))
        r = float(rng.uniform(5, 30))
        if float(np.min(np.hypot(*(path - c).T))) > r + 1.0:
            zones.append(NoFlyZone(id=f"z{k}", x_m=float(c[0]), y_m=float(c[1]), radius_m=r))
    simp = simplify_path(path, 5.0, zones, 5.0, margin_m=margin)
    plain = simplify_path(path, 5.0, zones, 5.0)
    assert simp.count >= plain.count and simp.max_deviation_m <= 5.0 + 1e-9
    for i, j in itertools.pairwise(simp.indices):
        if j - i < 2:
            continue
        for z in zones:
            dense = min(math.hypot(px - z.x_m, py - z.y_m) for px, py in path[i:j + 1])
            need = max(0.0, min(margin, dense - z.radius_m - 5.0))
            leg = seg_dist((z.x_m, z.y_m), tuple(path[i]), tuple(path[j])) - z.radius_m - 5.0
            assert leg >= need - 1e-6
