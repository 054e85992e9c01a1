"""Placement by rendezvous hashing with bounded loads (pure logic; properties over loads)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from services.planner.ownership import ranking
from services.planner.placement import LoadView, PlacementSettings, candidates

NAMES = [f"p{i}" for i in range(6)]


@st.composite
def fleets(draw: st.DrawFn) -> dict[str, LoadView]:
    names = draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=6, unique=True))
    out = {}
    for n in names:
        cap = draw(st.integers(1, 12))
        out[n] = LoadView(float(draw(st.integers(0, cap))), float(cap))
    return out


@given(fleets(), st.text("abcdef0123", min_size=1, max_size=8))
def test_every_live_planner_is_asked_and_one_with_room_first(
    loads: dict[str, LoadView], mid: str
) -> None:
    order = candidates(mid, loads, loads, 1.0)
    assert sorted(order) == sorted(loads)
    with_room = [p for p in order if loads[p].has_room(1.0)]
    if with_room:
        assert loads[order[0]].has_room(1.0)
        assert order[: len(with_room)] == with_room  # the full ones are asked last


@given(fleets(), st.text("abcdef0123", min_size=1, max_size=8))
def test_the_first_candidate_is_below_the_bound(loads: dict[str, LoadView], mid: str) -> None:
    eps = PlacementSettings().epsilon
    total_a = sum(v.admitted for v in loads.values())
    total_c = sum(v.capacity for v in loads.values())
    first = loads[candidates(mid, loads, loads, 1.0)[0]]
    if any(v.has_room(1.0) and v.admitted / v.capacity < (1 + eps) * (total_a + 1) / total_c
           for v in loads.values()):
        assert first.admitted / first.capacity < (1 + eps) * (total_a + 1) / total_c


def test_equal_loads_keep_the_rendezvous_order_and_primary_only_has_no_spill() -> None:
    live = set(NAMES)
    even = {p: LoadView(2.0, 10.0) for p in live}
    assert candidates("m-7", live, even, 1.0) == ranking("m-7", live)
    assert candidates("m-7", live, even, 1.0, PlacementSettings(balance=False)) == [
        ranking("m-7", live)[0]
    ]


@given(st.lists(st.integers(1, 8), min_size=2, max_size=5),
       st.lists(st.integers(1, 40), min_size=1, max_size=60))
def test_no_busy_below_total_capacity_and_loads_stay_balanced(
    capacities: list[int], lengths: list[int]
) -> None:
    """Missions of uneven lengths arrive one a tick; each is placed by the rule (every planner's
    load known exactly): none is refused while the total admitted cost is below capacity, and
    no planner's utilisation passes the bound by more than one mission."""
    live = {f"p{i}": float(c) for i, c in enumerate(capacities)}
    flying: dict[str, list[int]] = {p: [] for p in live}  # remaining ticks of each mission
    eps = PlacementSettings().epsilon
    for tick, length in enumerate(lengths):
        for p in flying:
            flying[p] = [t - 1 for t in flying[p] if t > 1]
        loads = {p: LoadView(float(len(flying[p])), live[p]) for p in live}
        total = sum(len(v) for v in flying.values())
        order = candidates(f"m{tick}", live, loads, 1.0)
        taker = next((p for p in order if loads[p].has_room(1.0)), None)
        if total < sum(live.values()):
            assert taker is not None
        if taker is None:
            continue
        u = loads[taker].admitted / live[taker]
        assert u < (1 + eps) * (total + 1) / sum(live.values()) or not any(
            loads[p].has_room(1.0)
            and loads[p].admitted / live[p] < (1 + eps) * (total + 1) / sum(live.values())
            for p in live
        )
        flying[taker].append(length)
