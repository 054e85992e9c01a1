"""A planner's load: the admitted cost of the missions it flies against its capacity.

This is the hook between admission and placement. A planner publishes ``admitted_cost()`` and
``capacity()`` of its :class:`LoadModel` as a ``PlannerLoad`` (``skytether/v1/planners/{id}/load``)
and placement (placement.py) ranks candidates by the published figures; the authoritative test
stays each planner's own ledger (admission.py), which reserves or answers ``busy``.
:class:`ReservedCost` is the model in service: solver-seconds per second reserved against the
capacity the workers deliver; a planner at its mission limit (``--max-missions``) publishes itself
as full.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from schemas import MissionRequest, PlannerLoad
from services.planner.admission import AdmissionControl
from services.planner.validation import horizon_nodes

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

    def cost_of(self, planned: MissionRequest) -> float:
        """The expected cost of one more mission (the request the workers would plan)."""
        ...


@dataclass
class ReservedCost:
    """Cost-based load over the admission ledger (solver-seconds per second)."""

    admission: AdmissionControl
    active: Callable[[], int]
    """Missions this planner flies now (for the mission limit)."""
    unit: LoadUnit = "solver_s_per_s"

    def capacity(self) -> float:
        return self.admission.capacity()

    def admitted_cost(self) -> float:
        limit = self.admission.settings.max_missions
        if limit is not None and self.active() >= limit:
            return max(self.capacity(), self.admission.admitted_cost())
        return self.admission.admitted_cost()

    def cost_of(self, planned: MissionRequest) -> float:
        return self.admission.quote(planned, horizon_nodes(planned)[0]).reserved


def snapshot(model: LoadModel, planner_id: str, sequence: int, missions: int,
             warm_copies: int = 0) -> PlannerLoad:
    return PlannerLoad(
        planner_id=planner_id,
        sequence=sequence,
        unit=model.unit,
        admitted=max(0.0, model.admitted_cost()),
        capacity=max(0.0, model.capacity()),
        missions=missions,
        warm_copies=warm_copies,
    )
