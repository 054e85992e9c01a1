"""A horizon guess that flies along a lattice route: pure pursuit with the lateral model.

The NLP's warm start keeps it in the corridor it chose; the flyable lattice's route from the
current state may lie in another. This rolls out roll commands that follow that route (eq. 24–29
at the NLP's node step, φ_cmd held over each step and saturated at φ_max, eq. 48), for a second
solve whose objective decides (docs/formulation.md, planner §2).
"""

from __future__ import annotations

import math

import numpy as np

from planners.trajectory.base import Array
from simulator.lateral import G, LateralParams, LateralState, rk4_step

LOOKAHEAD_M = 50.0
"""Pure-pursuit look-ahead along the route (about half a turn radius)."""
SEARCH_M = 40.0
"""How far along the route the nearest point is sought after each step."""


def pursue(state: LateralState, route_x: Array, route_y: Array, steps: int, dt_s: float,
           params: LateralParams, wind: tuple[float, float],
           lookahead_m: float = LOOKAHEAD_M) -> Array:
    """φ_cmd for ``steps`` intervals of ``dt_s`` that fly from ``state`` along the polyline.

    Each step: the nearest route point ahead, the point ``lookahead_m`` further on, the ground
    track's angle η to it, the pure-pursuit rate ψ̇ = 2·v_g·sin η / L and φ_cmd = atan(v·ψ̇/g)
    (eq. 26 with K = 1), saturated at the bank limit."""
    if route_x.size < 2:
        raise ValueError("a route needs two points")
    # the route by arc length s (np.interp holds the ends beyond them)
    s_cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(route_x), np.diff(route_y)))])
    v, lim = params.airspeed_m_s, params.bank_limit_rad
    wx, wy = wind
    cmds = np.zeros(steps)
    s_along = 0.0
    probe = np.linspace(0.0, SEARCH_M, 21)
    for k in range(steps):
        s = s_along + probe
        d2 = ((np.interp(s, s_cum, route_x) - state.x_m) ** 2
              + (np.interp(s, s_cum, route_y) - state.y_m) ** 2)
        s_along += float(probe[int(np.argmin(d2))])
        s_look = s_along + lookahead_m
        tx = float(np.interp(s_look, s_cum, route_x))
        ty = float(np.interp(s_look, s_cum, route_y))
        vgx, vgy = v * math.cos(state.psi_rad) + wx, v * math.sin(state.psi_rad) + wy
        vg = math.hypot(vgx, vgy)
        eta = math.atan2(ty - state.y_m, tx - state.x_m) - math.atan2(vgy, vgx)
        eta = (eta + math.pi) % (2 * math.pi) - math.pi
        dist = max(math.hypot(tx - state.x_m, ty - state.y_m), 1.0)
        cmd = math.atan(v * 2.0 * vg * math.sin(eta) / dist / G)
        cmds[k] = max(-lim, min(lim, cmd))
        state = rk4_step(state, float(cmds[k]), dt_s, params, wx, wy)
    return cmds
