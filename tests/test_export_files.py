"""QGroundControl .plan and QGC WPL 110 files, checked by MAVSDK's own importers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mavlink_peer import MavlinkPeer
from test_export_support import (
    MavsdkThread,
    assert_same_items,
    default_zones,
    free_udp_port,
    request,
    run_with_mission_raw,
    s_curve,
)

from planners.mission_items import ExportError, ExportSettings, MissionExport, build_export
from schemas import NoFlyZone
from services.export.qgc import plan_document, write_plan
from services.export.wpl import parse_wpl, wpl_text, write_wpl


@pytest.fixture(scope="module")
def export() -> MissionExport:
    path = s_curve()
    return build_export(request(default_zones(path)), [tuple(p) for p in path])


def test_plan_document_has_the_fields_qgc_reads(export: MissionExport) -> None:
    doc = plan_document(export, "px4")
    assert (doc["fileType"], doc["version"]) == ("Plan", 1)
    m = doc["mission"]
    assert m["version"] == 2 and m["firmwareType"] == 12 and m["vehicleType"] == 1
    assert m["cruiseSpeed"] == pytest.approx(23.15)
    # ground start: home is the launch point (the start pose), at the map origin's altitude
    assert m["plannedHomePosition"] == [export.home[0], export.home[1], 800.0]
    assert export.takeoff is not None
    assert export.home[:2] == (export.takeoff.launch_lat_deg, export.takeoff.launch_lon_deg)
    cmds = [i["command"] for i in m["items"]]
    assert cmds[:3] == [22, 178, 31]  # NAV_TAKEOFF, DO_CHANGE_SPEED, NAV_LOITER_TO_ALT
    wps = [i for i in m["items"] if i["command"] == 16]
    exit_wp = int(export.loiter is not None and export.loiter.exit_xy is not None)
    assert len(wps) == export.last_waypoint - export.first_waypoint + 1 + exit_wp
    assert all(i["type"] == "SimpleItem" and i["frame"] == 3 for i in wps)
    assert all(i["params"][6] == pytest.approx(243.84) for i in wps)
    assert [i["doJumpId"] for i in m["items"]] == list(range(1, len(m["items"]) + 1))
    fence = doc["geoFence"]
    assert fence["version"] == 2 and len(fence["circles"]) == 3
    assert all(c["inclusion"] is False for c in fence["circles"])
    assert fence["circles"][0]["circle"]["radius"] == pytest.approx(25.0)
    assert doc["rallyPoints"] == {"version": 2, "points": []}
    assert plan_document(export, "ardupilot")["mission"]["firmwareType"] == 3
    json.dumps(doc, allow_nan=False)  # strict JSON: no NaN anywhere


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_imports_the_plan_with_the_same_items(export: MissionExport, tmp_path: Path,
                                                     autopilot: str) -> None:
    path = write_plan(export, tmp_path / "m.plan", "px4" if autopilot == "px4" else "ardupilot")
    port = free_udp_port()

    async def body(plugin: Any) -> Any:
        return await plugin.import_qgroundcontrol_mission(str(path))

    with MavlinkPeer(port, autopilot=autopilot):  # type: ignore[arg-type]
        data = run_with_mission_raw(port, body)
    if autopilot == "px4":
        assert_same_items(export.mission_items(home_item=False), data.mission_items)
    else:
        # With an ArduPilot, MAVSDK puts plannedHomePosition at seq 0 (frame 5 = GLOBAL_INT).
        ours = export.mission_items(home_item=True)
        home = data.mission_items[0]
        assert (home.x, home.y, home.command) == (ours[0].x, ours[0].y, 16)
        assert home.z == pytest.approx(800.0)
        assert_same_items(ours[1:], data.mission_items[1:])
    assert_same_items(export.fence_items(), data.geofence_items)
    assert len(data.rally_items) == 0


def test_wpl_text_round_trips(export: MissionExport) -> None:
    text = wpl_text(export)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    assert all(len(ln.split("\t")) == 12 for ln in lines[1:])
    home = lines[1].split("\t")
    assert home[:4] == ["0", "0", "0", "16"] and float(home[10]) == 800.0
    assert_same_items(export.mission_items(home_item=True), parse_wpl(text))
    with pytest.raises(ValueError, match="line 1"):
        parse_wpl("not a mission\n")
    with pytest.raises(ValueError, match="line 2: expected 12"):
        parse_wpl("QGC WPL 110\n0\t1\t0\n")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_imports_the_wpl_with_the_same_items(export: MissionExport, tmp_path: Path,
                                                    autopilot: str) -> None:
    path = write_wpl(export, tmp_path / "m.waypoints")
    port = free_udp_port()

    async def body(plugin: Any) -> Any:
        return await plugin.import_mission_planner_mission(str(path))

    with MavlinkPeer(port, autopilot=autopilot):  # type: ignore[arg-type]
        data = run_with_mission_raw(port, body)
    ours = export.mission_items(home_item=True)
    got = list(data.mission_items)
    if autopilot == "ardupilot":
        # MAVSDK 4.1 prepends line 0 as home (frame 5, current 1) and keeps line 0 as well.
        assert (got[0].x, got[0].y, got[0].frame) == (ours[0].x, ours[0].y, 5)
        got = got[1:]
        assert [i.seq for i in got] == [i.seq + 1 for i in ours]
        assert_same_items(ours, got, ignore=("current", "seq"))
    else:
        assert_same_items(ours, got, ignore=("current",))
    assert np.count_nonzero([i.current for i in got]) <= 1


@pytest.fixture(scope="module")
def px4_importer() -> Any:
    port = free_udp_port()
    peer = MavlinkPeer(port, autopilot="px4").start()
    link = MavsdkThread(port)
    yield link
    link.close()
    peer.stop()


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(amplitude=st.floats(-200, 200), n_zones=st.integers(0, 12), seed=st.integers(0, 2**16),
       altitude=st.floats(20, 400), tolerance=st.floats(0.5, 30), loiter=st.booleans(),
       start=st.sampled_from(["ground", "airborne"]), end=st.sampled_from(["loiter", "rtl"]))
def test_every_plan_imports_with_the_same_items(px4_importer: Any, tmp_path_factory: Any,
                                               amplitude: float, n_zones: int, seed: int,
                                               altitude: float, tolerance: float,
                                               loiter: bool, start: Any, end: Any) -> None:
    path = s_curve(amplitude_m=amplitude, step_m=5.0)
    rng = np.random.default_rng(seed)
    zones = []
    for k in range(n_zones):  # random zones the dense path clears
        c = rng.uniform((-100, -800), (1100, 400))
        r = float(rng.uniform(5, 40))
        if float(np.min(np.hypot(*(path - c).T))) > r + 10 and \
                np.hypot(*(c - path[0])) > r + 10 and np.hypot(*(c - path[-1])) > r + 10:
            zones.append(NoFlyZone(id=f"z{k}", x_m=float(c[0]), y_m=float(c[1]), radius_m=r))
    try:
        ex = build_export(request(zones, altitude_m=altitude), [tuple(p) for p in path],
                          ExportSettings(tolerance_m=tolerance, loiter=loiter, ceiling_m=500.0,
                                         start=start, end=end,
                                         takeoff_altitude_m=min(30.0, altitude)))
    except ExportError as exc:  # no room for the climb circle: refused, with the reason
        assert start == "ground" and exc.field == "start" and "--start airborne" in str(exc)
        return
    file = write_plan(ex, tmp_path_factory.mktemp("plans") / "m.plan")

    async def body(plugin: Any) -> Any:
        return await plugin.import_qgroundcontrol_mission(str(file))

    data = px4_importer.call(body)
    assert_same_items(ex.mission_items(home_item=False), data.mission_items)
    assert_same_items(ex.fence_items(), data.geofence_items)
