"""Where a new mission goes: rendezvous hashing with bounded loads.

The mission's *primary* is the rendezvous owner over the live planners (ownership.py): every
planner computes the same one, so a submission is answered once, by it. The primary walks the
mission's rendezvous ranking and places the mission on the first planner whose utilisation
(admitted cost / capacity) is below the bound

    (1 + ε) · (L + c) / C,

with L the admitted cost of all planners, C their capacity and c the new mission's cost: the
consistent-hashing-with-bounded-loads rule of Mirrokni, Thorup & Zadimoghaddam (SODA 2018,
"Consistent Hashing with Bounded Loads"), weighted by capacity. Some planner is always below
the bound (the least utilised one is at most at L / C), so the rule only reorders; each
planner's own capacity test is authoritative: a candidate whose published load was stale
answers ``busy`` and the primary asks the next. The reply is ``busy`` only after every live
planner has refused. A mission stays with the planner it was placed on until that planner's
liveliness token goes; then the rendezvous owner among the live planners takes it over
(ownership.py), as before.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from services.planner.load import SLACK
from services.planner.ownership import ranking


@dataclass(frozen=True)
class PlacementSettings:
    """How the primary places a mission."""

    balance: bool = True
    """False: the rendezvous owner alone (no bounded loads, no spill: ``busy`` when it is full)."""
    epsilon: float = 0.25
    """ε of the load bound: a planner takes a mission while its utilisation is below (1 + ε)
    times the mean."""
    assign_timeout_s: float = 1.0
    """How long the primary waits for a candidate's answer before asking the next."""
    load_period_s: float = 1.0
    """A planner republishes its load at least this often."""


@dataclass(frozen=True)
class LoadView:
    """A planner's load as last published (or, for the planner itself, as it is now)."""

    admitted: float
    capacity: float

    def has_room(self, cost: float) -> bool:
        return self.admitted + cost <= self.capacity + SLACK


def candidates(
    mission_id: str,
    live: Iterable[str],
    loads: Mapping[str, LoadView],
    cost: float,
    settings: PlacementSettings = PlacementSettings(),
) -> list[str]:
    """Live planners in the order the primary asks them to take the mission.

    First those below the load bound with room, in rendezvous order; then the others with
    room; last those full by their last published load (asked anyway: it may be stale). A
    planner with no published load yet counts as empty.
    """
    order = ranking(mission_id, live)
    if not settings.balance:
        return order[:1]
    views = {p: loads.get(p, LoadView(0.0, 0.0)) for p in order}
    known = [v for p, v in views.items() if p in loads]
    total_capacity = sum(v.capacity for v in known)
    total_admitted = sum(v.admitted for v in known)
    bound = (
        (1.0 + settings.epsilon) * (total_admitted + cost) / total_capacity
        if total_capacity > 0
        else float("inf")
    )

    def room(p: str) -> bool:
        return p not in loads or views[p].has_room(cost)

    def below_bound(p: str) -> bool:
        v = views[p]
        return p not in loads or (v.capacity > 0 and v.admitted / v.capacity < bound)

    first = [p for p in order if room(p) and below_bound(p)]
    then = [p for p in order if room(p) and p not in first]
    full = [p for p in order if not room(p)]
    return first + then + full
