"""Lattice entries from the exact start pose (docs/formulation.md, planner §3).

The heading lattice's states are (node, track direction θ_k). A mission starts at a pose that is
on neither: wings level at a heading that is seldom one of the 16 directions. Entering the
lattice at the nearest node in the nearest direction (or the two either side, when a zone just
ahead blocks it) changes the track by up to about 60° for free. Here the entry is flown instead: for
each direction θ_k and each turn side, the lateral model (eq. 24, 28–29 in steady wind) turns at
the bank limit until the track settles on θ_k, then flies straight up to ``STRAIGHT_STEPS`` node
spacings; the entry ends at the lattice node nearest to where it stopped (the leg to that node
flown at the ground speed). An entry that comes within r_zone + r_uav + margin of a zone, or
within ``AREA_MARGIN_M`` of the area's edge, is dropped.

The entries bank at once (``ROLL_LAG_S``), as the lattice's own arcs do, so a route is priced by
one rule from its first metre to the target. With the vehicle's roll lag τ = 0.76 s instead, an
entry rolls out for 2–3 s before the lattice may take over, and a turn begun at once between two
close zones is lost (seed 43: J_ref +31 % where a pursuit of the lattice route from the exact
start came within 2 % of it).

Each entry carries its flight time and its time outside coverage, so a search from a virtual
source over the entries (:func:`entry_matrix`) prices the whole route from the true start.

Pure: numpy and scipy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix, hstack, vstack

from planners.escape import lateral_params
from planners.heading_lattice import NK, THETA, HeadingLattice, ground_track
from planners.metrics import covered
from schemas.common import STANDARD_GRAVITY_M_S2 as G
from schemas.mission import MissionRequest
from simulator.lateral import LateralParams, LateralState, rk4_step, start_state

Array = NDArray[np.float64]

STEP_S = 0.05
"""RK4 step of the entry flights."""
SETTLE_RAD = math.radians(3.0)
"""An entry has settled when its track is within this of θ_k and its roll within 1°."""
MAX_TURN_RAD = 1.75 * math.pi
"""Entries that would turn further than this (the long way round) are not flown."""
STRAIGHT_STEPS = 3
"""After settling, an entry may fly straight up to this many node spacings before it snaps to
its node (the one with the shortest snap is kept per direction and side)."""
AREA_MARGIN_M = 1.0
AHEAD_S = (0.0, 0.5, 1.0, 2.0)
"""An entry flies wings level for each of these times before it turns: the turn begun at once
and the turn begun later pass a zone beside the start on different sides."""
ROLL_LAG_S = 0.05
"""The entries' roll time constant (s): one RK4 step, i.e. they bank at once like the lattice's
arcs (the vehicle's τ was measured and rejected: module docstring)."""


@dataclass(frozen=True)
class Entry:
    """One flown entry: the lattice state it ends in, its flight time, its time outside
    coverage, its trailing outage (from the last covered sample to its end) and its turn."""

    state: int
    time_s: float
    outage_s: float
    trailing_outage_s: float
    turn_rad: float
    x_m: Array = field(default_factory=lambda: np.zeros(0))
    y_m: Array = field(default_factory=lambda: np.zeros(0))
    """The flown path, its node included (empty for an entry that was not flown)."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _fly_fan(s: LateralState, thetas: Array, side: int, p: LateralParams, wx: float,
             wy: float, ahead_s: float) -> list[tuple[Array, Array, float] | None]:
    """Per direction θ of ``thetas``, the entry's samples (x, y every STEP_S, the start
    included) and the turn it makes (rad): wings level for ``ahead_s``, then turning to
    ``side`` (+1 left) until the track settles on θ; None if it turns too far.

    Until its roll-out begins every entry of one side flies the same turn at the bank limit:
    that turn is flown once, and each entry goes on from the sample where its own roll-out
    rule first departs from it (the same samples as flying each entry alone)."""
    v = p.airspeed_m_s
    n_max = int(60.0 / STEP_S)
    xs, ys = [s.x_m], [s.y_m]
    for _ in range(round(ahead_s / STEP_S)):
        s = rk4_step(s, 0.0, STEP_S, p, wx, wy)
        xs.append(s.x_m)
        ys.append(s.y_m)
    n0 = len(xs)
    track0 = ground_track(s.psi_rad, v, wx, wy)
    # the shared turn: state, turned angle, track and roll-out lead at each of its samples
    states, turned_at, last_at, lead_at = [s], [0.0], [track0], []
    wanted: list[float | None] = []
    for theta in thetas:
        remaining = (side * (float(theta) - track0)) % (2 * math.pi)
        if remaining > 2 * math.pi - SETTLE_RAD:
            remaining = 0.0  # already on θ
        wanted.append(None if remaining > MAX_TURN_RAD else remaining)

    def lead(q: LateralState) -> float:
        # roll-out anticipation: the track still turns by about g·|φ|·τ / v_g after the
        # command goes to zero (first-order roll lag, small angles)
        vg = math.hypot(v * math.cos(q.psi_rad) + wx, v * math.sin(q.psi_rad) + wy)
        return G * math.tan(abs(q.phi_rad)) * p.roll_time_constant_s / max(vg, 1.0)

    lead_at.append(lead(s))
    out: list[tuple[Array, Array, float] | None] = []
    for want in wanted:
        if want is None:
            out.append(None)
            continue
        remaining = want
        i = 0
        while True:  # the first sample where this entry's rule departs from the shared turn
            err = remaining - turned_at[i]
            if err <= lead_at[i] or (err <= SETTLE_RAD
                                     and abs(states[i].phi_rad) < math.radians(1.0)):
                break
            if i + 1 >= n_max:
                i = n_max
                break
            if i + 1 == len(states):
                q = rk4_step(states[i], side * p.bank_limit_rad, STEP_S, p, wx, wy)
                tr = ground_track(q.psi_rad, v, wx, wy)
                states.append(q)
                turned_at.append(turned_at[i] + side * _wrap(tr - last_at[i]))
                last_at.append(tr)
                lead_at.append(lead(q))
                xs.append(q.x_m)
                ys.append(q.y_m)
            i += 1
        if i >= n_max:
            out.append(None)
            continue
        q, turned, last = states[i], turned_at[i], last_at[i]
        ex, ey = xs[: n0 + i], ys[: n0 + i]
        done = False
        for _ in range(n_max - i):
            err = remaining - turned
            cmd = side * p.bank_limit_rad if err > lead(q) else 0.0
            if err <= SETTLE_RAD and abs(q.phi_rad) < math.radians(1.0):
                done = True
                break
            q = rk4_step(q, cmd, STEP_S, p, wx, wy)
            tr = ground_track(q.psi_rad, v, wx, wy)
            turned += side * _wrap(tr - last)
            last = tr
            ex.append(q.x_m)
            ey.append(q.y_m)
        out.append((np.asarray(ex), np.asarray(ey), remaining) if done else None)
    return out


def _inflated_zones(request: MissionRequest, margin_m: float) -> tuple[Array, Array, Array]:
    """Centres and radii r_zone + r_uav + ``margin_m`` of the request's zones (eq. 50)."""
    zones = request.map.no_fly_zones
    r_uav = request.vehicle.safety_radius_m
    return (np.array([z.x_m for z in zones]), np.array([z.y_m for z in zones]),
            np.array([z.radius_m + r_uav + margin_m for z in zones]))


def start_entries(request: MissionRequest, lat: HeadingLattice, margin_m: float,
                  pose: LateralState | None = None, ahead_s: tuple[float, ...] = AHEAD_S
                  ) -> list[Entry]:
    """The flown entries into the heading lattice ``lat`` from ``pose`` (the request's start
    pose by default; module docstring), wings level for each of ``ahead_s`` before the turn;
    ``margin_m`` is the clearance they keep beyond r_zone + r_uav."""
    s0 = pose if pose is not None else start_state(request.start)
    h = lat.h
    b = request.map.bounds
    zx, zy, zr = _inflated_zones(request, margin_m)
    veh = lateral_params(request)
    p = LateralParams(veh.airspeed_m_s, ROLL_LAG_S, veh.bank_limit_rad)
    wx, wy = request.wind.components_m_s
    v = request.vehicle.airspeed_m_s
    best: dict[tuple[int, int, float], Entry] = {}
    fans = {(side, ahead): _fly_fan(s0, THETA, side, p, wx, wy, ahead)
            for side in (1, -1) for ahead in ahead_s}
    for k, th in enumerate(THETA):
        vg = math.hypot(v * math.cos(th) + wx, v * math.sin(th) + wy)  # ≈ straight ground speed
        for side, ahead in ((side, ahead) for side in (1, -1) for ahead in ahead_s):
            flown = fans[side, ahead][k]
            if flown is None:
                continue
            x, y, turn = flown
            # the straight continuations and the snap legs, sampled every 1 m
            for j in range(STRAIGHT_STEPS + 1):
                ex = float(x[-1]) + j * h * math.cos(th)
                ey = float(y[-1]) + j * h * math.sin(th)
                node = lat.index(ex, ey)
                gx, gy = lat.xy(node)
                nx_, ny_ = float(gx), float(gy)
                if not bool(lat.node_free[node]):
                    continue
                straight = j * h
                snap = math.hypot(nx_ - ex, ny_ - ey)
                n_s = max(2, math.ceil(straight + snap) + 1)
                f = np.linspace(0.0, 1.0, n_s)
                lx = np.concatenate([x[-1] + f * j * h * math.cos(th), ex + f * (nx_ - ex)])
                ly = np.concatenate([y[-1] + f * j * h * math.sin(th), ey + f * (ny_ - ey)])
                px, py = np.concatenate([x, lx]), np.concatenate([y, ly])
                if not _clear(px, py, zx, zy, zr, b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m):
                    continue
                t_fly = (x.size - 1) * STEP_S
                t_leg = (straight + snap) / max(vg, 1.0)
                cov_fly = covered(x, y, request)
                cov_leg = covered(lx, ly, request)
                out = (float(np.sum(~cov_fly[1:])) * STEP_S
                       + float(np.mean(~cov_leg)) * t_leg)
                cov_all = np.concatenate([cov_fly, cov_leg])
                t_all = np.concatenate([np.full(x.size, STEP_S),
                                        np.full(lx.size, t_leg / max(lx.size, 1))])
                last_cov = np.flatnonzero(cov_all)
                trailing = float(t_all[(last_cov[-1] + 1 if last_cov.size else 0):].sum())
                e = Entry(node * NK + k, t_fly + t_leg, out, trailing, turn, px, py)
                key = (k, side, ahead)
                if key not in best or e.time_s < best[key].time_s:
                    best[key] = e
    return list(best.values())


def arc_entries(request: MissionRequest, lat: HeadingLattice, margin_m: float,
                pose: LateralState, sample_s: float = 0.25) -> list[Entry]:
    """The entries of :func:`start_entries` (turns begun at once) in closed form: per direction
    θ_k and side, the bank-limit arc at once (ψ̇ = ±g·tan φ_max / v, instant bank) until the air
    heading ψ_k whose ground track in the steady wind is θ_k, sampled every ``sample_s``, the
    wind's drift added, snapped to the nearest node; no straight continuations. About a
    thousandth of the flown entries' cost, for pricing the end pose of every horizon of the
    start phase (planners/trajectory/horizon.py)."""
    veh = lateral_params(request)
    v, lim = veh.airspeed_m_s, veh.bank_limit_rad
    wx, wy = request.wind.components_m_s
    omega = G * math.tan(lim) / v
    r_air = v / omega
    b = request.map.bounds
    zx, zy, zr = _inflated_zones(request, margin_m)
    kept: list[tuple[int, float, float, Array, Array, Array]] = []
    for k, th in enumerate(THETA):
        cross = -wx * math.sin(th) + wy * math.cos(th)
        if abs(cross) >= v:
            continue
        psi_k = float(th) - math.asin(cross / v)
        for side in (1, -1):
            turn = (side * (psi_k - pose.psi_rad)) % (2 * math.pi)
            if turn > 2 * math.pi - SETTLE_RAD:
                turn = 0.0
            if turn > MAX_TURN_RAD:
                continue
            t_turn = turn / omega
            tau = np.linspace(0.0, t_turn, max(2, math.ceil(t_turn / sample_s) + 1))
            psi = pose.psi_rad + side * omega * tau
            x = pose.x_m + side * r_air * (np.sin(psi) - math.sin(pose.psi_rad)) + wx * tau
            y = pose.y_m - side * r_air * (np.cos(psi) - math.cos(pose.psi_rad)) + wy * tau
            node = lat.index(float(x[-1]), float(y[-1]))
            if not bool(lat.node_free[node]):
                continue
            gx, gy = lat.xy(node)
            px, py = np.append(x, float(gx)), np.append(y, float(gy))
            if not _clear(px, py, zx, zy, zr, b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m):
                continue
            vg = math.hypot(v * math.cos(psi_k) + wx, v * math.sin(psi_k) + wy)
            t_leg = math.hypot(float(gx) - x[-1], float(gy) - y[-1]) / max(vg, 1.0)
            kept.append((node * NK + k, turn, t_turn + t_leg, px, py,
                         np.append(np.diff(tau), t_leg)))
    if not kept:
        return []
    # coverage of every kept arc in one pass over the stations
    cov = covered(np.concatenate([e[3] for e in kept]), np.concatenate([e[4] for e in kept]),
                  request)
    ends = np.cumsum([e[3].size for e in kept])
    return [Entry(state, time_s, float(np.sum(dt * ~c[1:])), 0.0, turn, px, py)
            for (state, turn, time_s, px, py, dt), c in zip(kept, np.split(cov, ends[:-1]),
                                                              strict=True)]


def _clear(px: Array, py: Array, zx: Array, zy: Array, zr: Array, x0: float, x1: float,
           y0: float, y1: float) -> bool:
    """``planners.trajectory.fallback.zones_clear`` and ``inside_area`` in one pass, with the
    zones first cut to the path's bounding box: 128 entries a reference on maps of thousands of
    zones (that loop visits every zone per call)."""
    a = AREA_MARGIN_M
    if (px.min() < x0 + a or px.max() > x1 - a or py.min() < y0 + a or py.max() > y1 - a):
        return False
    if zx.size == 0:
        return True
    near = ((zx > px.min() - zr) & (zx < px.max() + zr) & (zy > py.min() - zr)
            & (zy < py.max() + zr))
    if not near.any():
        return True
    d2 = (px[:, None] - zx[near]) ** 2 + (py[:, None] - zy[near]) ** 2
    return bool(np.all(d2 >= zr[near] ** 2))


def entry_matrix(graph: csr_matrix, entries: list[Entry], w_time: float, w_outage: float
                 ) -> csr_matrix:
    """``graph`` (n × n) with one more state, index n: a virtual source with an edge to each
    entry's state, priced W_o1 · time + W_o2 · outage (the cheapest entry where several end in
    one state: a sparse matrix would add their prices)."""
    n = graph.shape[0]
    price: dict[int, float] = {}
    for e in entries:
        c = w_time * e.time_s + w_outage * e.outage_s + 1e-9
        price[e.state] = min(c, price.get(e.state, math.inf))
    cost = np.array(list(price.values()))
    cols = np.array(list(price), dtype=np.int64)
    row = csr_matrix((cost, (np.zeros(cols.size, dtype=np.int64), cols)), shape=(1, n))
    top = hstack([graph, csr_matrix((n, 1))])
    bottom = hstack([row, csr_matrix((1, 1))])
    return csr_matrix(vstack([top, bottom]).tocsr())


__all__ = ["Entry", "arc_entries", "entry_matrix", "start_entries"]
