"""Fly exported missions in ArduPlane's own simulator (SITL) and measure what it does.

For each mission: start ArduPlane SITL (loopback TCP only, a fresh EEPROM, home at the launch
point on the mission's launch heading), export with the CLI exactly as an operator would
(``skytether export REQUEST --mavsdk tcpout://127.0.0.1:PORT --firmware ardupilot --json``),
read the mission and the fence back independently with pymavlink and check them against the
storage rules, arm, fly AUTO and record the track. Reported per waypoint: the time it was
reached after AUTO, the closest approach against its acceptance radius, the altitude error
there; for the flight: the largest distance outside the inclusion fence and inside any
exclusion circle, the climb and target loiter radii flown and whether the loiter stayed inside;
for the default mission, the largest lateral deviation of the flown track from the planned
path and the time to the last waypoint against the plan.

Not part of ``make test``: the simulator is built from ArduPilot's public source (about half an
hour here). Usage::

    python benchmarks/sitl_check.py --arduplane /work/sitl/ardupilot/build/sitl/bin/arduplane \\
        [--speedup 4] [--missions default,s3-120,s13,s21-100,s11] [--out DIR] [--json]

Missions: the default one (seed 7, 243.84 m) and maps 3 (at 120 m), 13, 21 (at 100 m) and 11
of the same generator, all with the default start, target and vehicle.

Prints a table (stderr) and, with --json, one JSON document (stdout).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planners import geo  # noqa: E402
from planners.mission_items import (  # noqa: E402
    ExportError,
    ExportSettings,
    MissionExport,
    RawItem,
    build_export,
)
from planners.scenarios import default_mission  # noqa: E402
from planners.simplify import point_segment_distance  # noqa: E402
from schemas import MissionRequest  # noqa: E402
from services.export.report import compare  # noqa: E402
from services.export.source import from_request  # noqa: E402

mav = mavutil.mavlink
MODE_AUTO = 10
MISSIONS = {
    # name: (seed, altitude above home or None for the request's 243.84 m)
    "default": (7, None),
    "s3-120": (3, 120.0),
    "s13": (13, None),
    "s21-100": (21, 100.0),
    "s11": (11, None),
}


@dataclass
class Flight:
    t: list[float] = field(default_factory=list)
    """Simulated seconds since AUTO."""
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    alt: list[float] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    """Mission item being flown (MISSION_CURRENT)."""
    reached: dict[int, float] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)


def request_for(name: str) -> MissionRequest:
    seed, altitude = MISSIONS[name]
    req = default_mission(seed, mission_id=name)
    if altitude is not None:
        req = req.model_copy(update={"altitude_m": altitude})
    return req


def start_sitl(binary: Path, defaults: Path, home: str, speedup: float, workdir: Path,
               port_base: int) -> subprocess.Popen[bytes]:
    cmd = [str(binary), "--model", "plane", "--speedup", f"{speedup:g}", "--defaults",
           str(defaults), "--base-port", str(port_base), "-I0", "--home", home, "-w"]
    log = (workdir / "sitl.log").open("wb")
    return subprocess.Popen(cmd, cwd=workdir, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def wait_port(port: int, timeout_s: float = 30.0) -> None:
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.5)
            try:
                s.connect(("127.0.0.1", port))
                return
            except OSError:
                time.sleep(0.2)
    raise RuntimeError(f"SITL did not listen on {port} within {timeout_s:g} s")


def read_back(conn: Any, mission_type: int, timeout_s: float = 10.0) -> list[RawItem]:
    """The mission protocol's download, by hand (independent of MAVSDK)."""
    conn.mav.mission_request_list_send(conn.target_system, conn.target_component, mission_type)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=timeout_s)
    if count is None:
        raise RuntimeError(f"no MISSION_COUNT for mission type {mission_type}")
    items = []
    for seq in range(count.count):
        for _ in range(5):
            conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq,
                                              mission_type)
            m = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=2.0)
            if m is not None and m.seq == seq:
                break
        else:
            raise RuntimeError(f"item {seq} of mission type {mission_type} never came")
        items.append(RawItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1,
                             m.param2, m.param3, m.param4, m.x, m.y, m.z, m.mission_type))
    conn.mav.mission_ack_send(conn.target_system, conn.target_component,
                              mav.MAV_MISSION_ACCEPTED, mission_type)
    return items


def command(conn: Any, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *p)
    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout_s)
    return -1 if ack is None else int(ack.result)


def arm_and_auto(conn: Any, limit_s: float = 120.0) -> None:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        conn.mav.set_mode_send(conn.target_system, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                               MODE_AUTO)
        if command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
            if hb is not None and hb.custom_mode == MODE_AUTO:
                return
        time.sleep(1.0)
    raise RuntimeError("could not arm in AUTO within the time limit")


def fly(conn: Any, ex: MissionExport, origin: Any, loiter_seq: int, sim_limit_s: float,
        loiter_s: float) -> Flight:
    """Record the flight until the target loiter has been flown ``loiter_s`` or the limit."""
    f = Flight()
    t0: float | None = None
    current = 0
    loiter_since: float | None = None
    wall_deadline = time.monotonic() + sim_limit_s  # at speedup ≥ 1, a safe wall bound
    while time.monotonic() < wall_deadline:
        m = conn.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED",
                                  "STATUSTEXT"], blocking=True, timeout=2.0)
        if m is None:
            continue
        kind = m.get_type()
        if kind == "STATUSTEXT":
            f.texts.append(m.text)
            continue
        if kind == "MISSION_CURRENT":
            current = int(m.seq)
            continue
        if kind == "MISSION_ITEM_REACHED":
            if t0 is not None and f.t:
                f.reached.setdefault(int(m.seq), f.t[-1])
            continue
        tb = m.time_boot_ms / 1000.0
        if t0 is None:
            t0 = tb
        t = tb - t0
        e, n, _ = geo.wgs84_to_enu(m.lat / 1e7, m.lon / 1e7, origin)
        f.t.append(t)
        f.x.append(e)
        f.y.append(n)
        f.alt.append(m.relative_alt / 1000.0)
        f.seq.append(current)
        if current == loiter_seq and loiter_since is None:
            loiter_since = t
        if loiter_since is not None and t - loiter_since >= loiter_s:
            break
        if t >= sim_limit_s:
            break
    return f


def outside_box(x: np.ndarray, y: np.ndarray, b: Any) -> np.ndarray:
    return np.maximum.reduce([b.x_min_m - x, x - b.x_max_m, b.y_min_m - y, y - b.y_max_m,
                              np.zeros_like(x)])


def analyse(name: str, req: MissionRequest, ex: MissionExport, items: list[RawItem],
            f: Flight, planned_xy: np.ndarray) -> dict[str, Any]:
    x, y, alt, t = (np.asarray(v, dtype=float) for v in (f.x, f.y, f.alt, f.t))
    seq = np.asarray(f.seq)
    b = req.map.bounds
    out = outside_box(x, y, b)
    inside_zone = np.zeros_like(x)
    worst_zone = None
    zone_clear = min((float(np.min(np.hypot(x - z.x_m, y - z.y_m)))
                      - z.radius_m - req.vehicle.safety_radius_m
                      for z in req.map.no_fly_zones), default=None)
    airborne = alt > 2.0
    fence_clear = float(np.min(np.minimum.reduce([x - b.x_min_m, b.x_max_m - x, y - b.y_min_m,
                                                  b.y_max_m - y])[airborne])) \
        if airborne.any() else None
    for z in req.map.no_fly_zones:
        r = z.radius_m + req.vehicle.safety_radius_m
        pen = r - np.hypot(x - z.x_m, y - z.y_m)
        if float(pen.max()) > float(inside_zone.max()):
            worst_zone = z.id
        inside_zone = np.maximum(inside_zone, pen)
    origin = geo.require_origin(req.map)
    judged: dict[int, tuple[str, float]] = {}
    for text in f.texts:  # ArduPlane: "Reached waypoint #N dist Dm" or "Passed waypoint ..."
        parts = text.split()
        if len(parts) >= 5 and parts[1] == "waypoint" and parts[2].startswith("#"):
            judged.setdefault(int(parts[2][1:]), (parts[0].lower(), float(parts[4].rstrip("m"))))
    waypoints = []
    for it in items:
        if it.command != 16 or it.seq == 0:
            continue
        wx, wy, _ = geo.wgs84_to_enu(it.lat_deg, it.lon_deg, origin)
        d = np.hypot(x - wx, y - wy)
        # closest approach while that item was the one being flown (or just after)
        mask = (seq == it.seq) | (seq == it.seq + 1)
        k = int(np.argmin(np.where(mask, d, np.inf))) if mask.any() else int(np.argmin(d))
        waypoints.append({
            "seq": it.seq, "acceptance_m": it.param2, "closest_m": round(float(d[k]), 1),
            "within": bool(d[k] <= it.param2 + 0.5)
            and judged.get(it.seq, ("reached", 0.0))[0] == "reached",
            "reached_s": None if it.seq not in f.reached else round(f.reached[it.seq], 1),
            "autopilot": judged.get(it.seq, ("?", math.nan))[0],
            "dist_when_done_m": judged.get(it.seq, ("?", None))[1],
            "altitude_error_m": round(float(alt[k] - ex.altitude_m), 1)})
    result: dict[str, Any] = {
        "mission": name, "altitude_m": ex.altitude_m, "items": len(items),
        "flight_s": round(float(t[-1]), 1) if len(t) else 0.0,
        "max_outside_fence_m": round(float(out.max()), 1),
        "max_inside_exclusion_m": round(float(max(0.0, inside_zone.max())), 1),
        "min_zone_clearance_m": None if zone_clear is None else round(zone_clear, 1),
        "min_fence_clearance_airborne_m": None if fence_clear is None else round(fence_clear, 1),
        "worst_zone": worst_zone if inside_zone.max() > 0 else None,
        "waypoints": waypoints,
        "all_within": all(w["within"] for w in waypoints),
        "max_altitude_error_m": max((abs(w["altitude_error_m"]) for w in waypoints),
                                    default=None),
    }
    climb_seq = next((i.seq for i in items if i.command == 31), None)
    loiter_seq = next((i.seq for i in items if i.command == 17), None)
    for label, s_, circle in (("climb", climb_seq, ex.takeoff.circle if ex.takeoff else None),
                              ("loiter", loiter_seq, ex.loiter)):
        if s_ is None or circle is None:
            continue
        sel = seq == s_
        if label == "climb":
            sel &= alt > ex.takeoff.altitude_m + 10 if ex.takeoff else sel
        r = np.hypot(x[sel] - circle.x_m, y[sel] - circle.y_m)
        if len(r) < 20:
            result[label] = {"samples": len(r)}
            continue
        tail = r[len(r) // 2:]  # settled: the second half
        result[label] = {
            "commanded_m": circle.radius_m, "model_flown_m": round(circle.flown_radius_m, 1),
            "flown_mean_m": round(float(tail.mean()), 1),
            "flown_min_m": round(float(tail.min()), 1),
            "flown_max_m": round(float(tail.max()), 1),
            "max_outside_fence_m": round(float(outside_box(x[sel], y[sel], b).max()), 1),
            "inside_fence": bool(outside_box(x[sel], y[sel], b).max() <= 0.0)}
    if ex.takeoff is not None:
        result["takeoff"] = {
            "model_climb_out_m": round(math.dist(ex.takeoff.climb.launch_xy,
                                                 ex.takeoff.climb.takeoff_xy), 1),
            "measured_climb_out_m": _climb_out(x, y, alt, ex),
            "altitude_reached_s": _first(t, alt >= ex.altitude_m - 2.0)}
    result["plan"] = _against_plan(ex, items, x, y, t, seq, planned_xy, origin, f)
    return result


def _first(t: np.ndarray, cond: np.ndarray) -> float | None:
    idx = np.flatnonzero(cond)
    return None if not len(idx) else round(float(t[idx[0]]), 1)


def _climb_out(x: np.ndarray, y: np.ndarray, alt: np.ndarray, ex: MissionExport) -> float | None:
    assert ex.takeoff is not None
    idx = np.flatnonzero(alt >= ex.takeoff.altitude_m - 1.0)
    if not len(idx):
        return None
    lx, ly = ex.takeoff.climb.launch_xy
    return round(float(math.hypot(x[idx[0]] - lx, y[idx[0]] - ly)), 1)


def _against_plan(ex: MissionExport, items: list[RawItem], x: np.ndarray, y: np.ndarray,
                  t: np.ndarray, seq: np.ndarray, planned_xy: np.ndarray, origin: Any,
                  f: Flight) -> dict[str, Any]:
    """Lateral deviation from the planned dense path and from the exported legs (from the join
    point of the climb circle to the last waypoint before the loiter), while the autopilot flies
    towards the second to the last waypoint, and the time between the first and the last."""
    wp_items = [i for i in items if i.command == 16 and i.seq > 0]
    if len(wp_items) < 2:
        return {}
    first, last = wp_items[0].seq, wp_items[-1].seq
    sel = (seq > first) & (seq <= last)
    if not sel.any():
        return {}
    dev = np.full(int(sel.sum()), np.inf)
    pts = np.column_stack([x[sel], y[sel]])
    for a, b in itertools.pairwise(planned_xy):
        dev = np.minimum(dev, point_segment_distance(pts, a, b))
    fx, fy, _ = geo.wgs84_to_enu(wp_items[0].lat_deg, wp_items[0].lon_deg, origin)
    lx, ly, _ = geo.wgs84_to_enu(wp_items[-1].lat_deg, wp_items[-1].lon_deg, origin)
    d0 = np.hypot(planned_xy[:, 0] - fx, planned_xy[:, 1] - fy)
    d1 = np.hypot(planned_xy[:, 0] - lx, planned_xy[:, 1] - ly)
    i0, i1 = int(np.argmin(d0)), int(np.argmin(d1))
    seg = planned_xy[min(i0, i1):max(i0, i1) + 1]
    plan_len = float(np.sum(np.hypot(*np.diff(seg, axis=0).T))) if len(seg) > 1 else 0.0
    plan_s = plan_len / ex.cruise_speed_m_s
    t_first = f.reached.get(first)
    t_last = f.reached.get(last)
    flown_s = None if t_first is None or t_last is None else t_last - t_first
    legs = np.array(([ex.takeoff.climb.join_xy] if ex.takeoff is not None else [])
                    + [geo.wgs84_to_enu(i.lat_deg, i.lon_deg, origin)[:2] for i in wp_items])
    off_legs = np.full(len(pts), np.inf)
    for a, b in itertools.pairwise(legs):
        off_legs = np.minimum(off_legs, point_segment_distance(pts, a, b))
    return {"max_lateral_deviation_m": round(float(dev.max()), 1),
            "max_off_legs_m": round(float(off_legs.max()), 1),
            "mean_lateral_deviation_m": round(float(dev.mean()), 1),
            "planned_s_first_to_last_waypoint": round(plan_s, 1),
            "flown_s_first_to_last_waypoint": None if flown_s is None else round(flown_s, 1)}


def run_mission(name: str, args: argparse.Namespace, out: Path, port_base: int) -> dict[str, Any]:
    req = request_for(name)
    origin = geo.require_origin(req.map)
    workdir = out / name
    workdir.mkdir(parents=True, exist_ok=True)
    req_file = workdir / "request.json"
    req_file.write_text(req.model_dump_json(indent=2), encoding="utf-8")
    settings = ExportSettings(firmware="ardupilot")
    # the same deterministic offline flight the CLI flies (with the tracking margin)
    source = from_request(req, tracking_margin_m=settings.tracking_margin()
                          + settings.tolerance_m)
    planned = np.asarray(source.trajectory, dtype=float)
    try:
        ex: MissionExport | None = build_export(req, source.trajectory, settings)
    except ExportError:
        ex = None  # refused (no room for the climb circle): the CLI must refuse it too
    lat, lon, _ = geo.enu_to_wgs84(req.start.x_m, req.start.y_m, origin)
    compass = (90.0 - req.start.heading_deg) % 360.0
    home = f"{lat:.7f},{lon:.7f},{origin.alt_m:g},{compass:g}"
    sitl = start_sitl(args.arduplane, args.defaults, home, args.speedup, workdir, port_base)
    try:
        wait_port(port_base)
        # the monitor link on SERIAL1 first: SITL boots once SERIAL0 is connected
        t0 = time.monotonic()
        cli = subprocess.run(
            [sys.executable, "-m", "services.cli.main", "export", str(req_file), "--mavsdk",
             f"tcpout://127.0.0.1:{port_base}", "--firmware", "ardupilot", "--json",
             "--connect-timeout", "60", "--qgc", str(workdir / "mission.plan"), "--plot",
             str(workdir / "mission.png")],
            cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
        export_s = time.monotonic() - t0
        (workdir / "export.json").write_text(cli.stdout, encoding="utf-8")
        (workdir / "export.err").write_text(cli.stderr, encoding="utf-8")
        summary = json.loads(cli.stdout) if cli.stdout.strip() else {}
        result: dict[str, Any] = {"mission": name, "export_exit": cli.returncode,
                                  "export_s": round(export_s, 1),
                                  "verified": bool(summary.get("mavsdk", {}).get("verified")),
                                  "export_error": summary.get("mavsdk", {}).get("error")}
        if cli.returncode != 0 or ex is None:
            result["stderr"] = cli.stderr.strip().splitlines()[-1:]
            result["refused_as_expected"] = ex is None and cli.returncode == 1
            return result
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port_base + 2}",
                                          source_system=254, dialect="ardupilotmega")
        conn.wait_heartbeat(timeout=30)
        conn.mav.request_data_stream_send(conn.target_system, conn.target_component,
                                          mav.MAV_DATA_STREAM_ALL, 10, 1)
        mission = read_back(conn, 0)
        fence = read_back(conn, 1)
        ours = ex.mission_items(home_item=True)
        mism = compare(ours, mission, firmware="ardupilot", skip_home=True)
        mism += compare(ex.fence_items(), fence, firmware="ardupilot", kind="geofence")
        result["independent_readback_differences"] = len(mism)
        result["same_items_as_cli"] = summary.get("mavsdk", {}).get("mission_items") == len(ours)
        loiter_seq = next((i.seq for i in ours if i.command == 17), -1)
        arm_and_auto(conn)
        flight = fly(conn, ex, origin, loiter_seq, args.sim_limit, args.loiter_s)
        conn.close()
        np.savez_compressed(workdir / "track.npz", t=flight.t, x=flight.x, y=flight.y,
                            alt=flight.alt, seq=flight.seq)
        result.update(analyse(name, req, ex, ours, flight, planned))
        from services.export.plot import plot_export

        plot_export(req, source.trajectory, ex, workdir / "flown.png", track=(flight.x, flight.y),
                    title=f"{name}: ArduPlane SITL flight of the export")
        result["statustext"] = flight.texts[-6:]
        return result
    finally:
        stop(sitl)


def table(results: list[dict[str, Any]]) -> str:
    rows = ["mission   exit verified  wps within  max|dAlt|  out-of-fence  in-zone  "
            "zone-clear  loiter(flown/model)  loiter-in  climb(flown/model)"]
    for r in results:
        lo, cl = r.get("loiter", {}), r.get("climb", {})
        rows.append(
            f"{r['mission']:<9} {r['export_exit']:>4} {r['verified']!s:>8} "
            f"{len(r.get('waypoints', [])):>4} {r.get('all_within')!s:>6} "
            f"{r.get('max_altitude_error_m')!s:>9}  {r.get('max_outside_fence_m')!s:>12} "
            f"{r.get('max_inside_exclusion_m')!s:>8}  {r.get('min_zone_clearance_m')!s:>10}  "
            f"{lo.get('flown_mean_m')!s:>8}/{lo.get('model_flown_m')!s:<10} "
            f"{lo.get('inside_fence')!s:>9}  {cl.get('flown_mean_m')!s:>8}/"
            f"{cl.get('model_flown_m')!s}")
    return "\n".join(rows)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arduplane", type=Path, required=True, help="the SITL arduplane binary")
    p.add_argument("--defaults", type=Path, default=None,
                   help="parameter file (default: Tools/autotest/models/plane.parm of the tree)")
    p.add_argument("--speedup", type=float, default=4.0)
    p.add_argument("--missions", default=",".join(MISSIONS))
    p.add_argument("--sim-limit", type=float, default=600.0,
                   help="simulated seconds per flight at most")
    p.add_argument("--loiter-s", type=float, default=90.0,
                   help="simulated seconds of target loiter to record")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--port-base", type=int, default=5760)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    binary = args.arduplane.resolve()
    if not binary.is_file():
        p.error(f"--arduplane: {binary} is not a file")
    args.arduplane = binary
    if args.defaults is None:
        args.defaults = binary.parents[3] / "Tools" / "autotest" / "models" / "plane.parm"
    out = args.out or Path(tempfile.mkdtemp(prefix="sitl_check_"))
    names = args.missions.split(",")
    for name in names:
        if name not in MISSIONS:
            p.error(f"--missions: unknown {name!r} (known: {', '.join(MISSIONS)})")
    results = []
    for name in names:
        print(f"{name}: flying ...", file=sys.stderr)
        r = run_mission(name, args, out, args.port_base)
        results.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "waypoints"}, default=str),
              file=sys.stderr)
    doc = {"arduplane": str(binary), "speedup": args.speedup, "out": str(out),
           "results": results}
    (out / "sitl_check.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    print(table(results), file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
