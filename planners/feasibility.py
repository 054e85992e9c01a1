"""Can the aircraft reach the target within the time limit? Two bounds on the least flight time.

* :func:`reach_time_lower_bound_s` — closed form, no map: in steady wind W the ground positions
  the aircraft can reach after T seconds form the disc of radius v·T around start + W·T
  (eq. 28 with any heading history), so no flight enters the arrival disc of radius r sooner
  than the least T ≥ 0 with |D − W·T| ≤ v·T + r, D = target − start. Turns and zones only make
  it later: a mission whose bound exceeds ``time_limit_s`` can be refused without a planner.
* :func:`lattice_least_time_s` — the flyable heading lattice's shortest flight
  (planners/heading_lattice.py at the full bank limit, zones inflated by r_uav + 2 m, as the
  flyable envelope uses it): one Dijkstra from the start node in its own direction and the two
  either side, on a lattice built for the map anyway. On the first 25 drawn robustness
  missions it came within −28 % … +4.2 % of the continuous least-time flight
  (planners/min_time.py; starting ±45° off the start heading costs it nothing), so a refusal
  allows ``LATTICE_SLACK``: it never refuses a mission the aircraft can fly in time, and a
  mission it admits may still end ``failed`` at its time limit.

Pure: numpy and scipy, no clock, no I/O.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from schemas.mission import MissionRequest

LATTICE_SLACK = 0.05
"""A mission is refused only when the lattice's shortest flight, less this fraction, exceeds
the time limit (module docstring: at most 4.2 % slower than the least-time flight measured)."""


def reach_time_lower_bound_s(request: MissionRequest) -> float:
    """The least time (s) in which any flight can enter the arrival disc (module docstring)."""
    v = request.vehicle.airspeed_m_s
    wx, wy = request.wind.components_m_s
    dx = request.target.x_m - request.start.x_m
    dy = request.target.y_m - request.start.y_m
    r = request.planner.arrival_radius_m
    # |D − W T|² = (v T + r)²  →  (W² − v²) T² − 2 (D·W + v r) T + |D|² − r² = 0, W < v
    a = wx * wx + wy * wy - v * v
    b = -2.0 * (dx * wx + dy * wy + v * r)
    c = dx * dx + dy * dy - r * r
    if c <= 0.0:
        return 0.0
    disc = math.sqrt(max(0.0, b * b - 4.0 * a * c))
    roots = [(-b - disc) / (2.0 * a), (-b + disc) / (2.0 * a)]
    return min(t for t in roots if t >= 0.0)


def lattice_least_time_s(lattice: Any, request: MissionRequest) -> float:
    """The shortest flight (s) from the start state to the arrival disc on a scored heading
    lattice (``planners.heading_lattice.HeadingLattice``; inf when the lattice has no route),
    plus the straight leg from the start to its lattice node."""
    from scipy.sparse.csgraph import dijkstra

    start = lattice.start_state(request)
    t = request.target
    goals = lattice.goal_states(t.x_m, t.y_m, request.planner.arrival_radius_m)
    k0 = start % lattice.per_node
    node0 = start - k0
    # the start's own direction and its neighbours (a zone just ahead that only a turn begun
    # at once clears leaves the lattice no way out of its own direction)
    starts = [node0 + (k0 + dk) % lattice.per_node for dk in (0, 1, -1, 2, -2)]
    dist = dijkstra(lattice.matrix(1.0, 0.0), indices=starts, min_only=True)
    best = float(np.min(dist[goals]))
    sx, sy = lattice.xy(node0 // lattice.per_node)
    s = request.start
    return best + math.hypot(float(sx) - s.x_m, float(sy) - s.y_m) / request.vehicle.airspeed_m_s


def time_limit_refusal(least_s: float, request: MissionRequest, what: str,
                       slack: float = 0.0) -> str | None:
    """The reason naming ``planner.time_limit_s`` when ``least_s`` (less ``slack``) exceeds the
    time limit, else None."""
    limit = request.planner.time_limit_s
    if not math.isfinite(least_s) or least_s * (1.0 - slack) <= limit:
        return None
    wind = request.wind
    air = f" in {wind.speed_m_s:g} m/s of wind" if wind.speed_m_s > 0 else ""
    return (f"planner.time_limit_s: {what} to the target takes {least_s:.1f} s{air}, more than "
            f"the time limit {limit:g} s; raise the limit or move the target")
