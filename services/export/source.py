"""What to export: a mission record, a plan with its request, or a bare request (offline plan)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from planners.mission_items import ExportError
from schemas import HorizonState, MissionRecord, MissionRequest, Plan, first_error


@dataclass(frozen=True)
class Source:
    request: MissionRequest
    trajectory: list[tuple[float, float]]
    kind: str
    """``mission record``, ``plan`` or ``offline plan``."""
    notes: list[str] = field(default_factory=list)


def trajectory_of(plan: Plan) -> list[tuple[float, float]]:
    """The dense trajectory of a plan: its horizon, else its waypoints."""
    if plan.horizon:
        return [(h.x_m, h.y_m) for h in plan.horizon]
    return [(w.x_m, w.y_m) for w in plan.waypoints]


def _validated(model: Any, data: Any, prefix: str) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        field, reason = first_error(exc)
        name = ".".join(p for p in (prefix, field) if p)
        raise ExportError(name or "(root)", reason) from None


def from_record(record: MissionRecord) -> Source:
    if record.last_plan is None:
        raise ExportError("last_plan", f"mission {record.request.mission_id!r} has no plan yet: "
                          "no waypoints to export")
    return Source(record.request, trajectory_of(record.last_plan), "mission record")


def from_plan(request: MissionRequest, plan: Plan) -> Source:
    if plan.mission_id != request.mission_id:
        raise ExportError("plan.mission_id", f"{plan.mission_id!r} is not the request's mission "
                          f"{request.mission_id!r}")
    return Source(request, trajectory_of(plan), "plan")


def _xy_of(result: Any) -> list[tuple[float, float]]:
    """The dense (x, y) of what the offline planner returned (an OfflineRun: flown x, y)."""
    xs, ys = getattr(result, "x", None), getattr(result, "y", None)
    if xs is not None and ys is not None and not isinstance(result, (Plan, HorizonState)):
        return [(float(a), float(b)) for a, b in zip(xs, ys, strict=True)]
    for attr in ("plan", "trajectory", "horizon"):
        inner = getattr(result, attr, None)
        if inner is not None and inner is not result:
            return _xy_of(inner)
    if isinstance(result, Plan):
        return trajectory_of(result)
    if isinstance(result, Sequence) or hasattr(result, "__array__"):
        out = []
        for p in list(result):
            if isinstance(p, HorizonState):
                out.append((p.x_m, p.y_m))
            else:
                out.append((float(p[0]), float(p[1])))
        return out
    raise ExportError("request", f"the offline planner returned {type(result).__name__}, "
                      "not a trajectory")


def from_request(request: MissionRequest,
                 progress: Callable[[float, float], None] | None = None,
                 tracking_margin_m: float = 0.0) -> Source:
    """Fly the request offline with ``planners.trajectory.fly_offline`` (``progress(t_s,
    remaining_m)`` after every replan) and export the flown trajectory. The flight keeps
    ``tracking_margin_m`` more from the zones than the request's r_UAV (the CLI passes the
    autopilot's tracking margin plus the simplification tolerance), so that the legs can keep
    the tracking margin and the flown track stays outside the fence (r_area + r_UAV)."""
    try:
        module = importlib.import_module("planners.trajectory")
        fly_offline = module.fly_offline
    except (ModuleNotFoundError, AttributeError):
        raise ExportError("request", "a bare mission request needs the offline planner "
                          "(planners.trajectory.fly_offline), which is not available: export a "
                          "mission record or {\"request\": ..., \"plan\": ...}") from None
    planned = request
    if tracking_margin_m > 0.0:
        vehicle = request.vehicle.model_copy(update={
            "safety_radius_m": request.vehicle.safety_radius_m + tracking_margin_m})
        planned = request.model_copy(update={"vehicle": vehicle})
    run = fly_offline(planned, progress=progress) if progress else fly_offline(planned)
    source = Source(request, _xy_of(run), "offline plan")
    if tracking_margin_m > 0.0:
        source.notes.append(f"planned offline with r_UAV {planned.vehicle.safety_radius_m:g} m "
                            f"(the request's {request.vehicle.safety_radius_m:g} m + "
                            f"{tracking_margin_m:g} m for the autopilot's tracking and the "
                            "legs' tolerance); the fence "
                            f"keeps r_area + {request.vehicle.safety_radius_m:g} m")
    metrics = getattr(run, "metrics", None)
    if metrics is not None and not getattr(metrics, "reached", True):
        source.notes.append("the offline flight did not reach the target")
    return source


def load_source(doc: Any,
                progress: Callable[[float, float], None] | None = None,
                tracking_margin_m: float = 0.0) -> Source:
    """A :class:`Source` from parsed JSON: MissionRecord, {request, plan} or MissionRequest
    (``progress`` and ``tracking_margin_m`` are handed to the offline planner)."""
    if not isinstance(doc, dict):
        raise ExportError("(root)", "expected a JSON object (mission record, "
                          "{\"request\", \"plan\"} or mission request)")
    if "status" in doc and "request" in doc:
        return from_record(_validated(MissionRecord, doc, ""))
    if "request" in doc and "plan" in doc:
        request = _validated(MissionRequest, doc["request"], "request")
        return from_plan(request, _validated(Plan, doc["plan"], "plan"))
    if "planner_id" in doc or "horizon" in doc:
        raise ExportError("request", "a plan alone has no map or origin: give "
                          "{\"request\": ..., \"plan\": ...} or a mission record")
    try:
        req = _validated(MissionRequest, doc, "")
    except ExportError as exc:
        raise ExportError(exc.field, f"{exc.reason} (read as a mission request; a mission record "
                          "or {\"request\", \"plan\"} also works)") from None
    return from_request(req, progress, tracking_margin_m)
