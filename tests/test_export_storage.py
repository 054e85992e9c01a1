"""Each firmware's storage rules: what the autopilot gives back for what was uploaded.

The exporter's rules (services/export/storage.py) and the test autopilot's storage
(tests/mavlink_peer.py) are two readings of the firmwares' source; they must agree item by
item, a correct upload must verify, and a changed one must not."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_peer import (
    MavlinkPeer,
    ardupilot_item,
    ardupilot_record,
    fence_item,
    px4_item,
    px4_record,
)
from test_export_support import free_udp_port, request, run_with_mission_raw, s_curve

from planners.mission_items import ExportSettings, MissionExport, RawItem, build_export
from services.export.mavsdk_upload import to_mavsdk, upload
from services.export.report import compare
from services.export.storage import stored_form

pytestmark = pytest.mark.timeout(60)
FAST = {"connect_timeout_s": 3.0}
FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
          "param4", "x", "y", "z", "mission_type")


def raw(**kw: Any) -> RawItem:
    base = dict(seq=1, frame=3, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0,
                param3=0.0, param4=0.0, x=397508000, y=304819000, z=100.0, mission_type=0)
    base.update(kw)
    return RawItem(**base)  # type: ignore[arg-type]


def as_dict(item: RawItem) -> dict[str, Any]:
    return {k: getattr(item, k) for k in FIELDS}


def peer_readback(item: RawItem, firmware: str) -> dict[str, Any]:
    d = as_dict(item)
    if item.mission_type == 1:
        return fence_item(d, firmware)  # type: ignore[arg-type]
    if firmware == "ardupilot":
        rec = ardupilot_record(d)
        assert not isinstance(rec, int)
        return ardupilot_item(rec, item.seq)
    rec = px4_record(d)
    assert not isinstance(rec, int)
    return px4_item(rec, item.seq)


@pytest.fixture(scope="module")
def export() -> MissionExport:
    path = s_curve()
    return build_export(request(altitude_m=100.0), [tuple(p) for p in path],
                        ExportSettings(firmware="ardupilot"))


def test_ardupilot_stores_do_commands_without_a_frame() -> None:
    item = raw(frame=2, command=178, x=0, y=0, z=0.0, param2=23.15, param3=-1.0)
    back = peer_readback(item, "ardupilot")
    assert back["frame"] == 0 and (back["x"], back["y"], back["z"]) == (0, 0, 0.0)
    assert compare([item], [RawItem(**back)], firmware="ardupilot") == []
    # by PX4's rule (frame kept as uploaded) it is a difference; PX4 keeps frame 2
    assert [m.field for m in compare([item], [RawItem(**back)], firmware="px4")] == ["frame"]
    assert peer_readback(item, "px4")["frame"] == 2


def test_ardupilot_keeps_radii_in_whole_metres() -> None:
    item = raw(param2=91.3, param3=3.9)
    back = RawItem(**peer_readback(item, "ardupilot"))
    assert (back.param2, back.param3) == (91.0, 3.0)
    notes: list[str] = []
    assert compare([item], [back], firmware="ardupilot", notes=notes) == []
    assert notes == ["mission seq 1: ardupilot stores param2 91.3 as 91, param3 3.9 as 3"]
    assert RawItem(**peer_readback(raw(param2=300.0), "ardupilot")).param2 == 255.0
    # a vehicle that gave back 92 for 91.3 did not store what was sent
    wrong = replace(back, param2=92.0)
    assert [(m.field, m.expected) for m in compare([item], [wrong], firmware="ardupilot")] == \
        [("param2", 91.0)]


def test_loiter_radius_and_direction_survive_both_firmwares() -> None:
    for cmd, field in ((17, "param3"), (31, "param2")):
        for radius in (95.0, -95.0, 95.7):
            item = raw(command=cmd, **{field: radius, "param4": 1.0 if cmd == 31 else 0.0})
            for fw in ("ardupilot", "px4"):
                back = RawItem(**peer_readback(item, fw))
                expect = stored_form(item, fw)  # type: ignore[arg-type]
                assert getattr(back, field) == getattr(expect, field)
                assert (getattr(back, field) < 0) == (radius < 0)  # the direction
                assert compare([item], [back], firmware=fw) == []  # type: ignore[arg-type]
            assert RawItem(**peer_readback(item, "ardupilot")).__getattribute__(field) == \
                float(int(abs(radius))) * (1 if radius > 0 else -1)


def test_takeoff_pitch_is_whole_degrees_on_ardupilot_and_lost_on_px4() -> None:
    item = raw(command=22, param1=15.6, z=30.0)
    assert RawItem(**peer_readback(item, "ardupilot")).param1 == 15.0
    assert RawItem(**peer_readback(item, "px4")).param1 == 0.0
    for fw in ("ardupilot", "px4"):
        assert compare([item], [RawItem(**peer_readback(item, fw))], firmware=fw) == []  # type: ignore[arg-type]


def test_altitude_is_whole_centimetres_on_ardupilot_float_on_px4() -> None:
    item = raw(z=243.847)
    ap = RawItem(**peer_readback(item, "ardupilot"))
    assert ap.z == pytest.approx(243.84, abs=1e-4) and ap.frame == 3
    px4 = RawItem(**peer_readback(item, "px4"))
    assert px4.z == pytest.approx(243.847, abs=1e-4) and px4.frame == 6
    assert compare([item], [ap], firmware="ardupilot") == []
    assert compare([item], [px4], firmware="px4") == []
    # 1 cm off is a difference on both
    assert compare([item], [replace(ap, z=ap.z + 0.01)], firmware="ardupilot")
    assert compare([item], [replace(px4, z=px4.z + 0.01)], firmware="px4")


def test_fence_items_come_back_without_frame_or_altitude() -> None:
    vertex = raw(seq=0, frame=0, command=5001, param1=4.0, z=0.0, mission_type=1, current=1,
                 autocontinue=0)
    circle = raw(seq=4, frame=0, command=5004, param1=25.37, z=0.0, mission_type=1,
                 autocontinue=0)
    for fw, frame in (("ardupilot", 0), ("px4", 5)):
        for item in (vertex, circle):
            back = RawItem(**peer_readback(item, fw))
            assert back.frame == frame and back.current == 0 and back.autocontinue == 0
            assert back.param1 == pytest.approx(item.param1, rel=1e-7)
            assert compare([item], [back], firmware=fw, kind="geofence") == []  # type: ignore[arg-type]


def test_px4_refuses_a_do_command_in_a_global_frame() -> None:
    assert isinstance(px4_record(as_dict(raw(command=178, frame=3))), int)
    assert not isinstance(ardupilot_record(as_dict(raw(command=178, frame=3))), int)


ITEMS = st.builds(
    raw,
    command=st.sampled_from([16, 17, 22, 31, 178, 20]),
    param1=st.floats(0, 300), param2=st.floats(-300, 300), param3=st.floats(-300, 300),
    param4=st.floats(0, 1), z=st.floats(-100, 5000), frame=st.sampled_from([0, 3, 5, 6]),
    x=st.integers(-900_000_000, 900_000_000), y=st.integers(-1_800_000_000, 1_800_000_000))


@settings(max_examples=300, deadline=None)
@given(item=ITEMS, firmware=st.sampled_from(["ardupilot", "px4"]))
def test_the_two_readings_of_the_firmwares_agree(item: RawItem, firmware: str) -> None:
    if item.command in (178, 20):
        item = replace(item, frame=2)  # PX4 takes commands without a position in frame 2 only
    back = RawItem(**peer_readback(item, firmware))
    assert compare([item], [back], firmware=firmware) == []  # type: ignore[arg-type]
    expect = as_dict(stored_form(item, firmware))  # type: ignore[arg-type]
    for k, v in dict(as_dict(back), current=0).items():
        assert expect[k] == pytest.approx(v, rel=1e-6, abs=1e-6), k  # float32 arithmetic


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_an_export_verifies_on_each_firmware(export: MissionExport, autopilot: str) -> None:
    """The mission with takeoff, speed change, climb circle, whole-metre radii and loiter."""
    port = free_udp_port()
    with MavlinkPeer(port, autopilot=autopilot):  # type: ignore[arg-type]
        report = upload(export, f"udpin://127.0.0.1:{port}", **FAST)
    assert report.verified, report.mismatches
    assert report.error is None
    assert not [n for n in report.notes if "stores" in n and autopilot == "ardupilot"]


def test_a_wrong_readback_is_named_in_the_error(export: MissionExport) -> None:
    port = free_udp_port()
    with MavlinkPeer(port, autopilot="ardupilot", fault="alter_item", fault_seq=3,
                     fault_mission_type=0, alter={"param2": 7.0}):
        report = upload(export, f"udpin://127.0.0.1:{port}", **FAST)
    assert not report.verified
    assert report.error is not None and report.error.startswith("read-back differs: mission seq 3")
    assert report.mismatches[0].field == "param2"


def test_px4_refusal_of_a_frame_is_an_upload_error() -> None:
    items = [raw(seq=0, current=1), raw(seq=1, command=178, frame=3, x=0, y=0)]

    async def body(plugin: Any) -> Any:
        await plugin.upload_mission([to_mavsdk(i) for i in items])

    port = free_udp_port()
    with MavlinkPeer(port, autopilot="px4") as peer, pytest.raises(Exception, match="UNSUPPORTED"):
        run_with_mission_raw(port, body)
    assert peer.items(0) == []
