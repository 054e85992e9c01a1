"""Flown entries from the exact start pose into the heading lattice (planners/start_fan.py)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from planners.ahp import resolve_weights
from planners.heading_lattice import (
    NK,
    THETA,
    HeadingLattice,
    build_heading_lattice,
    ground_track,
)
from planners.start_fan import (
    AREA_MARGIN_M,
    MAX_TURN_RAD,
    SETTLE_RAD,
    STEP_S,
    _fly_fan,
    start_entries,
)
from planners.trajectory.planner import flyable_field
from schemas.mission import MissionRequest
from simulator.lateral import G, LateralParams, LateralState, rk4_step

MARGIN_M = 2.0


def _mission(heading_deg: float, x_m: float = -300.0, y_m: float = 0.0,
             zones: list[dict[str, float]] | None = None) -> MissionRequest:
    return MissionRequest.model_validate({
        "mission_id": "fan", "vehicle_id": "uav1",
        "start": {"x_m": x_m, "y_m": y_m, "heading_deg": heading_deg},
        "target": {"x_m": 300.0, "y_m": 0.0},
        "map": {"bounds": {"x_min_m": -500.0, "x_max_m": 500.0, "y_min_m": -500.0,
                           "y_max_m": 500.0},
                "origin": {"lat_deg": 39.75, "lon_deg": 30.48, "alt_m": 800.0},
                "base_stations": [{"id": "bs0", "x_m": 0.0, "y_m": 0.0,
                                   "coverage_radius_m": 150.0}],
                "no_fly_zones": [{"id": f"z{i}", **z} for i, z in enumerate(zones or [])]},
    })


def _lattice(req: MissionRequest) -> HeadingLattice:
    return build_heading_lattice(req, spacing_m=10.0, margin_m=MARGIN_M, bank_fraction=1.0)


def test_each_entry_starts_at_the_pose_and_ends_on_its_node() -> None:
    req = _mission(8.0)
    lat = _lattice(req)
    entries = start_entries(req, lat, MARGIN_M)
    assert len(entries) > 8
    for e in entries:
        assert (e.x_m[0], e.y_m[0]) == (req.start.x_m, req.start.y_m)
        nx, ny = lat.xy(e.state // NK)
        assert math.hypot(e.x_m[-1] - float(nx), e.y_m[-1] - float(ny)) < 1e-9
        length = float(np.sum(np.hypot(np.diff(e.x_m), np.diff(e.y_m))))
        assert e.time_s >= 0.99 * length / req.vehicle.airspeed_m_s
        assert 0.0 <= e.outage_s <= e.time_s + 1e-9


def test_a_heading_off_the_lattice_direction_pays_for_its_turn() -> None:
    """Two starts whose nearest lattice direction is the same (east): the one 10° off turns
    onto it, the aligned one does not; the nearest-state entry priced them alike."""
    east = int(np.argmin(np.abs(THETA)))
    costs = []
    for heading in (0.0, 10.0):
        req = _mission(heading)
        on_east = [e for e in start_entries(req, _lattice(req), MARGIN_M)
                   if e.state % NK == east]
        best = min(on_east, key=lambda e: e.turn_rad)
        costs.append((best.turn_rad, best))
    assert costs[0][0] < math.radians(1.0)
    assert costs[1][0] > math.radians(9.0)
    # the turned entry ends north of the aligned one's line: it drifted left while turning
    assert float(np.max(costs[1][1].y_m)) > float(np.max(costs[0][1].y_m)) + 1.0


def test_no_entry_crosses_a_zone_just_ahead() -> None:
    zone = {"x_m": -240.0, "y_m": 0.0, "radius_m": 25.0}
    req = _mission(0.0, zones=[zone])
    entries = start_entries(req, _lattice(req), MARGIN_M)
    assert entries
    need = zone["radius_m"] + req.vehicle.safety_radius_m + MARGIN_M
    for e in entries:
        d = np.hypot(e.x_m - zone["x_m"], e.y_m - zone["y_m"])
        assert float(d.min()) >= need - 1e-9


@given(x=st.floats(-480.0, 480.0), y=st.floats(-480.0, 480.0),
       heading=st.floats(-180.0, 180.0))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_every_entry_stays_inside_the_area_and_out_of_the_zones(x: float, y: float,
                                                                heading: float) -> None:
    zones = [{"x_m": -100.0, "y_m": 150.0, "radius_m": 60.0},
             {"x_m": 200.0, "y_m": -200.0, "radius_m": 40.0}]
    req = _mission(heading, x, y, zones)
    b = req.map.bounds
    for e in start_entries(req, _lattice(req), MARGIN_M):
        assert e.x_m.min() >= b.x_min_m + AREA_MARGIN_M - 1e-9
        assert e.x_m.max() <= b.x_max_m - AREA_MARGIN_M + 1e-9
        assert e.y_m.min() >= b.y_min_m + AREA_MARGIN_M - 1e-9
        assert e.y_m.max() <= b.y_max_m - AREA_MARGIN_M + 1e-9
        for z in zones:
            need = z["radius_m"] + req.vehicle.safety_radius_m + MARGIN_M
            assert float(np.hypot(e.x_m - z["x_m"], e.y_m - z["y_m"]).min()) >= need - 1e-9


def test_the_route_via_the_entries_runs_from_the_pose_to_the_target() -> None:
    req = _mission(180.0)  # heading straight away from the target
    field = flyable_field(req, resolve_weights(req))
    entries = start_entries(req, field.lattice, 2.0)
    route = field.route_via(entries)
    assert route is not None
    x, y = route
    assert (x[0], y[0]) == (req.start.x_m, req.start.y_m)
    t = req.target
    assert math.hypot(x[-1] - t.x_m, y[-1] - t.y_m) <= req.planner.arrival_radius_m + 10.0


def test_the_virtual_source_prices_a_shared_state_at_its_cheapest_entry() -> None:
    """Two entries that end in one lattice state: the source's edge costs the cheaper one (a
    sparse matrix built from both would have summed them)."""
    from scipy.sparse import csr_matrix

    from planners.start_fan import Entry, entry_matrix

    graph = csr_matrix((3, 3))
    m = entry_matrix(graph, [Entry(1, 4.0, 2.0, 0.0, 0.0), Entry(1, 3.0, 1.0, 0.0, 0.0),
                             Entry(2, 5.0, 0.0, 0.0, 0.0)], 1.0, 0.5)
    assert m.shape == (4, 4)
    assert abs(m[3, 1] - 3.5) < 1e-6 and abs(m[3, 2] - 5.0) < 1e-6


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(heading=st.floats(-180.0, 180.0), wind=st.floats(0.0, 12.0),
       towards=st.floats(0.0, 360.0))
@example(heading=0.0, wind=8.0, towards=340.0)  # a crosswind that carries a left turn right
def test_the_closed_form_arcs_end_where_the_flown_turns_end(heading: float, wind: float,
                                                            towards: float) -> None:
    """arc_entries (instant bank, the wind's drift added) against start_entries flown with the
    lateral model's RK4 (turn begun at once): per direction and side the two end within a few
    metres, and the cheapest priced through V within 2 %."""
    from planners.start_fan import arc_entries
    from simulator.lateral import start_state

    data = _mission(heading).model_dump(mode="json")
    data["wind"] = {"speed_m_s": wind, "towards_deg": towards}
    req = MissionRequest.model_validate(data)
    field = flyable_field(req, resolve_weights(req))
    lat = field.lattice
    flown = start_entries(req, lat, MARGIN_M, ahead_s=(0.0,))
    arcs = arc_entries(req, lat, MARGIN_M, start_state(req.start))
    assert arcs
    psi0 = math.radians(heading)

    omega = math.radians(towards)

    def side(x: np.ndarray, y: np.ndarray, i: int, dt: float) -> float:
        """+1 when the path through the air (the wind's drift over i·dt taken out) is left of
        the start heading at sample i, −1 right: over the ground a crosswind can carry a turn
        to the other side for its first second."""
        dx = x[i] - x[0] - wind * math.cos(omega) * i * dt
        dy = y[i] - y[0] - wind * math.sin(omega) * i * dt
        return math.copysign(1.0, math.cos(psi0) * dy - math.sin(psi0) * dx)

    compared = 0
    for e in flown:
        if e.turn_rad < 0.5 or e.x_m.size < 21:
            continue  # no turn to speak of
        # the same direction, turned to the same side (1 s in: flown every 0.05 s, arcs 0.25 s)
        same = [a for a in arcs if a.state % NK == e.state % NK and a.x_m.size > 5
                and side(a.x_m, a.y_m, 4, 0.25) == side(e.x_m, e.y_m, 20, 0.05)]
        if not same:
            continue  # no arc there (its turn or node is in a zone)
        # the flown entry may fly straight on to a farther node: the arc's turn ends on its path
        gap = min(float(np.min(np.hypot(e.x_m - a.x_m[-2], e.y_m - a.y_m[-2]))) for a in same)
        assert gap <= 6.0, (gap, e.turn_rad)
        assert min(abs(a.time_s - e.time_s) for a in same) <= (
            0.5 + 3 * lat.h / req.vehicle.airspeed_m_s)
        compared += 1
    assert compared >= 8
    assert field.price_via(arcs) <= 1.02 * field.price_via(flown) + 1.0
    assert field.price_via(flown) <= 1.02 * field.price_via(arcs) + 1.0


def _fly_alone(s: LateralState, theta: float, side: int, p: LateralParams, wx: float,
               wy: float, ahead_s: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """One entry flown by itself: wings level, then the bank limit to ``side`` until the
    roll-out rule (planners/start_fan.py) settles the track on θ."""
    v = p.airspeed_m_s
    xs, ys = [s.x_m], [s.y_m]
    for _ in range(round(ahead_s / STEP_S)):
        s = rk4_step(s, 0.0, STEP_S, p, wx, wy)
        xs.append(s.x_m)
        ys.append(s.y_m)
    remaining = (side * (theta - ground_track(s.psi_rad, v, wx, wy))) % (2 * math.pi)
    if remaining > 2 * math.pi - SETTLE_RAD:
        remaining = 0.0
    if remaining > MAX_TURN_RAD:
        return None
    last, turned = ground_track(s.psi_rad, v, wx, wy), 0.0
    for _ in range(int(60.0 / STEP_S)):
        err = remaining - turned
        vg = math.hypot(v * math.cos(s.psi_rad) + wx, v * math.sin(s.psi_rad) + wy)
        lead = G * math.tan(abs(s.phi_rad)) * p.roll_time_constant_s / max(vg, 1.0)
        if err <= SETTLE_RAD and abs(s.phi_rad) < math.radians(1.0):
            return np.asarray(xs), np.asarray(ys), remaining
        s = rk4_step(s, side * p.bank_limit_rad if err > lead else 0.0, STEP_S, p, wx, wy)
        tr = ground_track(s.psi_rad, v, wx, wy)
        turned += side * ((tr - last + math.pi) % (2 * math.pi) - math.pi)
        last = tr
        xs.append(s.x_m)
        ys.append(s.y_m)
    return None


@settings(max_examples=25, deadline=None)
@given(heading=st.floats(-180.0, 180.0), phi=st.floats(-30.0, 30.0),
       wind=st.floats(0.0, 14.0), towards=st.floats(-180.0, 180.0),
       side=st.sampled_from((1, -1)), ahead=st.sampled_from((0.0, 0.5, 2.0)))
def test_the_shared_turn_flies_every_entry_as_flying_it_alone(
        heading: float, phi: float, wind: float, towards: float, side: int,
        ahead: float) -> None:
    """The fan flies the common turn once; each entry must be the same samples, to the bit,
    as that entry flown by itself."""
    p = LateralParams(23.15, 0.05, math.radians(30.0))
    wx, wy = wind * math.cos(math.radians(towards)), wind * math.sin(math.radians(towards))
    s0 = LateralState(10.0, -20.0, math.radians(heading), math.radians(phi))
    fan = _fly_fan(s0, THETA, side, p, wx, wy, ahead)
    assert len(fan) == NK
    for k, got in enumerate(fan):
        want = _fly_alone(s0, float(THETA[k]), side, p, wx, wy, ahead)
        assert (got is None) == (want is None), k
        if got is not None and want is not None:
            assert got[2] == want[2]
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
