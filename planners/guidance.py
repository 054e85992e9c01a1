"""Global guidance over the whole map (docs/formulation.md, planner §3): a 16-connected
lattice graph.

Nodes are the points of a square lattice (``spacing_m``, default 10 m) inside the area (eq. 49);
each node links to its 16 neighbours at offsets (±1, 0), (±1, ±1), (±2, ±1) and their
transposes. An edge is blocked when any point of it comes within r_area + r_uav + ``margin_m`` of
a no-fly zone (eq. 50). Its cost is the paper's scalarised objective in physical units

    c = W_o1 · (flight time at the wind-corrected ground speed) + W_o2 · (time outside coverage)

with the ground speed along direction θ under wind (W, ω) (eq. 28)
v_g = W cos(θ − ω) + sqrt(v² − W² sin²(θ − ω)). Dijkstra from the target gives the cost-to-go V
of every node (the NLP's terminal cost); a weight sweep gives the lower envelope of the trade-off
between flight time and disconnection time (the convex hull of the supported points, a lower
bound on what any path on the graph can do).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners.cache import LruCache
from schemas.mission import MissionRequest, ObjectiveWeights

Array = NDArray[np.float64]

OFFSETS: tuple[tuple[int, int], ...] = tuple(
    (di, dj)
    for di, dj in {
        (a * s1, b * s2)
        for a, b in ((1, 0), (0, 1), (1, 1), (2, 1), (1, 2))
        for s1 in (1, -1)
        for s2 in (1, -1)
    }
)
"""The 16 lattice moves (unique signed offsets)."""

RASTER_M = 2.0
"""Resolution of the coverage / clearance rasters used to score edges."""
SAMPLE_M = 2.0
"""Spacing of the points at which an edge is scored."""


class GuidanceInfeasible(ValueError):
    """No route exists on the lattice (target enclosed, or the outage bound cannot be met)."""


def ground_speed(theta_rad: Array, airspeed: float, wind_x: float, wind_y: float) -> Array:
    """Ground speed along track θ with a crab angle that cancels the cross wind (eq. 28)."""
    w = math.hypot(wind_x, wind_y)
    om = math.atan2(wind_y, wind_x)
    rel = theta_rad - om
    cross = w * np.sin(rel)
    return np.asarray(w * np.cos(rel) + np.sqrt(np.maximum(airspeed**2 - cross**2, 1e-9)))


@dataclass
class Lattice:
    """Scored lattice of one map, wind and margin: edges with time, outage time and blocking."""

    x0: float
    y0: float
    h: float
    nx: int
    ny: int
    src: NDArray[np.int64]
    dst: NDArray[np.int64]
    time_s: Array
    outage_s: Array
    node_free: NDArray[np.bool_]
    node_covered: NDArray[np.bool_]
    per_node: ClassVar[int] = 1
    """Graph states per lattice node (the heading lattice has one per track direction)."""

    @property
    def n_states(self) -> int:
        return self.nx * self.ny * self.per_node

    def index(self, x_m: float, y_m: float) -> int:
        i = int(np.clip(round((x_m - self.x0) / self.h), 0, self.nx - 1))
        j = int(np.clip(round((y_m - self.y0) / self.h), 0, self.ny - 1))
        return j * self.nx + i

    def xy(self, node: NDArray[np.int64] | int) -> tuple[Array, Array]:
        n = np.asarray(node)
        return self.x0 + (n % self.nx) * self.h, self.y0 + (n // self.nx) * self.h

    def nearest_free(self, x_m: float, y_m: float) -> int:
        """The free node closest to a point (the start or the target)."""
        gx, gy = self.xy(np.arange(self.nx * self.ny))
        d = np.hypot(gx - x_m, gy - y_m)
        d[~self.node_free] = np.inf
        return int(np.argmin(d))

    def window(self, cx: float, cy: float, half: int, step: int
               ) -> tuple[float, float, NDArray[np.int64], NDArray[np.int64], Array]:
        """A (2·half+1)² sub-lattice of stride ``step`` around (cx, cy): its origin (x, y), the
        column and row indices clipped to the map, and each node's distance beyond the map
        (rows y, columns x)."""
        i0 = round((cx - self.x0) / self.h) - half * step
        j0 = round((cy - self.y0) / self.h) - half * step
        ii = i0 + step * np.arange(2 * half + 1)
        jj = j0 + step * np.arange(2 * half + 1)
        ic, jc = np.clip(ii, 0, self.nx - 1), np.clip(jj, 0, self.ny - 1)
        beyond = self.h * np.hypot((ii - ic)[None, :], (jj - jc)[:, None])
        return self.x0 + i0 * self.h, self.y0 + j0 * self.h, ic, jc, beyond

    def value_patch(self, value: Array, cx: float, cy: float, half: int, step: int,
                    w_target: float, airspeed: float) -> tuple[float, float, Array]:
        """A cost-to-go ``value`` (rows y, columns x) on :meth:`window`: origin and values, a
        node beyond the map taking its nearest map node's value plus twice the flight time of
        the distance to it at ``w_target``."""
        ox, oy, ic, jc, beyond = self.window(cx, cy, half, step)
        return ox, oy, value[np.ix_(jc, ic)] + beyond * w_target / airspeed * 2.0

    @cached_property
    def _edge_keys(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        keys = self.src * self.n_states + self.dst
        return keys, np.argsort(keys)

    def edges(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.int64]:
        """Indices of the edges a[i] → b[i] (each must exist)."""
        keys, order = self._edge_keys
        return np.asarray(order[np.searchsorted(keys, a * self.n_states + b, sorter=order)])

    def matrix(self, w_time: float, w_outage: float, reverse: bool = False) -> csr_matrix:
        cost = w_time * self.time_s + w_outage * self.outage_s + 1e-9
        n = self.n_states
        a, b = (self.dst, self.src) if reverse else (self.src, self.dst)
        return csr_matrix((cost, (a, b)), shape=(n, n))


def zone_coverage_rasters(request: MissionRequest, inflate_m: float
             ) -> tuple[Array, Array, float, float, int, int]:
    b = request.map.bounds
    nx = math.ceil((b.x_max_m - b.x_min_m) / RASTER_M) + 1
    ny = math.ceil((b.y_max_m - b.y_min_m) / RASTER_M) + 1
    gx = b.x_min_m + RASTER_M * np.arange(nx)
    gy = b.y_min_m + RASTER_M * np.arange(ny)
    blocked = np.zeros((ny, nx), dtype=bool)
    for z in request.map.no_fly_zones:
        _paint(blocked, gx, gy, z.x_m, z.y_m, z.radius_m + inflate_m)
    cov = np.zeros((ny, nx), dtype=bool)
    for s in request.map.base_stations:
        _paint(cov, gx, gy, s.x_m, s.y_m, s.coverage_radius_m)
    return blocked.astype(float), cov.astype(float), b.x_min_m, b.y_min_m, nx, ny


def _paint(r: NDArray[np.bool_], gx: NDArray[np.floating[Any]], gy: NDArray[np.floating[Any]],
           cx: float, cy: float, rad: float) -> None:
    """Set the cells of ``r`` (rows y, columns x) within ``rad`` of (cx, cy): only the disc's
    bounding box is visited, so a map's cost grows with the discs' areas, not their number
    times the raster's."""
    i0, i1 = np.searchsorted(gx, cx - rad), np.searchsorted(gx, cx + rad, side="right")
    j0, j1 = np.searchsorted(gy, cy - rad), np.searchsorted(gy, cy + rad, side="right")
    if i0 >= i1 or j0 >= j1:
        return
    dx, dy = gx[i0:i1] - cx, gy[j0:j1] - cy
    r[j0:j1, i0:i1] |= dx[None, :] ** 2 + dy[:, None] ** 2 <= rad**2


LATTICES: LruCache[Lattice] = LruCache(8)
"""Scored lattices kept per process: missions on one map and wind share one (the target enters
only through Dijkstra), so a new mission costs a graph search, not a re-scoring (~0.1 s, 4.6 MB
on the default map)."""


def build_lattice(request: MissionRequest, *, spacing_m: float = 10.0, margin_m: float = 8.0,
                  wind: tuple[float, float] | None = None) -> Lattice:
    """Score every lattice edge for this map, wind and clearance margin (shared, read-only)."""
    m = request.map
    w = wind if wind is not None else request.wind.components_m_s
    key = json.dumps([
        m.bounds.model_dump(), [(z.x_m, z.y_m, z.radius_m) for z in m.no_fly_zones],
        [(st.x_m, st.y_m, st.coverage_radius_m) for st in m.base_stations],
        request.vehicle.safety_radius_m, request.vehicle.airspeed_m_s, spacing_m, margin_m,
        list(w)], sort_keys=True)
    return LATTICES.get(key, lambda: _score_lattice(request, spacing_m=spacing_m,
                                                    margin_m=margin_m, wind=w))


def _score_lattice(request: MissionRequest, *, spacing_m: float, margin_m: float,
                   wind: tuple[float, float]) -> Lattice:
    """The scored lattice, its arrays read-only (it is shared by the missions on the map)."""
    b = request.map.bounds
    nx = math.floor((b.x_max_m - b.x_min_m) / spacing_m) + 1
    ny = math.floor((b.y_max_m - b.y_min_m) / spacing_m) + 1
    inflate = request.vehicle.safety_radius_m + margin_m
    blocked, cov, rx0, ry0, rnx, rny = zone_coverage_rasters(request, inflate)
    wx, wy = wind

    def lookup(r: Array, px: NDArray[np.floating], py: NDArray[np.floating]) -> Array:
        i = np.clip(np.rint((px - rx0) / RASTER_M).astype(int), 0, rnx - 1)
        j = np.clip(np.rint((py - ry0) / RASTER_M).astype(int), 0, rny - 1)
        return np.asarray(r[j, i])

    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny))
    ii, jj = gi.ravel(), gj.ravel()
    node_x = np.asarray(b.x_min_m + ii * spacing_m, dtype=float)
    node_y = np.asarray(b.y_min_m + jj * spacing_m, dtype=float)
    node_free = lookup(blocked, node_x, node_y) < 0.5
    node_cov = lookup(cov, node_x, node_y) > 0.5
    srcs, dsts, times, outs = [], [], [], []
    for di, dj in OFFSETS:
        i2, j2 = ii + di, jj + dj
        ok = (i2 >= 0) & (i2 < nx) & (j2 >= 0) & (j2 < ny)
        s = (jj * nx + ii)[ok]
        d = (j2 * nx + i2)[ok]
        length = spacing_m * math.hypot(di, dj)
        k = max(2, math.ceil(length / SAMPLE_M) + 1)
        f = np.linspace(0.0, 1.0, k)
        px = node_x[s][:, None] + f[None, :] * di * spacing_m
        py = node_y[s][:, None] + f[None, :] * dj * spacing_m
        free = lookup(blocked, px, py).max(axis=1) < 0.5
        outfrac = 1.0 - lookup(cov, 0.5 * (px[:, 1:] + px[:, :-1]),
                               0.5 * (py[:, 1:] + py[:, :-1])).mean(axis=1)
        t = length / float(ground_speed(np.array(math.atan2(dj, di)), request.vehicle.airspeed_m_s,
                                        wx, wy))
        srcs.append(s[free])
        dsts.append(d[free])
        times.append(np.full(int(free.sum()), t))
        outs.append(t * outfrac[free])
    lat = Lattice(
        x0=b.x_min_m, y0=b.y_min_m, h=spacing_m, nx=nx, ny=ny,
        src=np.concatenate(srcs), dst=np.concatenate(dsts),
        time_s=np.concatenate(times), outage_s=np.concatenate(outs),
        node_free=node_free, node_covered=node_cov,
    )
    for arr in (lat.src, lat.dst, lat.time_s, lat.outage_s, lat.node_free, lat.node_covered):
        arr.setflags(write=False)
    return lat


def lattice_path(pred: NDArray[np.int32], start: int, goal: int, forward: bool) -> list[int]:
    """Node sequence start → goal from Dijkstra predecessors."""
    out = []
    if forward:  # predecessors rooted at start
        n = goal
        while n >= 0 and n != start:
            out.append(n)
            n = int(pred[n])
        if n != start:
            return []
        out.append(start)
        return out[::-1]
    n = start  # rooted at goal on the reversed graph: pred points towards the goal
    while n >= 0 and n != goal:
        out.append(n)
        n = int(pred[n])
    if n != goal:
        return []
    out.append(goal)
    return out


@dataclass
class RouteFigures:
    """Flight time and disconnection time of a lattice route (summed edge scores)."""

    flight_time_s: float
    disconnection_time_s: float
    longest_outage_s: float
    nodes: list[int] = field(default_factory=list)


def route_figures(lat: Lattice, nodes: list[int]) -> RouteFigures:
    """Summed edge figures of a state sequence (nodes, or node·per_node + k states)."""
    b = np.asarray(nodes[1:], dtype=np.int64)
    k = lat.edges(np.asarray(nodes[:-1], dtype=np.int64), b)
    t, oe = lat.time_s[k], lat.outage_s[k]
    run = longest = 0.0
    for te, o, dst in zip(t, oe, b // lat.per_node, strict=True):
        run += float(o)
        longest = max(longest, run)
        if o < te - 1e-12:  # the edge touches coverage: the run ends, or starts inside it
            run = 0.0 if lat.node_covered[dst] else float(o)
    return RouteFigures(float(t.sum()), float(oe.sum()), longest, nodes)


def least_longest_outage_feasible(request: MissionRequest, bound_s: float, *,
                                  spacing_m: float = 20.0, margin_m: float = 4.0) -> bool:
    """Whether some lattice route keeps every single outage ≤ ``bound_s`` (exact up to the
    discretisation: a layered graph over (node, outage-so-far in steps of δ), rounded up, so a
    "feasible" answer is conservative)."""
    lat = build_lattice(request, spacing_m=spacing_m, margin_m=margin_m)
    n = lat.nx * lat.ny
    delta = max(0.25, bound_s / 80.0)
    L = math.floor(bound_s / delta + 1e-9)
    full = lat.outage_s >= lat.time_s - 1e-12
    none = lat.outage_s <= 1e-12
    cov_dst = lat.node_covered[lat.dst]
    rows, cols, costs = [], [], []
    for lvl in range(L + 1):
        run = lvl * delta
        new_run = np.where(none | (~full & cov_dst), 0.0,
                           np.where(full, run + lat.outage_s, lat.outage_s))
        ok = np.where(~full & ~none & cov_dst, run + lat.outage_s <= bound_s + 1e-9,
                      new_run <= bound_s + 1e-9)
        new_lvl = np.ceil(new_run / delta - 1e-9).astype(np.int64)
        ok &= new_lvl <= L
        rows.append(lvl * n + lat.src[ok])
        cols.append(new_lvl[ok] * n + lat.dst[ok])
        costs.append(lat.time_s[ok])
    size = (L + 1) * n
    g = csr_matrix((np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(size, size))
    start = lat.nearest_free(request.start.x_m, request.start.y_m)
    goal = lat.nearest_free(request.target.x_m, request.target.y_m)
    dist = dijkstra(g, indices=start)  # level 0 at the start
    return bool(np.isfinite(dist.reshape(L + 1, n)[:, goal]).any())


class Guidance:
    """Cost-to-go field V(x, y) to the target for one request's weights and wind.

    With ``planner.max_outage_s`` the connectivity weight is raised (W_o2 · 2^j, j = 0 … 10,
    a Lagrangian search) until the optimal route's longest outage meets the bound; when no
    multiplier does, the layered-graph test decides: infeasible → :class:`GuidanceInfeasible`
    naming the field, feasible → the largest multiplier's field is used and
    ``outage_bound_met`` is False.
    """

    route: RouteFigures
    route_nodes: list[int]

    def __init__(self, request: MissionRequest, weights: ObjectiveWeights, *,
                 spacing_m: float = 10.0, margin_m: float = 8.0) -> None:
        bound = request.planner.max_outage_s
        self.outage_bound_met: bool | None = None
        if bound is not None:
            for j in range(11):
                wc = weights.w_connectivity * 2.0**j
                if j and weights.w_connectivity == 0.0:
                    wc = 0.01 * 2.0**j
                g = Guidance(request.model_copy(update={"planner": request.planner.model_copy(
                    update={"max_outage_s": None})}),
                    ObjectiveWeights(w_target=weights.w_target / (weights.w_target + wc),
                                     w_connectivity=wc / (weights.w_target + wc)),
                    spacing_m=spacing_m, margin_m=margin_m)
                if g.route.longest_outage_s <= bound:
                    self.__dict__.update(g.__dict__)
                    self.request, self.weights, self.outage_bound_met = request, weights, True
                    return
            if not least_longest_outage_feasible(request, bound):
                raise GuidanceInfeasible(
                    f"planner.max_outage_s: no route keeps every outage within {bound:g} s "
                    f"(the lattice's best needs longer)")
            self.__dict__.update(g.__dict__)
            self.request, self.weights, self.outage_bound_met = request, weights, False
            return
        self.request = request
        self.weights = weights
        self.field_weights = weights
        """The weights the field was computed for (raised W_o2 under ``max_outage_s``)."""
        lat = None
        for m in (margin_m, margin_m / 2, 1.0):  # narrow gaps: retry with a smaller margin
            lat = build_lattice(request, spacing_m=spacing_m, margin_m=m)
            self.margin_m = m
            goal = lat.nearest_free(request.target.x_m, request.target.y_m)
            start = lat.nearest_free(request.start.x_m, request.start.y_m)
            dist, pred = dijkstra(lat.matrix(weights.w_target, weights.w_connectivity, True),
                                  indices=goal, return_predecessors=True)
            if np.isfinite(dist[start]):
                break
        assert lat is not None
        if not np.isfinite(dist[start]):
            raise GuidanceInfeasible(
                "target: no route from the start to the target clears the no-fly zones"
            )
        self.lattice = lat
        self.goal = goal
        self.start = start
        self.pred = pred
        v = dist.reshape(lat.ny, lat.nx)
        self.value = fill_blocked(v, lat.h / request.vehicle.airspeed_m_s * 3.0)
        self.route_nodes = lattice_path(pred, start, goal, forward=False)
        self.route = route_figures(lat, self.route_nodes)

    def route_xy(self) -> tuple[Array, Array]:
        return self.lattice.xy(np.asarray(self.route_nodes))

    def patch(self, cx: float, cy: float, half: int, step: int) -> tuple[float, float, Array]:
        """Values on a (2·half+1)² sub-lattice of stride ``step`` around (cx, cy).

        Returns the patch origin (x, y) and the values, row-major in y then x. Nodes outside the
        map take the value of the nearest map node plus the cost of the distance to it.
        """
        return self.lattice.value_patch(self.value, cx, cy, half, step, self.weights.w_target,
                                        self.request.vehicle.airspeed_m_s)

    def value_at(self, x_m: float, y_m: float) -> float:
        """Bilinear interpolation of V (for diagnostics and tests)."""
        lat = self.lattice
        fx = np.clip((x_m - lat.x0) / lat.h, 0, lat.nx - 1.000001)
        fy = np.clip((y_m - lat.y0) / lat.h, 0, lat.ny - 1.000001)
        i, j = int(fx), int(fy)
        a, b = fx - i, fy - j
        v = self.value
        return float((1 - a) * (1 - b) * v[j, i] + a * (1 - b) * v[j, i + 1]
                     + (1 - a) * b * v[j + 1, i] + a * b * v[j + 1, i + 1])


def fill_blocked(v: Array, step_cost: float) -> Array:
    """Replace unreachable (infinite) values by their finite neighbours' maximum plus a step
    cost, repeatedly, so the field stays finite and rises into the zones."""
    v = v.copy()
    for _ in range(12):
        bad = ~np.isfinite(v)
        if not bad.any():
            break
        p = np.pad(np.where(bad, -np.inf, v), 1, constant_values=-np.inf)
        nb = np.max(np.stack([p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]]), axis=0)
        fill = bad & np.isfinite(nb)
        v[fill] = nb[fill] + step_cost
    finite = np.isfinite(v)
    if not finite.all():
        v[~finite] = (v[finite].max() if finite.any() else 0.0) + step_cost
    return v


@dataclass
class EnvelopePoint:
    w_time: float
    flight_time_s: float
    disconnection_time_s: float
    longest_outage_s: float
    source: str = "lattice"
    """``lattice``: an optimal lattice route; ``least_time``: the continuous least-time flight
    (planners/min_time.py)."""


@dataclass
class Envelope:
    """Supported points of the lattice trade-off and their lower convex hull."""

    points: list[EnvelopePoint]
    hull_t: Array
    hull_d: Array

    @property
    def shortest_flight_s(self) -> float:
        return float(self.hull_t.min())

    def disconnection_at(self, flight_time_s: float) -> float:
        """Least disconnection for a flight-time budget. Below the shortest point the value at
        it is returned: lattice routes are ~1 % longer than the continuous shortest path (16
        headings), so a flown path can be slightly shorter. (The flyable envelope's shortest
        point is the continuous least-time flight, planners/min_time.py.)"""
        return float(np.interp(flight_time_s, self.hull_t, self.hull_d))


def lower_envelope(request: MissionRequest, *, n_weights: int = 41, spacing_m: float = 10.0,
                   margin_m: float = 2.0) -> Envelope:
    """The graph's trade-off: for each weight, the optimal route's (flight, disconnection) time.

    The lower convex hull of these points is returned as the envelope (flight-time budget →
    least disconnection). The margin is small (r_uav + 2 m) so the envelope is a near-physical
    limit, not the guidance's conservative corridor.
    """
    lat = build_lattice(request, spacing_m=spacing_m, margin_m=margin_m)
    start = lat.nearest_free(request.start.x_m, request.start.y_m)
    goal = lat.nearest_free(request.target.x_m, request.target.y_m)
    # ends: straight links from the true start/target to their lattice nodes
    v = request.vehicle.airspeed_m_s
    sx, sy = lat.xy(start)
    gx, gy = lat.xy(goal)
    extra = (math.hypot(float(sx) - request.start.x_m, float(sy) - request.start.y_m)
             + max(0.0, math.hypot(float(gx) - request.target.x_m, float(gy) - request.target.y_m)
                   - request.planner.arrival_radius_m)) / v
    return weight_sweep(lat, start, np.array([goal]), extra, n_weights,
                        "target: no route from the start to the target on the lattice")


def weight_sweep(lat: Lattice, start: int, goals: NDArray[np.int64], extra_s: float,
                 n_weights: int, infeasible: str) -> Envelope:
    """For each weight W_o1 (geometric towards 1, plus 1 and 0), the optimal path from
    ``start`` to the cheapest of ``goals``: its (flight + ``extra_s``, disconnection) time;
    distinct paths only, and their lower convex hull."""
    pts: list[EnvelopePoint] = []
    seen: set[tuple[int, ...]] = set()
    ws = 1.0 - np.geomspace(1e-3, 1.0, n_weights)[::-1] + 1e-3
    for w in np.clip(np.concatenate([[1.0], ws, [0.0]]), 0.0, 1.0):
        dist, pred = dijkstra(lat.matrix(float(w), 1.0 - float(w) + 1e-4), indices=start,
                              return_predecessors=True)
        if not np.isfinite(dist[goals]).any():
            raise GuidanceInfeasible(infeasible)
        goal = int(goals[np.argmin(dist[goals])])
        nodes = lattice_path(pred, start, goal, forward=True)
        key = tuple(nodes)
        if key in seen:
            continue
        seen.add(key)
        f = route_figures(lat, nodes)
        pts.append(EnvelopePoint(float(w), f.flight_time_s + extra_s, f.disconnection_time_s,
                                 f.longest_outage_s))
    hull_t, hull_d = lower_hull([(p.flight_time_s, p.disconnection_time_s) for p in pts])
    return Envelope(pts, hull_t, hull_d)


def lower_hull(points: list[tuple[float, float]]) -> tuple[Array, Array]:
    """Lower-left convex hull (non-increasing in disconnection as flight time grows)."""
    pts = sorted(set(points))
    hull: list[tuple[float, float]] = []
    for p in pts:
        if hull and p[1] >= hull[-1][1]:
            continue  # dominated: more flight, no less disconnection
        while len(hull) >= 2:
            (x1, y1), (x2, y2) = hull[-2], hull[-1]
            if (x2 - x1) * (p[1] - y1) - (y2 - y1) * (p[0] - x1) <= 0:
                hull.pop()
            else:
                break
        hull.append(p)
    a = np.array(hull)
    return a[:, 0], a[:, 1]


__all__ = [
    "Envelope",
    "EnvelopePoint",
    "Guidance",
    "GuidanceInfeasible",
    "Lattice",
    "build_lattice",
    "ground_speed",
    "lower_envelope",
]
