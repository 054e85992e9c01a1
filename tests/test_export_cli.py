"""``skytether export``: files, MAVSDK upload, and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mavlink_peer import MavlinkPeer
from test_export_support import (
    default_zones,
    free_udp_port,
    plan,
    record,
    request,
    s_curve,
)

from services.cli.main import main
from services.export.wpl import parse_wpl

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def path() -> np.ndarray:
    return s_curve()


def write(tmp: Path, name: str, text: str) -> str:
    p = tmp / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def one_error_line(err: str) -> str:
    """The one error line; any other line is a ``warning:`` about the mission."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if not ln.startswith("warning: ")]
    assert len(errors) == 1, lines
    assert errors[0].startswith("error: ")
    return errors[0]


def test_record_to_files_with_json(tmp_path: Path, path: np.ndarray,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    src = write(tmp_path, "rec.json", record(request(default_zones(path)), path).model_dump_json())
    qgc, wpl, png = tmp_path / "m.plan", tmp_path / "m.waypoints", tmp_path / "m.png"
    code = main(["export", src, "--qgc", str(qgc), "--wpl", str(wpl), "--plot", str(png),
                 "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    summary = json.loads(out)
    assert summary["source"] == "mission record" and summary["trajectory_points"] == len(path)
    assert 3 <= summary["waypoints"] < 40 and summary["max_deviation_m"] <= 5.0
    assert summary["min_clearance_m"] >= 0.0 and summary["geofence_circles"] == 3
    assert "warning: mission altitude 243.84 m above home exceeds the ceiling 120 m" in err
    doc = json.loads(qgc.read_text())
    wps = [i for i in doc["mission"]["items"] if i["command"] == 16]
    assert len(wps) == summary["mission_waypoints"]
    assert summary["mission_waypoints"] <= summary["waypoints"]
    assert summary["start"] == "ground" and summary["takeoff"]["join_waypoint"] >= 1
    assert any(n.startswith("takeoff on heading 45°") for n in summary["notes"])
    items = parse_wpl(wpl.read_text())
    assert sum(i.command == 16 for i in items) == summary["mission_waypoints"] + 1  # + home
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert summary["plot"] == str(png)


def test_plan_with_request_human_output(tmp_path: Path, path: np.ndarray,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    req = request(default_zones(path), altitude_m=100.0)
    src = write(tmp_path, "p.json", json.dumps({"request": req.model_dump(mode="json"),
                                                "plan": plan(path).model_dump(mode="json")}))
    assert main(["export", src, "--strict", "--tolerance", "2"]) == 0
    out, err = capsys.readouterr()
    # the zones hug the bends (1 m clearance): less than ArduPlane's or PX4's tracking margin
    assert all(ln.startswith("warning: ") and ("loiter" in ln or "tracking" not in ln)
               for ln in err.splitlines())
    assert "less than the 15 m the autopilot's track may stray from its legs" in err
    assert "waypoints from 1200 trajectory points (plan)" in out
    assert "(tolerance 2 m)" in out
    assert "ground start: takeoff to 30 m at 15° pitch" in out
    assert "loiter 95 m clockwise (104.5 m flown), loiter at the end" in out


def test_strict_refuses_the_papers_altitude(tmp_path: Path, path: np.ndarray,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    src = write(tmp_path, "rec.json", record(request(), path).model_dump_json())
    assert main(["export", src, "--strict"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert "altitude_m: mission altitude 243.84 m above home exceeds the ceiling 120 m" in line
    assert "--strict" in line
    assert main(["export", src, "--strict", "--ceiling", "250"]) == 0
    assert main(["export", src, "--strict", "--altitude", "120"]) == 0


@pytest.mark.parametrize(("doc", "expect"), [
    ("no_plan", "last_plan: mission 'm1' has no plan yet: no waypoints to export"),
    ("one_point", "plan.horizon: no waypoints: the trajectory has 1 point(s)"),
    ("no_origin", "map.origin: the map has no geodetic origin"),
    ("plan_alone", "request: a plan alone has no map or origin"),
    ("other_mission", "plan.mission_id: 'm2' is not the request's mission 'm1'"),
    ("bad_field", "request.altitude_m: Input should be greater than 0"),
    ("not_json", "not JSON"),
    ("list", "(root): expected a JSON object"),
])
def test_bad_input_is_one_line(tmp_path: Path, path: np.ndarray, doc: str, expect: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    req = request()
    texts = {
        "no_plan": record(req, None).model_dump_json(),
        "one_point": record(req, path[:1]).model_dump_json(),
        "no_origin": record(request(origin=None), path).model_dump_json(),
        "plan_alone": plan(path).model_dump_json(),
        "other_mission": json.dumps({"request": req.model_dump(mode="json"),
                                     "plan": plan(path, "m2").model_dump(mode="json")}),
        "bad_field": json.dumps({"request": dict(req.model_dump(mode="json"), altitude_m=-1),
                                 "plan": plan(path).model_dump(mode="json")}),
        "not_json": "{ nope",
        "list": "[]",
    }
    src = write(tmp_path, f"{doc}.json", texts[doc])
    assert main(["export", src, "--qgc", str(tmp_path / "x.plan")]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert expect in line, line
    assert not (tmp_path / "x.plan").exists()  # nothing half-written


def test_bad_options(tmp_path: Path, path: np.ndarray, capsys: pytest.CaptureFixture[str]) -> None:
    src = write(tmp_path, "rec.json", record(request(), path).model_dump_json())
    for argv, expect in [
        (["--tolerance", "-1"], "--tolerance: must be ≥ 0 m"),
        (["--qgc", str(tmp_path / "nodir" / "x.plan")], "--qgc: directory"),
        (["--mavsdk", "udp://14540"], "--mavsdk: 'udp://14540' is not udp://[host]:port"),
    ]:
        assert main(["export", src, *argv]) == 1
        assert expect in one_error_line(capsys.readouterr().err)
    assert main(["export", str(tmp_path / "missing.json")]) == 1
    assert "no such file" in one_error_line(capsys.readouterr().err)


def test_mavsdk_upload_from_the_cli(tmp_path: Path, path: np.ndarray,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    src = write(tmp_path, "rec.json", record(request(default_zones(path), altitude_m=100.0),
                                             path).model_dump_json())
    port = free_udp_port()
    with MavlinkPeer(port, autopilot="ardupilot") as peer:
        code = main(["export", src, "--mavsdk", f"udp://:{port}", "--json"])
        stored = peer.items(0)
    out, err = capsys.readouterr()
    assert code == 0, err
    report = json.loads(out)["mavsdk"]
    assert report["verified"] and report["autopilot"] == "ardupilot"
    assert report["mission_items"] == len(stored)


def test_refused_upload_is_one_line_from_a_real_process(tmp_path: Path, path: np.ndarray) -> None:
    """MAVSDK's own log must not reach the terminal: the process prints exactly one line."""
    src = write(tmp_path, "rec.json", record(request(default_zones(path), altitude_m=100.0),
                                             path).model_dump_json())
    port = free_udp_port()
    with MavlinkPeer(port, max_items=10):
        proc = subprocess.run(
            [sys.executable, "-m", "services.cli.main", "export", src, "--mavsdk",
             f"udpin://127.0.0.1:{port}", "--connect-timeout", "5"],
            capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 1
    line = one_error_line(proc.stderr)
    assert line.startswith("error: --mavsdk: mission upload refused: ")
    assert "no space" in line and "keeps its previous mission" in line
    assert proc.stdout == ""


def test_bare_request_is_planned_offline(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    from schemas import Point2, StartPose

    req = request(altitude_m=100.0).model_copy(update={
        "start": StartPose(x_m=0.0, y_m=0.0, heading_deg=0.0),
        "target": Point2(x_m=400.0, y_m=150.0)})
    src = write(tmp_path, "req.json", req.model_dump_json())
    assert main(["export", src, "--json"]) == 0
    out, _ = capsys.readouterr()
    summary = json.loads(out)
    assert summary["source"] == "offline plan"
    assert summary["trajectory_points"] > 100 and summary["waypoints"] >= 2
    assert summary["max_deviation_m"] <= 5.0 and summary["loiter_radius_m"] == 95.0
