"""The Skytether contract: pydantic models of every message and file. Imports nothing of ours."""

from pydantic import BaseModel

from schemas.common import SCHEMA_VERSION, FieldError, field_errors, first_error
from schemas.console import ConsoleCommand, ConsoleReply, FieldProblem
from schemas.messages import (
    TERMINAL_STATES,
    ErrorReply,
    HorizonState,
    MissionMetrics,
    MissionRecord,
    MissionStatus,
    Plan,
    SolveStats,
    Telemetry,
    Waypoint,
)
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
from schemas.planners import MissionCopy, PlannerLoad

__all__ = [
    "SCHEMA_VERSION",
    "TERMINAL_STATES",
    "AhpJudgment",
    "BaseStation",
    "Bounds",
    "ConsoleCommand",
    "ConsoleReply",
    "ErrorReply",
    "FieldError",
    "FieldProblem",
    "GeodeticOrigin",
    "HorizonState",
    "MissionCopy",
    "MissionMap",
    "MissionMetrics",
    "MissionRecord",
    "MissionRequest",
    "MissionStatus",
    "NoFlyZone",
    "ObjectiveWeights",
    "Plan",
    "PlannerLoad",
    "PlannerSettings",
    "Point2",
    "SolveStats",
    "StartPose",
    "Telemetry",
    "VehicleSpec",
    "Waypoint",
    "WindSpec",
    "field_errors",
    "first_error",
]

EXPORTED_MODELS: dict[str, type[BaseModel]] = {
    "MissionRequest": MissionRequest,
    "MissionMap": MissionMap,
    "Plan": Plan,
    "Telemetry": Telemetry,
    "MissionStatus": MissionStatus,
    "MissionRecord": MissionRecord,
    "ErrorReply": ErrorReply,
    "MissionMetrics": MissionMetrics,
    "ConsoleCommand": ConsoleCommand,
    "ConsoleReply": ConsoleReply,
    "PlannerLoad": PlannerLoad,
    "MissionCopy": MissionCopy,
}
"""Models whose JSON Schema is committed under ``schemas/json/``."""
