"""A flyable guidance lattice: position × track direction with turn-radius primitives
(docs/formulation.md, planner §3).

States are (node, k): a point of the square lattice (``spacing_m``) and one of the 16 track
directions θ_k of the lattice moves (0°, 26.6°, 45°, …). From each state up to five motion
primitives leave: straight along θ_k to the next lattice point, and turns to θ_{k±1} (the
tightest corner and the earliest turn), each a straight segment and a circular arc that ends on
a lattice point with the new direction. The arc's ground radius is at least the wind-corrected
turn radius over the headings it sweeps,

    R_g(θ) = v_g(θ)² / (g · tan φ_guide · cos c(θ)),   sin c = W sin(θ − ω) / v,

the tightest ground-track curvature of a coordinated turn at bank φ_guide under steady wind
(eq. 24–29: the ground acceleration v·ψ̇ = g tan φ is perpendicular to the air velocity, c is the
crab angle). φ_guide = ``BANK_FRACTION`` · φ_max leaves the horizon NLP room to correct. Edge
costs are those of the heading-free lattice (planners/guidance.py): W_o1 · flight time at the
wind-corrected ground speed + W_o2 · time outside coverage, integrated along the primitive.

Dijkstra from every state within the arrival radius of the target gives V(x, y, θ), the
cost-to-go of a flyable path (the horizon NLP's terminal cost); a weight sweep from the start
state gives the flyable lower envelope of the trade-off (docs/formulation.md, planner §3).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import minimum_filter
from scipy.sparse.csgraph import dijkstra

from planners.cache import LruCache
from planners.guidance import (
    OFFSETS,
    SAMPLE_M,
    Envelope,
    EnvelopePoint,
    GuidanceInfeasible,
    Lattice,
    fill_blocked,
    ground_speed,
    lattice_path,
    lower_hull,
    weight_sweep,
    zone_coverage_rasters,
)
from planners.guidance import RASTER_M as _RASTER_M
from planners.min_time import MinTimeFlight, fly_min_time
from schemas.common import STANDARD_GRAVITY_M_S2
from schemas.mission import MissionRequest, ObjectiveWeights

Array = NDArray[np.float64]
G = STANDARD_GRAVITY_M_S2

DIRS: tuple[tuple[int, int], ...] = tuple(sorted(OFFSETS, key=lambda o: math.atan2(o[1], o[0])
                                                 % (2 * math.pi)))
"""The 16 lattice moves ordered by direction: track direction k is that of DIRS[k]."""
NK = len(DIRS)
THETA = np.array([math.atan2(dj, di) for di, dj in DIRS])
BANK_FRACTION = 0.95
"""The guidance plans its turns at this fraction of the bank limit (28.5° of 30°)."""
MAX_CELLS = 24
"""Turn primitives end within this many lattice cells of their start."""
EXCESS_CAP = 0.25
"""V(x, y, θ) is capped at the node's best direction plus this fraction of the cost of two full
turns (W_o1 + W_o2)·2·2πR/v: a direction the lattice cannot continue from (its primitives are
50–70 m long) is usually still flyable by a sharper turn, and uncapped (a full loop) the field
is too rough for the NLP (docs/formulation.md, planner §2)."""
UNIFORM_HEADINGS = 16
EXCESS_SMOOTH_NODES = 5
"""The heading excess H is the least of H over this many nodes square around a node (per
direction) before the NLP's coarse knots sample it: single-state lattice artefacts (a state
whose few primitives all run into a zone) are not the broad penalty H is for."""
"""V is resampled to this many uniform track directions for the NLP's periodic spline."""


class FlownEntry(Protocol):
    """A flown way into a lattice state (planners/start_fan.py ``Entry``)."""

    @property
    def state(self) -> int: ...
    @property
    def time_s(self) -> float: ...
    @property
    def outage_s(self) -> float: ...
    @property
    def turn_rad(self) -> float: ...
    @property
    def x_m(self) -> NDArray[np.float64]: ...
    @property
    def y_m(self) -> NDArray[np.float64]: ...


def ground_track(psi_rad: float, airspeed: float, wind_x: float, wind_y: float) -> float:
    """The ground track of air heading ψ under the steady wind (eq. 28)."""
    return math.atan2(airspeed * math.sin(psi_rad) + wind_y,
                      airspeed * math.cos(psi_rad) + wind_x)


def direction_offsets(track_rad: float) -> Array:
    """|θ_k − track| of the NK lattice directions, wrapped to [0, π]."""
    return np.abs((THETA - track_rad + math.pi) % (2 * math.pi) - math.pi)


def ground_turn_radius(theta: Array, airspeed: float, bank_rad: float, wind_x: float,
                       wind_y: float) -> Array:
    """R_g(θ): the tightest ground-track radius at track θ (module docstring)."""
    w = math.hypot(wind_x, wind_y)
    om = math.atan2(wind_y, wind_x)
    sin_c = np.clip(w * np.sin(theta - om) / airspeed, -0.99, 0.99)
    vg = ground_speed(theta, airspeed, wind_x, wind_y)
    return np.asarray(vg**2 / (G * math.tan(bank_rad) * np.sqrt(1.0 - sin_c**2)))


@dataclass(frozen=True)
class Primitive:
    """A motion primitive from direction k: the lattice offset it ends at, its end direction and
    samples along it (offsets from the start, track direction, arc length of each sample)."""

    k_end: int
    di: int
    dj: int
    px: Array
    py: Array
    theta: Array
    ds: Array


def _sampled(segments: list[tuple[str, float, float]], theta0: float, turn: int
             ) -> tuple[Array, Array, Array, Array]:
    """Samples every ≤ SAMPLE_M along straight ('s', length) and arc ('a', radius, angle)
    segments, midpoint rule: positions, directions, lengths."""
    x = y = 0.0
    th = theta0
    px, py, pt, ds = [], [], [], []
    for kind, a, b in segments:
        length = a if kind == "s" else a * b
        n = max(1, math.ceil(length / SAMPLE_M))
        step = length / n
        for _ in range(n):
            if kind == "s":
                mx, my, mt = x + 0.5 * step * math.cos(th), y + 0.5 * step * math.sin(th), th
                x += step * math.cos(th)
                y += step * math.sin(th)
            else:
                dth = turn * step / a
                mt = th + 0.5 * dth
                mx = x + a * turn * (math.sin(th + 0.5 * dth) - math.sin(th))
                my = y - a * turn * (math.cos(th + 0.5 * dth) - math.cos(th))
                x, y = (x + a * turn * (math.sin(th + dth) - math.sin(th)),
                        y - a * turn * (math.cos(th + dth) - math.cos(th)))
                th += dth
            px.append(mx)
            py.append(my)
            pt.append(mt)
            ds.append(step)
    return np.array(px), np.array(py), np.array(pt), np.array(ds)


def primitives(h: float, radius: Callable[[Array], Array]) -> list[list[Primitive]]:
    """For each direction k: straight, and turns to k+1 and k−1 (the tightest corner and the
    earliest turn) whose arc radius is at least the largest R(θ) over the track directions the
    arc sweeps."""
    out: list[list[Primitive]] = []
    cells = np.arange(-MAX_CELLS, MAX_CELLS + 1)
    A, B = np.meshgrid(cells, cells, indexing="ij")
    for k in range(NK):
        di, dj = DIRS[k]
        ea = np.array([math.cos(THETA[k]), math.sin(THETA[k])])
        length = h * math.hypot(di, dj)
        sx, sy, st, sds = _sampled([("s", length, 0.0)], THETA[k], 1)
        prims = [Primitive(k, di, dj, sx, sy, st, sds)]
        for turn in (1, -1):
            k2 = (k + turn) % NK
            delta = abs((THETA[k2] - THETA[k] + math.pi) % (2 * math.pi) - math.pi)
            need_r = float(np.max(radius(THETA[k] + turn * np.linspace(0.0, delta, 9))))
            eb = np.array([math.cos(THETA[k2]), math.sin(THETA[k2])])
            # end point d = t·e_a + u·e_b: t along the old direction to the corner, u after it
            det = ea[0] * eb[1] - ea[1] * eb[0]
            dx, dy = h * A, h * B
            t = (dx * eb[1] - dy * eb[0]) / det
            u = (ea[0] * dy - ea[1] * dx) / det
            tan_half = math.tan(delta / 2)
            need = need_r * tan_half
            ok = (t >= need - 1e-9) & (u >= need - 1e-9)
            if not ok.any():
                continue
            # two shapes: the tightest corner (least max(t, u)) and the earliest turn (least
            # t: the arc starts at once, what an escape from a zone just ahead needs)
            picks = []
            for score in (np.maximum(t, u) + 1e-3 * (t + u), t + 1e-3 * u):
                idx = np.unravel_index(int(np.argmin(np.where(ok, score, np.inf))), score.shape)
                if idx not in picks:
                    picks.append(idx)
            for i in picks:
                tt, uu = float(t[i]), float(u[i])
                rho = min(tt, uu) / tan_half
                segs = [("s", tt - rho * tan_half, 0.0), ("a", rho, delta),
                        ("s", uu - rho * tan_half, 0.0)]
                segs = [g for g in segs if (g[1] if g[0] == "s" else g[1] * g[2]) > 1e-9]
                px, py, pt, pds = _sampled(segs, float(THETA[k]), turn)
                prims.append(Primitive(k2, int(A[i]), int(B[i]), px, py, pt, pds))
        out.append(prims)
    return out


@dataclass
class HeadingLattice(Lattice):
    """Scored state lattice of one map, wind and margin (shared, read-only): state
    node · NK + k, edges the motion primitives."""

    per_node: ClassVar[int] = NK

    def start_state(self, request: MissionRequest) -> int:
        """The free node nearest the start, with the lattice direction nearest its ground
        track (the air heading plus the wind, eq. 28)."""
        s = request.start
        track = ground_track(math.radians(s.heading_deg), request.vehicle.airspeed_m_s,
                             *request.wind.components_m_s)
        k = int(np.argmin(direction_offsets(track)))
        return self.nearest_free(s.x_m, s.y_m) * NK + k

    def goal_states(self, x_m: float, y_m: float, radius_m: float) -> NDArray[np.int64]:
        """Every direction at the free nodes within ``radius_m`` (at least the nearest node)."""
        gx, gy = self.xy(np.arange(self.nx * self.ny))
        d = np.hypot(gx - x_m, gy - y_m)
        d[~self.node_free] = np.inf
        nodes = np.flatnonzero(d <= radius_m)
        if nodes.size == 0:
            nodes = np.array([int(np.argmin(d))])
        return (nodes[:, None] * NK + np.arange(NK)[None, :]).ravel()


HEADING_LATTICES: LruCache[HeadingLattice] = LruCache(4)


def build_heading_lattice(request: MissionRequest, *, spacing_m: float = 10.0,
                          margin_m: float = 4.0, bank_fraction: float | None = None
                          ) -> HeadingLattice:
    """The scored state lattice for this map, wind, clearance margin and turn bank (a fraction
    of the bank limit, BANK_FRACTION by default; cached per process)."""
    bank_fraction = BANK_FRACTION if bank_fraction is None else bank_fraction
    m = request.map
    w = request.wind.components_m_s
    key = json.dumps([
        m.bounds.model_dump(), [(z.x_m, z.y_m, z.radius_m) for z in m.no_fly_zones],
        [(st.x_m, st.y_m, st.coverage_radius_m) for st in m.base_stations],
        request.vehicle.model_dump(), spacing_m, margin_m, list(w), bank_fraction,
        MAX_CELLS], sort_keys=True)
    return HEADING_LATTICES.get(key, lambda: _score(request, spacing_m, margin_m, bank_fraction))


def _score(request: MissionRequest, h: float, margin_m: float, bank_fraction: float
           ) -> HeadingLattice:
    b = request.map.bounds
    veh = request.vehicle
    wx, wy = request.wind.components_m_s
    v = veh.airspeed_m_s
    nx = math.floor((b.x_max_m - b.x_min_m) / h) + 1
    ny = math.floor((b.y_max_m - b.y_min_m) / h) + 1
    blocked, cov, _rx0, _ry0, _rnx, _rny = zone_coverage_rasters(
        request, veh.safety_radius_m + margin_m)
    bank = bank_fraction * math.radians(veh.bank_limit_deg)
    prims = primitives(h, lambda th: ground_turn_radius(th, v, bank, wx, wy))

    # each primitive sample is a fixed raster offset from its start node (nodes lie on the
    # raster: h is a multiple of RASTER_M), so a primitive is scored for every node at once by
    # strided views of rasters padded with "blocked, no coverage" beyond the area (eq. 49)
    ratio = round(h / _RASTER_M)
    if abs(ratio * _RASTER_M - h) > 1e-9:
        raise ValueError(f"spacing_m: must be a multiple of {_RASTER_M:g} m")
    offsets = [[(np.rint(p.px / _RASTER_M).astype(int), np.rint(p.py / _RASTER_M).astype(int))
                for p in ps] for ps in prims]
    pad = 1 + max(int(max(np.abs(ox).max(), np.abs(oy).max()))
                  for row in offsets for ox, oy in row)
    blocked_p = np.pad(blocked, pad, constant_values=1.0)
    cov_p = np.pad(cov, pad, constant_values=0.0)

    def view(r: Array, a: int, c: int) -> Array:
        """r at (node + raster offset (a, c)) for every node: rows y, columns x."""
        return r[pad + c: pad + c + ratio * (ny - 1) + 1: ratio,
                 pad + a: pad + a + ratio * (nx - 1) + 1: ratio]

    node_free = (view(blocked_p, 0, 0) < 0.5).ravel()
    node_cov = (view(cov_p, 0, 0) > 0.5).ravel()
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny))
    ii, jj = gi.ravel(), gj.ravel()
    srcs, dsts, times, outs = [], [], [], []
    for k in range(NK):
        for p, (ox, oy) in zip(prims[k], offsets[k], strict=True):
            dt = p.ds / ground_speed(p.theta, v, wx, wy)
            hit = np.zeros((ny, nx))
            outage = np.zeros((ny, nx))
            for a, c, d_t in zip(ox, oy, dt, strict=True):
                np.maximum(hit, view(blocked_p, int(a), int(c)), out=hit)
                outage += d_t * (1.0 - view(cov_p, int(a), int(c)))
            i2, j2 = ii + p.di, jj + p.dj
            ok = ((i2 >= 0) & (i2 < nx) & (j2 >= 0) & (j2 < ny) & node_free
                  & (hit.ravel() < 0.5))
            srcs.append((jj * nx + ii)[ok] * NK + k)
            dsts.append((j2 * nx + i2)[ok] * NK + p.k_end)
            times.append(np.full(int(ok.sum()), float(dt.sum())))
            outs.append(outage.ravel()[ok])
    lat = HeadingLattice(
        x0=b.x_min_m, y0=b.y_min_m, h=h, nx=nx, ny=ny,
        src=np.concatenate(srcs), dst=np.concatenate(dsts),
        time_s=np.concatenate(times), outage_s=np.concatenate(outs),
        node_free=node_free, node_covered=node_cov)
    for arr in (lat.src, lat.dst, lat.time_s, lat.outage_s, lat.node_free, lat.node_covered):
        arr.setflags(write=False)
    return lat


class HeadingField:
    """V(x, y, θ): the flyable cost-to-go to the target for one request's weights and wind."""

    def __init__(self, request: MissionRequest, weights: ObjectiveWeights, *,
                 spacing_m: float = 10.0, margin_m: float = 4.0, keep_route: bool = False,
                 bank_fraction: float | None = None,
                 excess_smooth_nodes: int = EXCESS_SMOOTH_NODES) -> None:
        """``keep_route`` also keeps V(x, y, θ_u) itself (for :meth:`value_at`)."""
        self.request = request
        self.weights = weights
        lat = build_heading_lattice(request, spacing_m=spacing_m, margin_m=margin_m,
                                    bank_fraction=bank_fraction)
        self.lattice = lat
        t = request.target
        goals = lat.goal_states(t.x_m, t.y_m, request.planner.arrival_radius_m)
        dist, nxt, _src = dijkstra(
            lat.matrix(weights.w_target, weights.w_connectivity, True), indices=goals,
            min_only=True, return_predecessors=True)
        # the next state towards the target, per state, for the NLP's route candidate: coded
        # in 16 bits as the node offset (≤ MAX_CELLS each way) and the direction, 0.33 MB a
        # mission (NO_NEXT at a goal or where no flyable way on exists)
        self._next = _next_codes(nxt, lat.nx)
        self._cost = dist.astype(np.float32)
        """V(node, θ_k) per lattice state, for pricing entries from a pose (0.65 MB)."""
        # V on the uniform directions (0.65 MB): kept only for plots and diagnostics
        v = dist.reshape(lat.ny, lat.nx, NK)
        self.loop_cost = (weights.w_target + weights.w_connectivity) * 2 * (
            2 * math.pi * request.vehicle.turn_radius_m / request.vehicle.airspeed_m_s)
        cap = EXCESS_CAP * self.loop_cost
        step = lat.h / request.vehicle.airspeed_m_s * 3.0 * (weights.w_target
                                                             + weights.w_connectivity)
        value = _uniform(_capped(v, cap, step))
        self.value = value.astype(np.float32) if keep_route else None
        """V(x, y, θ_u) at UNIFORM_HEADINGS uniform track directions (rows y, columns x)."""
        self.best = value.min(axis=2)
        """min_θ V(x, y, θ): the flyable cost-to-go from the best direction (rows y, columns x;
        rising into the zones like the heading-free field)."""
        excess = value - self.best[:, :, None]
        if excess_smooth_nodes > 1:
            excess = minimum_filter(excess, size=(excess_smooth_nodes, excess_smooth_nodes, 1),
                                    mode="nearest")
        self.excess = excess.astype(np.float32)
        """H(x, y, θ_u) = V − min_θ V (≤ the cap), least over ``excess_smooth_nodes``² nodes."""

    def next_state(self, state: int) -> int:
        """The next lattice state towards the target from ``state`` (−1: none)."""
        code = int(self._next[state])
        if code == NO_NEXT:
            return -1
        k2, cell = code % NK, code // NK
        span = 2 * MAX_CELLS + 1
        dj, di = cell // span - MAX_CELLS, cell % span - MAX_CELLS
        return (state // NK + dj * self.lattice.nx + di) * NK + k2

    def _walk(self, state: int) -> list[int]:
        """States from ``state`` to a goal along :meth:`next_state` ([] if none is reached)."""
        out = [state]
        nxt = self.next_state(state)
        while nxt >= 0 and len(out) <= self._next.size:
            out.append(nxt)
            nxt = self.next_state(nxt)
        return out if len(out) >= 2 else []

    def route_xy(self) -> tuple[Array, Array]:
        """The lattice route from the start state (nearest node and track) to the target: node
        positions (empty arrays if the start state has no flyable way on)."""
        states = self._walk(self.lattice.start_state(self.request))
        if not states:
            return np.zeros(0), np.zeros(0)
        return self.lattice.xy(np.asarray(states) // NK)

    def route_from(self, x_m: float, y_m: float, track_rad: float
                   ) -> tuple[Array, Array] | None:
        """The lattice route from the free node nearest (x, y), leaving in the lattice direction
        nearest the ground track ``track_rad`` that has a flyable way on (of the three
        nearest): (x, y) then the route's node positions to the target; None if none does."""
        lat = self.lattice
        node = lat.nearest_free(x_m, y_m)
        for k in np.argsort(direction_offsets(track_rad))[:3]:
            states = self._walk(node * NK + int(k))
            if states:
                px, py = lat.xy(np.asarray(states) // NK)
                return np.concatenate([[x_m], px]), np.concatenate([[y_m], py])
        return None

    def cheapest(self, entries: Sequence[FlownEntry]) -> FlownEntry | None:
        """The entry of :meth:`price_via` (None if none has a flyable way on)."""
        w1, w2 = self.weights.w_target, self.weights.w_connectivity
        priced = [(w1 * e.time_s + w2 * e.outage_s + float(self._cost[e.state]), i)
                  for i, e in enumerate(entries) if np.isfinite(self._cost[e.state])]
        return entries[min(priced)[1]] if priced else None

    def price_via(self, entries: Sequence[FlownEntry]) -> float:
        """The cheapest flown entry's W_o1·time + W_o2·outage plus V at its state (inf if none
        has a flyable way on)."""
        w1, w2 = self.weights.w_target, self.weights.w_connectivity
        return min((w1 * e.time_s + w2 * e.outage_s + float(self._cost[e.state])
                    for e in entries if np.isfinite(self._cost[e.state])), default=math.inf)

    def route_via(self, entries: Sequence[FlownEntry]) -> tuple[Array, Array] | None:
        """The cheapest flown entry (planners/start_fan.py) plus V at its state, and the route:
        the entry's path, then the lattice route on from its node; None if no entry has a
        flyable way on."""
        w1, w2 = self.weights.w_target, self.weights.w_connectivity
        priced = [(w1 * e.time_s + w2 * e.outage_s + float(self._cost[e.state]), i)
                  for i, e in enumerate(entries) if np.isfinite(self._cost[e.state])]
        for _cost, i in sorted(priced):
            e = entries[i]
            states = self._walk(e.state)
            if states:
                px, py = self.lattice.xy(np.asarray(states[1:], dtype=np.int64) // NK)
                return np.concatenate([e.x_m, px]), np.concatenate([e.y_m, py])
        return None

    def excess_patch(self, cx: float, cy: float, half: int, step: int
                     ) -> tuple[float, float, Array]:
        """H(x, y, θ_u) = V − min_θ V on a (2·half+1)² × UNIFORM_HEADINGS sub-lattice of stride
        ``step`` around (cx, cy): its origin and the values, rows y, columns x, then direction.
        Nodes beyond the map take the nearest map node's values."""
        ox, oy, ic, jc, _beyond = self.lattice.window(cx, cy, half, step)
        return ox, oy, self.excess[np.ix_(jc, ic)].astype(float)

    def best_patch(self, cx: float, cy: float, half: int, step: int
                   ) -> tuple[float, float, Array]:
        """min_θ V on a (2·half+1)² sub-lattice of stride ``step`` around (cx, cy), as
        :meth:`planners.guidance.Guidance.patch` gives the heading-free V."""
        return self.lattice.value_patch(self.best, cx, cy, half, step, self.weights.w_target,
                                        self.request.vehicle.airspeed_m_s)

    def value_at(self, x_m: float, y_m: float, track_rad: float) -> float:
        """V at the nearest node and uniform direction (diagnostics and tests); needs
        ``keep_route``."""
        if self.value is None:
            raise ValueError("HeadingField(keep_route=True) keeps V")
        lat = self.lattice
        n = lat.index(x_m, y_m)
        u = round(track_rad / (2 * math.pi / UNIFORM_HEADINGS)) % UNIFORM_HEADINGS
        return float(self.value[n // lat.nx, n % lat.nx, u])


NO_NEXT = np.iinfo(np.uint16).max


def _next_codes(nxt: NDArray[np.int32], nx: int) -> NDArray[np.uint16]:
    """Dijkstra's successor states (negative: none) as 16-bit codes: ((dj + C)·(2C + 1) + di + C)
    · NK + k', C = MAX_CELLS, for a move of (di, dj) nodes ending in direction k'."""
    s = np.arange(nxt.size)
    ok = nxt >= 0
    n0, n1 = s[ok] // NK, nxt[ok].astype(np.int64) // NK
    di = n1 % nx - n0 % nx
    dj = n1 // nx - n0 // nx
    if np.abs(di).max(initial=0) > MAX_CELLS or np.abs(dj).max(initial=0) > MAX_CELLS:
        raise ValueError("a lattice move longer than MAX_CELLS")
    codes = np.full(nxt.size, NO_NEXT, dtype=np.uint16)
    span = 2 * MAX_CELLS + 1
    codes[ok] = ((dj + MAX_CELLS) * span + di + MAX_CELLS) * NK + nxt[ok] % NK
    return codes


def _capped(v: Array, cap: float, step_cost: float) -> Array:
    """Finite values: a direction with no flyable way on costs the node's best plus ``cap``
    (and at most that); nodes with no flyable state rise into the zones from their neighbours."""
    best = fill_blocked(v.min(axis=2), step_cost)
    return np.asarray(np.minimum(v, best[:, :, None] + cap))


def _uniform(v: Array) -> Array:
    """Resample the lattice's 16 non-uniform directions to UNIFORM_HEADINGS uniform ones
    (periodic linear interpolation)."""
    th = np.mod(THETA, 2 * math.pi)
    order = np.argsort(th)
    th, vv = th[order], v[:, :, order]
    th = np.concatenate([th[-1:] - 2 * math.pi, th, th[:1] + 2 * math.pi])
    vv = np.concatenate([vv[:, :, -1:], vv, vv[:, :, :1]], axis=2)
    u = np.arange(UNIFORM_HEADINGS) * 2 * math.pi / UNIFORM_HEADINGS
    k = np.searchsorted(th, u, side="right") - 1
    f = (u - th[k]) / (th[k + 1] - th[k])
    return np.asarray(vv[:, :, k] * (1 - f) + vv[:, :, k + 1] * f)


def flyable_start(request: MissionRequest, spacing_m: float, margin_m: float
                   ) -> tuple[HeadingLattice, int, NDArray[np.int64], float]:
    """The full-bank lattice, the start state, the goal states and the time from the true start
    to the start node."""
    lat = build_heading_lattice(request, spacing_m=spacing_m, margin_m=margin_m,
                                bank_fraction=1.0)
    start = lat.start_state(request)
    t = request.target
    goals = lat.goal_states(t.x_m, t.y_m, request.planner.arrival_radius_m)
    sx, sy = lat.xy(start // NK)
    s = request.start
    extra = math.hypot(float(sx) - s.x_m, float(sy) - s.y_m) / request.vehicle.airspeed_m_s
    # the start's own direction first; if the lattice cannot leave it (a zone just ahead that
    # only a turn begun at once clears), the nearest directions that can
    k0 = start % NK
    node0 = start - k0
    reach = lat.matrix(1.0, 0.0)
    for dk in (0, 1, -1, 2, -2):
        start = node0 + (k0 + dk) % NK
        if np.isfinite(dijkstra(reach, indices=start)[goals]).any():
            return lat, start, goals, extra
    raise GuidanceInfeasible("target: no flyable route from the start state")


def _least_time(request: MissionRequest, lat: HeadingLattice, start: int,
                goals: NDArray[np.int64], extra: float) -> MinTimeFlight | None:
    """planners/min_time from the lattice's shortest route (which fixes the side of each
    zone)."""
    dist, pred = dijkstra(lat.matrix(1.0, 1e-4), indices=start, return_predecessors=True)
    goal = int(goals[np.argmin(dist[goals])])
    px, py = lat.xy(np.asarray(lattice_path(pred, start, goal, forward=True)) // NK)
    return fly_min_time(request, px, py, float(dist[goal]) + extra)


def least_time_flight(request: MissionRequest, *, spacing_m: float = 10.0,
                      margin_m: float = 2.0) -> MinTimeFlight | None:
    """The continuous least-time flight to the arrival disc (None if its solve fails)."""
    return _least_time(request, *flyable_start(request, spacing_m, margin_m))


def flyable_envelope(request: MissionRequest, *, n_weights: int = 21, spacing_m: float = 10.0,
                     margin_m: float = 2.0, least_time: bool = True) -> Envelope:
    """The flyable trade-off from the start state (position and track): for each weight, the
    optimal lattice path's (flight, disconnection) time, and their lower convex hull. Turns at
    the full bank limit (a physical limit, not the guidance's 95 %). With ``least_time`` the
    continuous least-time flight (:func:`least_time_flight`) joins the points: the lattice's
    shortest route is 0.07–3.3 % slower than the aircraft can fly (docs/formulation.md, planner
    §3)."""
    lat, start, goals, extra = flyable_start(request, spacing_m, margin_m)
    env = weight_sweep(lat, start, goals, extra, n_weights,
                       "target: no flyable route from the start state")
    best = _least_time(request, lat, start, goals, extra) if least_time else None
    if best is None:
        return env
    m = best.metrics
    pts = [*env.points, EnvelopePoint(1.0, m.flight_time_s, m.disconnection_time_s,
                                      m.longest_outage_s, source="least_time")]
    hull_t, hull_d = lower_hull([(p.flight_time_s, p.disconnection_time_s) for p in pts])
    return Envelope(pts, hull_t, hull_d)


__all__ = [
    "HeadingField",
    "HeadingLattice",
    "build_heading_lattice",
    "flyable_envelope",
    "ground_turn_radius",
    "least_time_flight",
    "primitives",
]
