"""A planner's load: the admitted cost of the missions it flies against its capacity.

This is the hook between admission and ownership. ``PlannerService`` takes any
:class:`LoadModel`; it refuses a mission locally when ``admitted_cost() + cost_of(request)``
exceeds ``capacity()``, publishes ``admitted_cost()`` and ``capacity()`` as a ``PlannerLoad``
(``skytether/v1/planners/{id}/load``), and placement (placement.py) balances on the published
figures. :class:`MissionCount` is the model until a cost model is plugged in: every mission
costs 1 and the capacity is ``--max-missions``. A cost model (solver seconds per second of
flight against what the planner's workers deliver) implements the same three methods with
``unit = "solver_s_per_s"``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from schemas import MissionRequest, PlannerLoad

LoadUnit = Literal["missions", "solver_s_per_s"]
SLACK = 1e-9
"""Rounding allowance of the fit test."""


class LoadModel(Protocol):
    """What a planner can take on and what it has taken on, in one unit."""

    @property
    def unit(self) -> LoadUnit: ...

    def capacity(self) -> float:
        """The most admitted cost the planner flies at once."""
        ...

    def admitted_cost(self) -> float:
        """The cost of the missions the planner flies now."""
        ...

    def cost_of(self, request: MissionRequest) -> float:
        """The expected cost of one more mission."""
        ...


@dataclass
class MissionCount:
    """Count-based load: each mission costs 1, capacity is the mission limit."""

    max_missions: int
    active: Callable[[], int]
    unit: LoadUnit = "missions"

    def capacity(self) -> float:
        return float(self.max_missions)

    def admitted_cost(self) -> float:
        return float(self.active())

    def cost_of(self, request: MissionRequest) -> float:
        return 1.0


def fits(model: LoadModel, request: MissionRequest) -> bool:
    """Whether the planner can take ``request`` on without exceeding its capacity."""
    return model.admitted_cost() + model.cost_of(request) <= model.capacity() + SLACK


def describe(model: LoadModel, planner_id: str) -> str:
    """``planner p0 has admitted 3 of 3 missions`` (for a ``busy`` message)."""
    unit = "missions" if model.unit == "missions" else "solver-s/s"
    return (f"planner {planner_id} has admitted {model.admitted_cost():g} of "
            f"{model.capacity():g} {unit}")


def snapshot(model: LoadModel, planner_id: str, sequence: int, missions: int) -> PlannerLoad:
    return PlannerLoad(
        planner_id=planner_id,
        sequence=sequence,
        unit=model.unit,
        admitted=max(0.0, model.admitted_cost()),
        capacity=max(0.0, model.capacity()),
        missions=missions,
    )
