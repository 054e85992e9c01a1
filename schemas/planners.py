"""Messages between planners: load (for placement) and mission copies (for a joining planner)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from schemas.common import BusMessage, NonNegative
from schemas.messages import MissionRecord

PlannerId = Field(min_length=1, max_length=128)


class PlannerLoad(BusMessage):
    """``skytether/v1/planners/{planner_id}/load``: the planner's admitted cost against its
    capacity, on every change and once a period; dropped with the planner's liveliness token.

    ``unit`` names the cost: ``missions`` (each mission costs 1, capacity = the mission limit)
    or ``solver_s_per_s`` (expected solver seconds per second of a mission, capacity = what the
    planner's workers deliver)."""

    planner_id: str = PlannerId
    sequence: int = Field(ge=0)
    unit: Literal["missions", "solver_s_per_s"] = "missions"
    admitted: NonNegative
    capacity: NonNegative
    missions: int = Field(ge=0)
    warm_copies: int = Field(default=0, ge=0)
    """Missions of other planners whose planner this one holds built (their successor's warm
    copy): it takes each over without a build."""


class MissionCopy(BusMessage):
    """One reply of ``skytether/v1/planners/{planner_id}/missions``: a mission the planner flies,
    with what a successor needs to continue it and to compute its metrics."""

    record: MissionRecord
    assigned_planner_id: str | None = None
    sequence_seen: int = Field(default=-1, ge=-1)
    track: list[tuple[float, float, float, float]] = Field(default_factory=list,
                                                          max_length=1_000_000)
    """(t_s, x_m, y_m, roll_rad) of every flying telemetry sample so far."""
    solve_ms: list[NonNegative] = Field(default_factory=list, max_length=1_000_000)
    fallbacks: int = Field(default=0, ge=0)
    deadline_misses: int = Field(default=0, ge=0)
