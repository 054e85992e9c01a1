"""Missions no tuning has seen, and how each flight is judged (benchmarks/robustness.py).

``random_mission(seed)`` draws one mission a user may send: an area of any size and place,
stations from none to dense, zone fields from none to dense (some zones large), start and target
anywhere in the area at least ``MIN_GAP_M`` apart, the target often placed within one to three
turn radii of a zone (behind it, seen from the start) or of the area's edge, any start heading
(also straight away from the target or at the nearest edge), wind 0–14 m/s from any direction,
the paper's three weight steps or an AHP judgment, and a ``max_outage_s`` bound on some.

Each flight is judged against its own reference: the flyable envelope's objective at the
flight's weights, J_ref = min(J of the heading lattice's optimal route at those weights (full
bank, planners/heading_lattice.py) entered by a flown turn from the exact start pose
(planners/start_fan.py), J of the continuous least-time flight (planners/min_time.py)), with
J = W_o1 · flight time + W_o2 · disconnection time (eq. 37, in seconds). Under
``max_outage_s`` only references that meet the bound count. The heading history gives the
loop test: the flight's total turning beyond its reference route's, in full circles.

Pure: numpy and the planners; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.csgraph import dijkstra

from planners.ahp import resolve_weights
from planners.escape import check_start_escape
from planners.guidance import GuidanceInfeasible, lattice_path, route_figures
from planners.heading_lattice import (
    NK,
    THETA,
    HeadingLattice,
    fly_min_time,
    flyable_start,
    ground_track,
)
from planners.start_fan import Entry, entry_matrix, start_entries
from schemas.messages import MissionMetrics
from schemas.mission import (
    AhpJudgment,
    BaseStation,
    Bounds,
    GeodeticOrigin,
    MissionMap,
    MissionRequest,
    NoFlyZone,
    ObjectiveWeights,
    PlannerSettings,
    Point2,
    StartPose,
    VehicleSpec,
    WindSpec,
)

Array = NDArray[np.float64]
T = TypeVar("T")

MIN_GAP_M = 300.0
"""Least distance between start and target."""
MAX_WIND_M_S = 14.0
STEPS = ((0.1, 0.9), (0.3, 0.7), (0.99, 0.01))
"""The paper's Table 2 weight steps (W_o1, W_o2)."""
SAATY = (1 / 9, 1 / 7, 1 / 5, 1 / 3, 1.0, 3.0, 5.0, 7.0, 9.0)
ORIGIN = GeodeticOrigin(lat_deg=39.7508, lon_deg=30.4819, alt_m=800.0)


@dataclass(frozen=True)
class Drawn:
    """A drawn mission and the labels of how it was drawn."""

    seed: int
    request: MissionRequest
    tags: tuple[str, ...]


def _choice(rng: np.random.Generator, items: tuple[T, ...], p: tuple[float, ...]) -> T:
    return items[int(rng.choice(len(items), p=np.asarray(p) / sum(p)))]


def _area(rng: np.random.Generator, tags: list[str]) -> Bounds:
    kind = str(_choice(rng, ("paper", "wide", "tall", "small", "large"),
                       (0.4, 0.15, 0.15, 0.15, 0.15)))
    w, h = {"paper": (1000.0, 1000.0),
            "wide": (float(rng.uniform(1300, 1800)), float(rng.uniform(600, 900))),
            "tall": (float(rng.uniform(600, 900)), float(rng.uniform(1300, 1800))),
            "small": (float(rng.uniform(600, 800)), float(rng.uniform(600, 800))),
            "large": (float(rng.uniform(1300, 1600)), float(rng.uniform(1300, 1600)))}[kind]
    tags.append(f"area:{kind}")
    x0 = round(float(rng.uniform(-1500, 500)), 1)
    y0 = round(float(rng.uniform(-1500, 500)), 1)
    return Bounds(x_min_m=x0, x_max_m=round(x0 + w, 1), y_min_m=y0, y_max_m=round(y0 + h, 1))


def _stations(rng: np.random.Generator, b: Bounds, tags: list[str]) -> list[BaseStation]:
    density = float(_choice(rng, (0.0, 2.0, 8.0, 26.0, 45.0), (0.1, 0.15, 0.2, 0.4, 0.15)))
    area = (b.x_max_m - b.x_min_m) * (b.y_max_m - b.y_min_m) / 1e6
    n = round(density * area)
    radius = float(_choice(rng, (60.0, float(rng.uniform(40, 150))), (0.6, 0.4)))
    tags.append(f"stations:{n}")
    return [BaseStation(id=f"bs{i:02d}", x_m=round(float(rng.uniform(b.x_min_m, b.x_max_m)), 2),
                        y_m=round(float(rng.uniform(b.y_min_m, b.y_max_m)), 2),
                        coverage_radius_m=round(radius, 1)) for i in range(n)]


def _zones(rng: np.random.Generator, b: Bounds, stations: list[BaseStation],
           tags: list[str]) -> list[NoFlyZone]:
    density = float(_choice(rng, (0.0, 8.0, 30.0, 30.0, 60.0, 100.0),
                            (0.08, 0.17, 0.25, 0.2, 0.2, 0.1)))
    area = (b.x_max_m - b.x_min_m) * (b.y_max_m - b.y_min_m) / 1e6
    n = round(density * area)
    big = bool(rng.random() < 0.25)
    tags.append(f"zones:{n}{'+big' if big else ''}")
    zones: list[NoFlyZone] = []
    for _ in range(40 * n):
        if len(zones) >= n:
            break
        x = round(float(rng.uniform(b.x_min_m, b.x_max_m)), 2)
        y = round(float(rng.uniform(b.y_min_m, b.y_max_m)), 2)
        covered = any(math.hypot(x - s.x_m, y - s.y_m) <= s.coverage_radius_m for s in stations)
        r = 25.0 if covered else 15.0
        if big and rng.random() < 0.15:
            r = float(rng.uniform(40, 110))
        if any(math.hypot(x - z.x_m, y - z.y_m) < r + z.radius_m for z in zones):
            continue
        zones.append(NoFlyZone(id=f"nfz{len(zones):03d}", x_m=x, y_m=y, radius_m=round(r, 1)))
    return zones


def _free(x: float, y: float, b: Bounds, zones: list[NoFlyZone], clear_m: float) -> bool:
    return b.contains(x, y) and all(
        math.hypot(x - z.x_m, y - z.y_m) > z.radius_m + clear_m for z in zones)


def _target(rng: np.random.Generator, b: Bounds, zones: list[NoFlyZone], start: Point2,
            R: float, tags: list[str]) -> Point2 | None:
    mode = str(_choice(rng, ("anywhere", "behind_zone", "near_zone", "near_edge"),
                       (0.35, 0.25, 0.15, 0.25)))
    if mode in ("behind_zone", "near_zone") and not zones:
        mode = "anywhere"
    for _ in range(400):
        if mode == "anywhere":
            x = float(rng.uniform(b.x_min_m, b.x_max_m))
            y = float(rng.uniform(b.y_min_m, b.y_max_m))
        elif mode in ("behind_zone", "near_zone"):
            z = zones[int(rng.integers(len(zones)))]
            if mode == "behind_zone":  # the zone between the approach and the target
                bearing = math.atan2(z.y_m - start.y_m, z.x_m - start.x_m)
                bearing += float(rng.uniform(-0.6, 0.6))
            else:
                bearing = float(rng.uniform(-math.pi, math.pi))
            d = z.radius_m + float(rng.uniform(1.0, 3.0)) * R
            x, y = z.x_m + d * math.cos(bearing), z.y_m + d * math.sin(bearing)
        else:  # within one to three turn radii of an edge (sometimes nearer)
            d = float(rng.uniform(1.0, 3.0) * R if rng.random() < 0.7 else rng.uniform(16, R))
            edge = int(rng.integers(4))
            u = float(rng.random())
            x = b.x_min_m + d if edge == 0 else b.x_max_m - d if edge == 1 else (
                b.x_min_m + u * (b.x_max_m - b.x_min_m))
            y = b.y_min_m + d if edge == 2 else b.y_max_m - d if edge == 3 else (
                b.y_min_m + u * (b.y_max_m - b.y_min_m))
        if (_free(x, y, b, zones, 8.0)
                and math.hypot(x - start.x_m, y - start.y_m) >= MIN_GAP_M):
            tags.append(f"target:{mode}")
            return Point2(x_m=round(x, 2), y_m=round(y, 2))
    return None


def _heading(rng: np.random.Generator, b: Bounds, start: Point2, target: Point2,
             tags: list[str]) -> float:
    mode = str(_choice(rng, ("any", "away", "edge"), (0.6, 0.2, 0.2)))
    tags.append(f"heading:{mode}")
    if mode == "away":
        h = math.atan2(start.y_m - target.y_m, start.x_m - target.x_m)
    elif mode == "edge":
        gaps = [start.x_m - b.x_min_m, b.x_max_m - start.x_m, start.y_m - b.y_min_m,
                b.y_max_m - start.y_m]
        h = (math.pi, 0.0, -math.pi / 2, math.pi / 2)[int(np.argmin(gaps))]
        h += float(rng.uniform(-0.4, 0.4))
    else:
        h = float(rng.uniform(-math.pi, math.pi))
    return round(math.degrees(h), 2)


def _probe(b: Bounds, stations: list[BaseStation], zones: list[NoFlyZone], start: Point2,
           target: Point2, heading: float, vehicle: VehicleSpec, wind: WindSpec
           ) -> MissionRequest:
    return MissionRequest(
        mission_id="probe", vehicle_id="uav1",
        start=StartPose(x_m=start.x_m, y_m=start.y_m, heading_deg=heading), target=target,
        map=MissionMap(bounds=b, base_stations=stations, no_fly_zones=zones), vehicle=vehicle,
        wind=wind)


def random_mission(seed: int) -> Drawn:
    """One seeded mission of the robustness benchmark (see the module docstring)."""
    rng = np.random.default_rng([seed, 0x5EED])
    tags: list[str] = []
    vehicle = VehicleSpec()
    R = vehicle.turn_radius_m
    for _attempt in range(50):
        tags.clear()
        b = _area(rng, tags)
        stations = _stations(rng, b, tags)
        zones = _zones(rng, b, stations, tags)
        start = None
        for _ in range(400):
            x = float(rng.uniform(b.x_min_m, b.x_max_m))
            y = float(rng.uniform(b.y_min_m, b.y_max_m))
            if _free(x, y, b, zones, vehicle.safety_radius_m + 1.0):
                start = Point2(x_m=round(x, 2), y_m=round(y, 2))
                break
        if start is None:
            continue
        target = _target(rng, b, zones, start, R, tags)
        if target is None:
            continue
        calm = rng.random() < 0.2
        wind = WindSpec(speed_m_s=0.0 if calm else round(float(rng.uniform(0, MAX_WIND_M_S)), 2),
                        towards_deg=round(float(rng.uniform(-180, 180)), 1))
        tags.append(f"wind:{wind.speed_m_s:.0f}")
        heading = _heading(rng, b, start, target, tags)
        # half the poses no flight can leave stay (they test the refusal); the others are
        # drawn again, as a user would turn a start heading that points out of the area
        keep = bool(rng.random() < 0.5)
        for _ in range(0 if keep else 8):
            probe = _probe(b, stations, zones, start, target, heading, vehicle, wind)
            if check_start_escape(probe) is None:
                break
            tags.pop()
            heading = _heading(rng, b, start, target, tags)
        weights: ObjectiveWeights | None = None
        ahp: AhpJudgment | None = None
        if rng.random() < 0.6:
            w = STEPS[int(rng.integers(3))]
            weights = ObjectiveWeights(w_target=w[0], w_connectivity=w[1])
            tags.append(f"weights:{w[0]}")
        else:
            ahp = AhpJudgment(dh_over_bsh=SAATY[int(rng.integers(len(SAATY)))])
            tags.append(f"ahp:{ahp.dh_over_bsh:.3g}")
        outage = None
        if stations and rng.random() < 0.15:
            outage = round(float(rng.uniform(8, 40)), 1)
            tags.append(f"max_outage:{outage:g}")
        req = MissionRequest(
            mission_id=f"robust-{seed}", vehicle_id="uav1",
            start=StartPose(x_m=start.x_m, y_m=start.y_m, heading_deg=heading),
            target=target, weights=weights, ahp=ahp, wind=wind,
            map=MissionMap(bounds=b, origin=ORIGIN, base_stations=stations, no_fly_zones=zones),
            vehicle=vehicle, planner=PlannerSettings(max_outage_s=outage),
        )
        return Drawn(seed, req, tuple(tags))
    raise RuntimeError(f"seed {seed}: could not draw a mission")


# -- the reference ---------------------------------------------------------------------------
ENTRY_MARGIN_M = 0.3
"""The start entries keep this beyond r_zone + r_uav (the plan check's zone margin): the flight
is judged against what the planner may fly there, not against the lattice's 2 m corridor."""

@dataclass(frozen=True)
class Reference:
    """The flight's reference: objective, its flight and disconnection time, which source, and
    the reference route's total turning (rad) from the start heading."""

    objective_s: float
    flight_time_s: float
    disconnection_time_s: float
    source: str
    turning_rad: float
    least_time_found: bool
    """Whether the continuous least-time flight (which stays inside the area and out of the
    zones) was found: a flight that stays inside exists."""
    outage_bound_met: bool | None = None
    """Under ``max_outage_s``: whether the reference meets the bound (None without one)."""


def objective(w: ObjectiveWeights, flight_s: float, disconnection_s: float) -> float:
    """J = W_o1 · flight time + W_o2 · disconnection time (eq. 37 in seconds)."""
    return w.w_target * flight_s + w.w_connectivity * disconnection_s


def _state_turning(states: list[int], track0: float) -> float:
    """Total absolute turning of a heading-lattice route's track directions θ_k, from the
    start's ground track."""
    seq = np.unwrap(np.concatenate([[track0], THETA[np.asarray(states, dtype=np.int64) % NK]]))
    return float(np.abs(np.diff(seq)).sum())


def turning_rad(psi: Array) -> float:
    """Total absolute turning of a heading history (rad)."""
    return float(np.abs(np.diff(np.unwrap(np.asarray(psi, float)))).sum())


def reference(request: MissionRequest, *, spacing_m: float = 10.0, margin_m: float = 2.0
              ) -> Reference:
    """J_ref of the module docstring; raises GuidanceInfeasible when the lattice finds no
    flyable route from the start state."""
    w = resolve_weights(request)
    lat, start, goals, extra = flyable_start(request, spacing_m, margin_m)
    entries = start_entries(request, lat, ENTRY_MARGIN_M)
    bound = request.planner.max_outage_s
    track0 = ground_track(math.radians(request.start.heading_deg),
                          request.vehicle.airspeed_m_s, *request.wind.components_m_s)
    cands: list[tuple[float, float, float, str, float]] = []
    multipliers = range(11) if bound is not None else range(1)
    for j in multipliers:
        wc = w.w_connectivity * 2.0**j if (w.w_connectivity or not j) else 0.01 * 2.0**j
        route = _from_start(lat, start, extra, track0, entries, goals, w.w_target, wc + 1e-4)
        if route is None:
            raise GuidanceInfeasible("target: no flyable route from the start state")
        nodes, entry = route
        f = route_figures(lat, nodes)
        longest = f.longest_outage_s + entry.trailing_outage_s
        if bound is not None and longest > bound:
            continue
        cands.append((objective(w, f.flight_time_s + entry.time_s,
                                f.disconnection_time_s + entry.outage_s),
                      f.flight_time_s + entry.time_s, f.disconnection_time_s + entry.outage_s,
                      "lattice", entry.turn_rad + _state_turning(nodes, THETA[nodes[0] % NK])))
        if bound is not None:
            break
    # the least-time flight from the lattice's shortest route, via the entries and from the
    # nearest start state: each solve keeps its guess's side of every zone (a local optimum),
    # and each is a flight of the vehicle model from the true start
    found = False
    for ents in ((entries, []) if entries else ([],)):
        route = _from_start(lat, start, extra, track0, ents, goals, 1.0, 1e-4)
        if route is None:
            continue
        nodes, entry = route
        px, py = lat.xy(np.asarray(nodes) // NK)
        ls = fly_min_time(request, px, py, route_figures(lat, nodes).flight_time_s
                          + entry.time_s)
        if ls is None:
            continue
        found = True
        m = ls.metrics
        if bound is None or m.longest_outage_s <= bound:
            cands.append((objective(w, m.flight_time_s, m.disconnection_time_s),
                          m.flight_time_s, m.disconnection_time_s, "least_time",
                          turning_rad(ls.psi_rad)))
    if not cands:  # nothing meets the outage bound: judge against the unconstrained optimum
        free = reference(request.model_copy(update={"planner": request.planner.model_copy(
            update={"max_outage_s": None})}), spacing_m=spacing_m, margin_m=margin_m)
        return Reference(free.objective_s, free.flight_time_s, free.disconnection_time_s,
                         free.source, free.turning_rad, free.least_time_found, False)
    best = min(cands, key=lambda c: c[0])
    return Reference(best[0], best[1], best[2], best[3], best[4], found,
                     None if bound is None else True)


def _from_start(lat: HeadingLattice, start: int, extra_s: float, track0: float,
                entries: list[Entry],
                goals: NDArray[np.int64], w_time: float, w_outage: float
                ) -> tuple[list[int], Entry] | None:
    """The optimal lattice route from the true start: over the flown entries
    (planners/start_fan.py) when any reaches a goal, else from the nearest start state (its
    straight leg ``extra_s`` and the turn from the start track ``track0`` to its direction as
    the entry); the route's states and its entry."""
    graph = lat.matrix(w_time, w_outage)
    if entries:
        n = graph.shape[0]
        dist, pred = dijkstra(entry_matrix(graph, entries, w_time, w_outage), indices=n,
                              return_predecessors=True)
        if np.isfinite(dist[goals]).any():
            goal = int(goals[np.argmin(dist[goals])])
            nodes = lattice_path(pred, n, goal, forward=True)[1:]
            entry = min((e for e in entries if e.state == nodes[0]),
                        key=lambda e: w_time * e.time_s + w_outage * e.outage_s)
            return nodes, entry
    dist, pred = dijkstra(graph, indices=start, return_predecessors=True)
    if not np.isfinite(dist[goals]).any():
        return None
    goal = int(goals[np.argmin(dist[goals])])
    turn = abs((float(THETA[start % NK]) - track0 + math.pi) % (2 * math.pi) - math.pi)
    return lattice_path(pred, start, goal, forward=True), Entry(start, extra_s, 0.0, 0.0, turn)


# -- judging ---------------------------------------------------------------------------------
LOOP_RAD = 2 * math.pi
"""A flight loops when it turns more than one full circle beyond its reference route."""
GAP_GOAL = 0.15
GAP_ALL = 0.30


@dataclass(frozen=True)
class Judgement:
    """One flight against its reference: the objective gap J / J_ref − 1, the turning beyond
    the reference route's (rad), and what is wrong (empty: nothing)."""

    gap: float
    turn_excess_rad: float
    failures: tuple[str, ...]


def judge(request: MissionRequest, metrics: MissionMetrics, psi_rad: Array, t_s: Array,
          ref: Reference | None) -> Judgement:
    """The flight (its metrics and heading history) against ``ref``: arrival, incursions, time
    outside the area, a loop, an objective above ``GAP_ALL``."""
    w = resolve_weights(request)
    j = objective(w, metrics.flight_time_s, metrics.disconnection_time_s)
    turn = turning_rad(psi_rad[t_s <= metrics.flight_time_s + 1e-9])
    gap = j / ref.objective_s - 1.0 if ref is not None else math.nan
    excess = turn - ref.turning_rad if ref is not None else math.nan
    out = []
    if not metrics.reached:
        out.append("not arrived")
    if metrics.nfz_incursions:
        out.append(f"{metrics.nfz_incursions} incursions")
    if metrics.outside_area_s > 0:
        out.append(f"{metrics.outside_area_s:.1f} s outside")
    if math.isfinite(excess) and excess > LOOP_RAD:
        out.append(f"loop ({excess / (2 * math.pi):.1f} turns)")
    if math.isfinite(gap) and gap > GAP_ALL:
        out.append(f"gap {gap:+.0%}")
    return Judgement(gap, excess, tuple(out))


def refusal_failures(reason: str, ref: Reference | None) -> tuple[str, ...]:
    """What is wrong with a refusal: a reference that meets what was refused."""
    if ref is None:
        return ()
    if reason.startswith("planner.max_outage_s"):
        return ("refused although a route meets the outage bound",) if ref.outage_bound_met \
            else ()
    if ref.least_time_found:
        return ("refused although a flight inside the area exists",)
    return ()


__all__ = ["GAP_ALL", "GAP_GOAL", "LOOP_RAD", "MIN_GAP_M", "Drawn", "Judgement", "Reference",
           "judge", "objective", "random_mission", "reference", "refusal_failures",
           "turning_rad"]
