"""MAVSDK 4.x (mission_raw) upload, read-back and verify against the pymavlink test autopilot."""

from __future__ import annotations

import time
from typing import Any

import pytest
from mavlink_peer import MavlinkPeer
from test_export_support import (
    assert_same_items,
    default_zones,
    free_udp_port,
    request,
    run_with_mission_raw,
    s_curve,
)

from planners.mission_items import MissionExport, RawItem, build_export
from services.export.mavsdk_upload import (
    UploadError,
    connection_url,
    from_mavsdk,
    to_mavsdk,
    upload,
)
from services.export.report import compare

pytestmark = pytest.mark.timeout(60)
FAST = {"connect_timeout_s": 3.0}
"""Where a heartbeat is expected; the silent-autopilot test keeps the default."""


@pytest.fixture(scope="module")
def export() -> MissionExport:
    path = s_curve()
    return build_export(request(default_zones(path)), [tuple(p) for p in path])


def url(port: int) -> str:
    return f"udpin://127.0.0.1:{port}"


def test_connection_url_translates_the_deprecated_udp_form() -> None:
    assert connection_url("udp://:14540") == "udpin://0.0.0.0:14540"
    assert connection_url("udp://127.0.0.1:14550") == "udpin://127.0.0.1:14550"
    assert connection_url("udpout://10.0.0.2:14550") == "udpout://10.0.0.2:14550"
    assert connection_url("serial:///dev/ttyUSB0:57600") == "serial:///dev/ttyUSB0:57600"
    for bad in ("udp://14540", "udp://:99999", "http://x", "14540", ""):
        with pytest.raises(ValueError, match="is not"):
            connection_url(bad)


def test_px4_upload_download_equal(export: MissionExport) -> None:
    port = free_udp_port()
    with MavlinkPeer(port, autopilot="px4") as peer:
        report = upload(export, f"udp://:{port}", **FAST)  # the short form udp://:PORT, listening
        stored_mission, stored_fence = peer.items(0), peer.items(1)
    assert report.verified and not report.mismatches and report.error is None
    assert report.autopilot == "px4" and report.home_convention == "px4"
    assert report.mission_uploaded and report.fence_uploaded
    # what the vehicle holds is what we meant, independently of the report's own check
    assert_same_items(export.mission_items(home_item=False), stored_mission)
    assert_same_items(export.fence_items(), stored_fence)
    assert report.mission_items == len(stored_mission) and report.fence_items == len(stored_fence)


def test_ardupilot_home_convention(export: MissionExport) -> None:
    port = free_udp_port()
    real_home = (39.7600, 30.4900, 812.5)
    with MavlinkPeer(port, autopilot="ardupilot", home=real_home) as peer:
        report = upload(export, url(port), **FAST)
        stored = peer.items(0)
    assert report.verified, report.mismatches
    assert report.autopilot == "ardupilot" and report.home_convention == "ardupilot"
    ours = export.mission_items(home_item=True)
    assert_same_items(ours, stored)
    # seq 0 is the home placeholder; the first waypoint is seq 1 and was not lost
    first_wp = export.mission_items(home_item=False)[0]
    assert (stored[1]["x"], stored[1]["y"]) == (first_wp.x, first_wp.y)
    assert any("seq 0 is the vehicle's home" in n and "39.7600000" in n for n in report.notes)


def test_ardupilot_frame_twins_verify_equal() -> None:
    """ArduPilot reports frame 3 for an item uploaded with frame 6: same meaning, no mismatch."""
    port = free_udp_port()
    items = [RawItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 397508000, 304819000, 800.0, 0)] + [
        RawItem(k, 6, 16, int(k == 1), 1, 0, 10.0, 0, 0, 397508000 + 100 * k, 304819000,
                120.0, 0) for k in range(1, 4)]

    async def body(plugin: Any) -> list[RawItem]:
        await plugin.upload_mission([to_mavsdk(i) for i in items])
        return [from_mavsdk(m) for m in await plugin.download_mission()]

    with MavlinkPeer(port, autopilot="ardupilot"):
        back = run_with_mission_raw(port, body)
    assert [i.frame for i in back[1:]] == [3, 3, 3] and [i.current for i in back] == [0] * 4
    notes: list[str] = []
    assert compare(items, back, firmware="ardupilot", skip_home=True, notes=notes) == []
    # the same download is wrong for PX4, which gives back frame 6
    assert [m.field for m in compare(items, back, firmware="px4", skip_home=True)] == \
        ["frame"] * 3


def test_verify_catches_a_vehicle_that_changed_an_item(export: MissionExport) -> None:
    port = free_udp_port()
    with MavlinkPeer(port, fault="alter_item", fault_seq=2, fault_mission_type=0,
                     alter={"x": 1}):
        report = upload(export, url(port), **FAST)
    assert not report.verified
    assert [(m.kind, m.seq, m.field) for m in report.mismatches] == [("mission", 2, "lat_deg")]
    assert report.mismatches[0].downloaded - report.mismatches[0].uploaded == pytest.approx(1e-7)
    port = free_udp_port()
    with MavlinkPeer(port, fault="alter_item", fault_seq=0, fault_mission_type=0,
                     alter={"z": 0.02}):
        report = upload(export, url(port), **FAST)
    assert [(m.seq, m.field) for m in report.mismatches] == [(0, "altitude_m")]
    port = free_udp_port()
    with MavlinkPeer(port, fault="alter_item", fault_seq=0, fault_mission_type=0,
                     alter={"z": 0.004}):
        # PX4 keeps a 32-bit float altitude: a 4 mm change is a change
        assert [(m.seq, m.field) for m in upload(export, url(port), **FAST).mismatches] == \
            [(0, "altitude_m")]


def test_error_ack_names_the_item_and_keeps_the_previous_mission(export: MissionExport) -> None:
    port = free_udp_port()
    previous = [dict(seq=0, frame=3, command=16, current=1, autocontinue=1, param1=0.0,
                     param2=5.0, param3=0.0, param4=0.0, x=1, y=2, z=50.0, mission_type=0)]
    with MavlinkPeer(port, fault="error_ack", fault_seq=3, fault_mission_type=0) as peer:
        peer.preload(previous)
        with pytest.raises(UploadError) as err:
            upload(export, url(port), **FAST)
        kept = peer.items(0)
    msg = str(err.value)
    item3 = export.mission_items()[3]
    assert f"at item 3 of {len(export.mission_items())}" in msg
    assert f"{item3.lat_deg:.7f}°" in msg and "MISSION_ACK INVALID" in msg
    assert "keeps its previous mission" in msg and "\n" not in msg
    assert kept == previous
    r = err.value.report
    assert r.fence_uploaded and not r.mission_uploaded and not r.verified and r.error == msg


def test_too_many_items_is_refused_by_the_ack(export: MissionExport) -> None:
    port = free_udp_port()
    n = len(export.mission_items())
    assert len(export.fence_items()) <= 10 < n
    with MavlinkPeer(port, max_items=10) as peer:
        with pytest.raises(UploadError) as err:
            upload(export, url(port), **FAST)
        assert peer.count_events("nack4", 0) == 1
        assert peer.items(0) == [] and len(peer.items(1)) == len(export.fence_items())
    msg = str(err.value)
    assert msg.startswith(f"mission upload refused: {n} items, the autopilot has no space")
    assert "NO_SPACE" in msg and "(the new geofence was stored)" in msg
    assert err.value.report.fence_uploaded and not err.value.report.mission_uploaded


def test_dropped_requests_are_retried_by_mavsdk(export: MissionExport) -> None:
    port = free_udp_port()
    with MavlinkPeer(port, fault="drop_request", fault_seq=0, fault_mission_type=0) as peer:
        report = upload(export, url(port), **FAST)
        counts, dropped = peer.count_events("count", 0), peer.count_events("dropped_request", 0)
    assert report.verified
    assert counts >= 2  # the lost request for seq 0 made MAVSDK send MISSION_COUNT again
    assert dropped == 2  # one lost on upload, one on download, both recovered


def test_download_retry_recovers_a_lost_item_request(export: MissionExport) -> None:
    port = free_udp_port()
    with MavlinkPeer(port, fault="drop_request", fault_seq=5, fault_mission_type=0,
                     drop_on=("down",)) as peer:
        report = upload(export, url(port), **FAST)
        assert peer.count_events("dropped_request", 0) == 1
    assert report.verified


def test_lost_upload_request_is_a_timeout_not_a_hang(export: MissionExport) -> None:
    """For a lost request after seq 0, MAVSDK waits for the vehicle to ask again; ours never
    does, so the upload must end in a timeout that names the last item sent."""
    port = free_udp_port()
    peer = MavlinkPeer(port, fault="drop_request", fault_seq=5, fault_mission_type=0,
                       drop_on=("up",))
    with peer, pytest.raises(UploadError, match=r"failed after item 4 of \d+ .*timeout"):
        upload(export, url(port), **FAST)


def test_never_answering_autopilot_times_out(export: MissionExport) -> None:
    port = free_udp_port()
    t0 = time.monotonic()
    with MavlinkPeer(port, fault="never_answer"), pytest.raises(UploadError) as err:
        upload(export, url(port))
    elapsed = time.monotonic() - t0
    assert "geofence upload failed" in str(err.value) and "timeout" in str(err.value)
    assert "nothing was stored" in str(err.value)
    assert elapsed < 15.0
    assert any("Timeout" in w for w in err.value.report.mavsdk_warnings)


def test_silent_autopilot_times_out_within_15_s(export: MissionExport) -> None:
    port = free_udp_port()
    t0 = time.monotonic()
    with MavlinkPeer(port, fault="silent"), pytest.raises(UploadError) as err:
        upload(export, url(port))  # default connect timeout
    elapsed = time.monotonic() - t0
    assert str(err.value) == f"no autopilot heartbeat on {url(port)} within 10 s"
    assert elapsed < 15.0
    assert not err.value.report.fence_uploaded and not err.value.report.mission_uploaded


def test_upload_progress_is_reported(export: MissionExport) -> None:
    port = free_udp_port()
    seen: list[tuple[str, float]] = []
    with MavlinkPeer(port):
        assert upload(export, url(port), progress=lambda s, f: seen.append((s, f)), **FAST).verified
    stages = [s for s, _ in seen]
    assert stages[0] == "connect" and stages[-1] == "verify"
    mission = [f for s, f in seen if s == "mission"]
    n = len(export.mission_items())
    assert mission == sorted(mission) and mission[-1] == 1.0
    assert len(mission) >= n  # one step per item (plus the MISSION_COUNT)
    assert ("geofence", 1.0) in seen and seen.index(("geofence", 1.0)) < stages.index("mission")


def test_port_in_use_is_a_clear_error(export: MissionExport) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        taken = url(s.getsockname()[1])
        with pytest.raises(UploadError, match=f"^cannot open {taken}: .*BIND_ERROR"):
            upload(export, taken, **FAST)
