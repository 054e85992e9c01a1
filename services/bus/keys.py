"""Zenoh key expressions of the Skytether bus contract (docs/bus.md)."""

from __future__ import annotations

ROOT = "skytether/v1"
ALL = f"{ROOT}/**"
SUBMIT = f"{ROOT}/missions/submit"
REQUESTS = f"{ROOT}/missions/requests"
ERRORS = f"{ROOT}/errors"
MISSION_ANY = f"{ROOT}/missions/*"
STATUS_ANY = f"{ROOT}/missions/*/status"
PLAN_ANY = f"{ROOT}/missions/*/plan"
TELEMETRY_ANY = f"{ROOT}/vehicles/*/telemetry"
ALIVE_ANY = f"{ROOT}/alive/**"
EXPORT_ANY = f"{ROOT}/export/*"
LOAD_ANY = f"{ROOT}/planners/*/load"
MISSION_COPIES_ANY = f"{ROOT}/planners/*/missions"

MAX_PAYLOAD_BYTES = 1 << 20
"""Larger payloads are refused with ``payload_too_large``."""

ROLES = ("planner", "vehicle", "recorder", "exporter", "console")


def mission(mission_id: str) -> str:
    return f"{ROOT}/missions/{mission_id}"


def status(mission_id: str) -> str:
    return f"{ROOT}/missions/{mission_id}/status"


def plan(mission_id: str) -> str:
    return f"{ROOT}/missions/{mission_id}/plan"


def abort(mission_id: str) -> str:
    return f"{ROOT}/missions/{mission_id}/abort"


def telemetry(vehicle_id: str) -> str:
    return f"{ROOT}/vehicles/{vehicle_id}/telemetry"


def alive(role: str, instance: str) -> str:
    return f"{ROOT}/alive/{role}/{instance}"


def planner_load(planner_id: str) -> str:
    return f"{ROOT}/planners/{planner_id}/load"


def planner_assign(planner_id: str) -> str:
    return f"{ROOT}/planners/{planner_id}/assign"


def planner_missions(planner_id: str) -> str:
    return f"{ROOT}/planners/{planner_id}/missions"


def export(mission_id: str) -> str:
    return f"{ROOT}/export/{mission_id}"


def mission_id_of(key: str) -> str | None:
    """``abc`` from ``skytether/v1/missions/abc/...``; None for other keys."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[0] == "skytether" and parts[2] == "missions":
        return parts[3]
    return None


def _parts(key: object) -> list[str]:
    parts = str(key).split("/")
    return parts if len(parts) >= 3 and "/".join(parts[:2]) == ROOT else []


def alive_of(key: object) -> tuple[str, str] | None:
    """``(role, instance)`` from ``skytether/v1/alive/{role}/{instance}``; None otherwise."""
    p = _parts(key)
    return (p[3], p[4]) if len(p) == 5 and p[2] == "alive" else None


def vehicle_id_of(key: object) -> str | None:
    """``uav-1`` from ``skytether/v1/vehicles/uav-1/telemetry``; None otherwise."""
    p = _parts(key)
    return p[3] if len(p) == 5 and p[2] == "vehicles" and p[4] == "telemetry" else None


def export_mission_of(key: object) -> str | None:
    """``abc`` from ``skytether/v1/export/abc``; None otherwise."""
    p = _parts(key)
    return p[3] if len(p) == 4 and p[2] == "export" else None


def mission_leaf_of(key: object) -> tuple[str, str] | None:
    """``(mission id, leaf)`` from ``skytether/v1/missions/{id}/{leaf}`` (status, plan,
    abort); None otherwise."""
    p = _parts(key)
    return (p[3], p[4]) if len(p) == 5 and p[2] == "missions" else None
