"""Physical validation of a schema-valid mission at the planner's admission.

The schema (schemas/mission.py) refuses what no mission can be (the airframe's flyable
envelope, replan periods outside [step_s, N·Ts] and beyond the plan's freshness, a solve budget
longer than the replan period). This module refuses, with the same ``ErrorReply`` table, what
this planner cannot fly or cannot afford, in this order and each naming its field:

1. ``invalid_request``: an operating area larger than ``PlannerLimits.max_area_km2`` (the
   lattices grow with it: 2 km × 2 km builds in ~1.1 s and 370 MB, 3 km × 3 km in ~2.9 s and
   680 MB), a horizon of more than ``max_horizon_nodes`` NLP nodes, a replan period shorter than
   the preset's node step (the ``skytether`` NLP's nodes are 0.25 s apart: replanning sooner
   moves no node).
2. ``infeasible``: no room to turn round in the area (the widest ground turn at the bank limit,
   downwind, plus the roll-in, wider than the area less the way-out margins; eq. 26, 28, 49);
   the target farther than any flight can get in ``time_limit_s``
   (planners/feasibility.py); a start pose without a way out (planners/escape.py): the
   vehicle's geofence could not certify it either.

Each check costs at most a few milliseconds and is bounded whatever the numbers (the checks
that integrate turns run only once the turn fits the area), so admission stays responsive.

Zones that cannot matter are culled from the request the solver workers get (the record, the
vehicles and the audit keep every zone): zones whose inflated disc lies more than
``cull_margin_m`` outside the area, and zones inside another zone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planners.escape import AREA_MARGIN_M, check_start_escape, ground_turn_radius_max
from planners.feasibility import reach_time_lower_bound_s, time_limit_refusal
from schemas import ErrorReply, MissionRequest, NoFlyZone
from schemas.messages import ErrorCode

SKYTETHER_NODE_STEP_S = 0.25
"""The ``skytether`` NLP's node step Δ (``planners.trajectory.options.NlpOptions.node_step_s``,
its horizon factor 1; mirrored so that admission does not import CasADi, and tested equal)."""


@dataclass(frozen=True)
class PlannerLimits:
    """What one planner takes (typed settings, passed in)."""

    max_area_km2: float = 4.0
    """Largest operating area (km²)."""
    max_horizon_nodes: int = 80
    """Most NLP nodes in a horizon (20 s at the ``skytether`` node step: builds in ~3.4 s,
    ~29 ms a solve; the default horizon has 24)."""
    cull_margin_m: float = 100.0
    """Zones whose inflated disc lies farther than this outside the area are not planned."""


def horizon_nodes(request: MissionRequest) -> tuple[int, float]:
    """(nodes, node step in s) of the request's horizon NLP: the ``skytether`` preset's
    M = round(N·Ts / 0.25) (at least 4) shooting intervals, the ``paper`` preset's N."""
    ps = request.planner
    if ps.preset == "paper":
        return ps.horizon_steps, ps.step_s
    m = max(4, round(ps.horizon_s / SKYTETHER_NODE_STEP_S))
    return m, ps.horizon_s / m


def turn_room_m(request: MissionRequest) -> tuple[float, float]:
    """(needed, available) width in m: two of the widest ground turn radii plus the roll-in at
    the ground speed downwind, against the area's smaller side less the way-out margins."""
    veh = request.vehicle
    need = (2.0 * ground_turn_radius_max(request)
            + veh.roll_time_constant_s * (veh.airspeed_m_s + request.wind.speed_m_s))
    b = request.map.bounds
    have = min(b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m) - 2.0 * AREA_MARGIN_M
    return need, have


def physical_error(request: MissionRequest, limits: PlannerLimits) -> ErrorReply | None:
    """The first reason this planner refuses the schema-valid ``request`` (module docstring),
    or None."""
    mid = request.mission_id

    def refuse(code: ErrorCode, field: str, message: str) -> ErrorReply:
        return ErrorReply(code=code, field=field, mission_id=mid, message=message)

    b = request.map.bounds
    area_km2 = (b.x_max_m - b.x_min_m) * (b.y_max_m - b.y_min_m) / 1e6
    if area_km2 > limits.max_area_km2 + 1e-9:
        return refuse("invalid_request", "map.bounds",
                      f"the operating area is {area_km2:.2f} km², more than this planner's "
                      f"{limits.max_area_km2:g} km² (its lattices grow with the area); split "
                      f"the mission or use a smaller area")
    nodes, step = horizon_nodes(request)
    if nodes > limits.max_horizon_nodes:
        return refuse("invalid_request", "planner.horizon_steps",
                      f"a horizon of N·Ts = {request.planner.horizon_s:g} s has {nodes} nodes "
                      f"of {step:g} s, more than this planner's {limits.max_horizon_nodes}")
    period = request.planner.replan_period_s
    if period < step - 1e-9:
        return refuse("invalid_request", "planner.replan_period_s",
                      f"{period:g} s is shorter than the {request.planner.preset} NLP's node "
                      f"step {step:g} s: a replan would not move the horizon by a node")
    need, have = turn_room_m(request)
    if need > have:
        wind = request.wind.speed_m_s
        field = "wind.speed_m_s" if wind > 0 else "vehicle.bank_limit_deg"
        return refuse("infeasible", field,
                      f"the widest turn at the bank limit {request.vehicle.bank_limit_deg:g}° "
                      f"(ground radius {ground_turn_radius_max(request):.0f} m downwind"
                      f"{f' in {wind:g} m/s of wind' if wind > 0 else ''}, plus the roll-in) "
                      f"needs {need:.0f} m across; the operating area has {have:.0f} m inside "
                      f"its margins")
    late = time_limit_refusal(reach_time_lower_bound_s(request), request,
                              "even the straight flight at full airspeed")
    if late is not None:
        return refuse("infeasible", "planner.time_limit_s", late.split(": ", 1)[1])
    unflyable = check_start_escape(request)
    if unflyable is not None:
        return refuse("infeasible", "start", unflyable)
    return None


def culled_zones(request: MissionRequest, limits: PlannerLimits) -> list[NoFlyZone]:
    """The zones the planner plans against (module docstring), in their original order."""
    zones = request.map.no_fly_zones
    if not zones:
        return []
    b = request.map.bounds
    r_uav = request.vehicle.safety_radius_m
    x = np.array([z.x_m for z in zones])
    y = np.array([z.y_m for z in zones])
    r = np.array([z.radius_m for z in zones])
    # distance from each centre to the area (0 inside)
    dx = np.maximum(np.maximum(b.x_min_m - x, x - b.x_max_m), 0.0)
    dy = np.maximum(np.maximum(b.y_min_m - y, y - b.y_max_m), 0.0)
    keep = np.hypot(dx, dy) <= r + r_uav + limits.cull_margin_m
    # a zone inside another one (of identical zones the first stays)
    tree = cKDTree(np.column_stack([x, y]))
    inside = tree.query_ball_point(np.column_stack([x, y]), r, return_sorted=False)
    for j in np.flatnonzero(keep):
        cand = np.asarray(inside[j], dtype=np.int64)
        if cand.size < 2:
            continue
        cand = cand[cand != j]
        d = np.hypot(x[cand] - x[j], y[cand] - y[j])
        same = (d == 0.0) & (r[cand] == r[j])
        covered = (d + r[cand] <= r[j]) & (~same | (cand > j))
        keep[cand[covered]] = False
    return [z for z, k in zip(zones, keep, strict=True) if k]


def planned_request(request: MissionRequest, limits: PlannerLimits) -> MissionRequest:
    """``request`` with only the zones that can matter (the same request when none is culled)."""
    zones = culled_zones(request, limits)
    if len(zones) == len(request.map.no_fly_zones):
        return request
    return request.model_copy(
        update={"map": request.map.model_copy(update={"no_fly_zones": zones})})
