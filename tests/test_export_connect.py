"""Connection errors come fast and say what is wrong, before any planning; ``--json`` always
prints the whole report."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from mavlink_peer import MavlinkPeer
from test_export_support import (
    default_zones,
    free_tcp_port,
    free_udp_port,
    record,
    request,
    s_curve,
)

from services.cli.main import main
from services.export.mavsdk_upload import UploadError, probe

pytestmark = pytest.mark.timeout(60)


def test_refused_tcp_connection_is_named_at_once() -> None:
    port = free_tcp_port()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(UploadError) as err:
        probe(f"tcpout://127.0.0.1:{port}", connect_timeout_s=10.0)
    assert str(err.value) == (f"cannot connect to tcpout://127.0.0.1:{port}: connection refused "
                              "(nothing listens there: is the autopilot running?)")
    assert time.monotonic() - t0 < 5.0  # not the whole 10 s heartbeat timeout


def test_a_ground_station_is_not_an_autopilot() -> None:
    port = free_udp_port()
    with MavlinkPeer(port, ground_station=True, system_id=7), pytest.raises(UploadError) as err:
        probe(f"udpin://127.0.0.1:{port}", connect_timeout_s=1.5)
    assert str(err.value) == (f"no autopilot heartbeat on udpin://127.0.0.1:{port} within 1.5 s; "
                              "heard only system 7 (no autopilot)")


def test_wrong_system_id_is_named() -> None:
    port = free_udp_port()
    with MavlinkPeer(port, system_id=2), pytest.raises(UploadError) as err:
        probe(f"udpin://127.0.0.1:{port}", connect_timeout_s=1.5, system_id=1)
    assert str(err.value) == (f"the autopilot on udpin://127.0.0.1:{port} is system 2, not 1 "
                              "(wrong system)")
    with MavlinkPeer(port, system_id=2, autopilot="ardupilot"):
        found = probe(f"udpin://127.0.0.1:{port}", connect_timeout_s=3.0, system_id=2)
    assert found.autopilot == "ardupilot" and found.error is None


def test_connection_is_checked_before_offline_planning(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A bare request would be flown offline first; a refused URL must fail before that: the
    JSON is the connection report alone (no trajectory was planned)."""
    from planners.scenarios import default_mission

    src = tmp_path / "req.json"
    src.write_text(default_mission().model_dump_json(), encoding="utf-8")
    port = free_tcp_port()
    assert main(["export", str(src), "--mavsdk", f"tcpout://127.0.0.1:{port}", "--json"]) == 1
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert "trajectory_points" not in report and report["url"].endswith(str(port))
    assert report["error"].startswith("cannot connect to") and "connection refused" in err


def test_json_prints_the_whole_summary_when_the_readback_differs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path: np.ndarray = s_curve()
    src = tmp_path / "rec.json"
    src.write_text(record(request(default_zones(path)), path).model_dump_json(), encoding="utf-8")
    port = free_udp_port()
    with MavlinkPeer(port, autopilot="ardupilot", fault="alter_item", fault_seq=4,
                     fault_mission_type=0, alter={"x": 3}):
        code = main(["export", str(src), "--mavsdk", f"udpin://127.0.0.1:{port}", "--json"])
    out, err = capsys.readouterr()
    assert code == 1
    summary = json.loads(out)
    assert summary["waypoints"] >= 3 and summary["takeoff"] is not None  # the export summary
    assert any("exceeds the ceiling 120 m" in w for w in summary["warnings"])  # its warnings
    r = summary["mavsdk"]
    assert r["mission_uploaded"] and not r["verified"]
    assert r["error"].startswith("read-back differs: mission seq 4 lat_deg")
    assert r["mismatches"][0]["expected"] == r["mismatches"][0]["uploaded"]
    assert "warning: mission altitude 243.84 m" in err and "error: --mavsdk: read-back" in err


def test_json_prints_the_whole_summary_when_the_upload_fails(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path: np.ndarray = s_curve()
    src = tmp_path / "rec.json"
    src.write_text(record(request(default_zones(path), altitude_m=100.0), path).model_dump_json(),
                   encoding="utf-8")
    port = free_udp_port()
    with MavlinkPeer(port, max_items=5):
        code = main(["export", str(src), "--mavsdk", f"udpin://127.0.0.1:{port}", "--json"])
    out, _ = capsys.readouterr()
    assert code == 1
    summary = json.loads(out)
    assert summary["mission_id"] == "m1" and summary["mavsdk"]["fence_uploaded"] is False
    assert "no space" in summary["mavsdk"]["error"]
