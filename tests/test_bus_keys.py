"""Bus key parsers: each inverts its builder in services/bus/keys.py and refuses other keys."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from services.bus import keys

name = st.text(st.characters(min_codepoint=33, max_codepoint=126, exclude_characters="/*$#?"),
               min_size=1, max_size=20)


@given(role=st.sampled_from(keys.ROLES), instance=name, mid=name, vid=name)
def test_each_parser_inverts_its_builder(role: str, instance: str, mid: str, vid: str) -> None:
    assert keys.alive_of(keys.alive(role, instance)) == (role, instance)
    assert keys.vehicle_id_of(keys.telemetry(vid)) == vid
    assert keys.export_mission_of(keys.export(mid)) == mid
    assert keys.mission_leaf_of(keys.status(mid)) == (mid, "status")
    assert keys.mission_leaf_of(keys.plan(mid)) == (mid, "plan")
    assert keys.mission_id_of(keys.plan(mid)) == mid


def test_parsers_refuse_other_keys() -> None:
    others = ["skytether/v1/missions/submit", "skytether/v2/alive/planner/p0", "alive/planner/p0",
              "skytether/v1/vehicles/uav/status", "skytether/v1/export", "x/y/z/w/v"]
    for key in others:
        assert keys.alive_of(key) is None
        assert keys.vehicle_id_of(key) is None
        assert keys.export_mission_of(key) is None
        assert keys.mission_leaf_of(key) is None
    assert keys.alive_of(keys.telemetry("uav")) is None
    assert keys.vehicle_id_of(keys.alive("vehicle", "v0")) is None
