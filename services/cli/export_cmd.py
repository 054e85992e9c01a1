"""``skytether export``: a plan as QGroundControl .plan, QGC WPL 110, or uploaded with MAVSDK."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from planners.mission_items import DEFAULT_CEILING_M, ExportError, ExportSettings
from planners.simplify import DEFAULT_TOLERANCE_M
from services.cli.common import CliError, handles_errors, print_json, read_json
from services.export.mavsdk_upload import DEFAULT_CONNECT_TIMEOUT_S, UploadError, probe
from services.export.report import ExportSummary
from services.export.service import export_source
from services.export.source import load_source
from services.export.storage import Firmware


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export",
        help="export a mission's plan to QGroundControl, Mission Planner or an autopilot",
        description="Reduce a plan's trajectory to waypoints (worst deviation ≤ --tolerance, "
                    "legs clear of the inflated no-fly zones) and write a QGroundControl .plan, "
                    "a QGC WPL 110 file, and/or upload mission and geofence with MAVSDK and "
                    "verify them by reading them back.",
    )
    p.add_argument("source", metavar="MISSION_OR_PLAN.json",
                   help='a MissionRecord, {"request": ..., "plan": ...}, or a MissionRequest '
                        "(planned offline)")
    p.add_argument("--qgc", metavar="FILE", help="write a QGroundControl .plan file")
    p.add_argument("--wpl", metavar="FILE", help="write a QGC WPL 110 (Mission Planner) file")
    p.add_argument("--plot", metavar="FILE.png",
                   help="write a PNG of the trajectory, waypoints, geofence and loiter")
    p.add_argument("--mavsdk", metavar="URL",
                   help="upload with MAVSDK, e.g. udp://:14540 (listen) or udpout://host:port")
    p.add_argument("--strict", action="store_true",
                   help="refuse, instead of warning, an altitude above --ceiling or a leg "
                        "inside an inflated no-fly zone")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE_M, metavar="M",
                   help="worst deviation of the waypoints from the trajectory (default 5 m)")
    p.add_argument("--ceiling", type=float, default=DEFAULT_CEILING_M, metavar="M",
                   help="altitude ceiling above ground (default 120 m)")
    p.add_argument("--altitude", type=float, default=None, metavar="M",
                   help="altitude above home instead of the request's altitude_m")
    p.add_argument("--no-loiter", action="store_true", help="no loiter item at the target")
    p.add_argument("--firmware", choices=("px4", "ardupilot"), default=None,
                   help="conventions of the files and whose navigation the circles are sized "
                        "for (default: the autopilot's with --mavsdk, else px4)")
    p.add_argument("--connect-timeout", type=float, default=DEFAULT_CONNECT_TIMEOUT_S,
                   metavar="S", help="wait this long for the autopilot's heartbeat (default 10)")
    p.add_argument("--system-id", type=int, default=None, metavar="N",
                   help="upload only to the autopilot with this MAVLink system id")
    p.add_argument("--start", choices=("ground", "airborne"), default="ground",
                   help="ground (default): NAV_TAKEOFF and a climb circle before the planned "
                        "path; airborne: start at the first planned waypoint")
    p.add_argument("--takeoff-altitude", type=float, default=30.0, metavar="M",
                   help="NAV_TAKEOFF altitude above home (default 30 m)")
    p.add_argument("--takeoff-pitch", type=float, default=15.0, metavar="DEG",
                   help="NAV_TAKEOFF minimum pitch (default 15°)")
    p.add_argument("--tracking-margin", type=float, default=None, metavar="M",
                   help="clearance the legs keep from the inflated zones for the autopilot's "
                        "tracking error (default: the firmware's, 15 m)")
    p.add_argument("--end", choices=("loiter", "rtl"), default="loiter",
                   help="loiter (default): loiter at the target until told otherwise; rtl: two "
                        "turns there, then return to launch")
    p.add_argument("--json", action="store_true", help="print the export summary as JSON")
    p.set_defaults(func=run)


class _Bar:
    """Upload progress on stderr (tqdm), one bar per stage."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bars: dict[str, Any] = {}

    def __call__(self, stage: str, fraction: float) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=100, desc=stage, unit="%", file=sys.stderr,
                                          leave=True, bar_format="{desc:>9} {bar} {n:.0f}%")
        bar.update(round(100 * fraction) - bar.n)
        if fraction >= 1.0:
            bar.close()

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


class _PlanningBar:
    """Progress of the offline planner on a bare request: distance left to the target."""

    def __init__(self) -> None:
        self.bar: Any = None

    def __call__(self, t_s: float, remaining_m: float) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=round(remaining_m), desc="planning", unit="m",
                            file=sys.stderr, disable=not sys.stderr.isatty())
        self.bar.update(max(0, round(self.bar.total - remaining_m) - self.bar.n))
        self.bar.set_postfix_str(f"t={t_s:.1f} s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _warn(summary: ExportSummary) -> None:
    for w in summary.warnings:
        print(f"warning: {w}", file=sys.stderr)


def _check(args: argparse.Namespace) -> None:
    if not args.tolerance >= 0:
        raise CliError(f"--tolerance: must be ≥ 0 m, got {args.tolerance:g}")
    if not args.ceiling > 0:
        raise CliError(f"--ceiling: must be > 0 m, got {args.ceiling:g}")
    if args.altitude is not None and not args.altitude > 0:
        raise CliError(f"--altitude: must be > 0 m, got {args.altitude:g}")
    if not args.connect_timeout > 0:
        raise CliError(f"--connect-timeout: must be > 0 s, got {args.connect_timeout:g}")
    if args.tracking_margin is not None and not args.tracking_margin >= 0:
        raise CliError(f"--tracking-margin: must be ≥ 0 m, got {args.tracking_margin:g}")
    if not args.takeoff_altitude > 0:
        raise CliError(f"--takeoff-altitude: must be > 0 m, got {args.takeoff_altitude:g}")
    if not 0 <= args.takeoff_pitch <= 45:
        raise CliError(f"--takeoff-pitch: must be 0–45°, got {args.takeoff_pitch:g}")
    if args.system_id is not None and not 1 <= args.system_id <= 255:
        raise CliError(f"--system-id: must be 1–255, got {args.system_id}")
    for opt in ("qgc", "wpl", "plot"):
        path = getattr(args, opt)
        if path is not None and not Path(path).parent.resolve().is_dir():
            raise CliError(f"--{opt}: directory {Path(path).parent} does not exist")


@handles_errors
def run(args: argparse.Namespace) -> int:
    _check(args)
    firmware: Firmware | None = args.firmware
    if args.mavsdk is not None:
        # Before any planning: a wrong URL, a refused connection or a silent autopilot fail now.
        try:
            probed = probe(args.mavsdk, connect_timeout_s=args.connect_timeout,
                           system_id=args.system_id)
        except UploadError as exc:
            if args.json:
                print_json(exc.report)
            raise CliError(f"--mavsdk: {exc}") from None
        found: Firmware | None = ("ardupilot" if probed.autopilot == "ardupilot" else
                                  "px4" if probed.autopilot == "px4" else None)
        if found is not None:
            if firmware is not None and firmware != found:
                print(f"warning: --firmware {firmware}, but the autopilot is {found}: using "
                      f"{found}'s conventions", file=sys.stderr)
            firmware = found
    if firmware is None:
        firmware = "px4"
    settings = ExportSettings(tolerance_m=args.tolerance, ceiling_m=args.ceiling,
                              strict=args.strict, loiter=not args.no_loiter,
                              altitude_m=args.altitude, start=args.start,
                              takeoff_altitude_m=args.takeoff_altitude,
                              takeoff_pitch_deg=args.takeoff_pitch, end=args.end,
                              firmware=firmware, tracking_margin_m=args.tracking_margin)
    bar = _Bar(enabled=args.mavsdk is not None and sys.stderr.isatty())
    planning = _PlanningBar()
    try:
        try:
            # a bare request is planned keeping the tracking margin plus the tolerance (the
            # legs' own deviation) from the inflated zones
            source = load_source(read_json(args.source), planning,
                                 tracking_margin_m=settings.tracking_margin()
                                 + settings.tolerance_m)
        finally:
            planning.close()
        summary = export_source(source, settings, qgc=args.qgc, wpl=args.wpl, plot=args.plot,
                                mavsdk_url=args.mavsdk, firmware=firmware,
                                connect_timeout_s=args.connect_timeout, progress=bar,
                                system_id=args.system_id)
    except ExportError as exc:
        raise CliError(f"{args.source}: {exc}") from None
    except UploadError as exc:
        bar.close()
        if exc.summary is not None:
            _warn(exc.summary)
        if args.json:
            print_json(exc.summary if exc.summary is not None else exc.report)
        raise CliError(f"--mavsdk: {exc}") from None
    bar.close()
    _warn(summary)
    if summary.mavsdk is not None and not summary.mavsdk.verified:
        if args.json:
            print_json(summary)
        raise CliError(f"--mavsdk: {summary.mavsdk.error}")
    if args.json:
        print_json(summary)
    else:
        s = summary
        clear = "n/a" if s.min_clearance_m is None else f"{s.min_clearance_m:.2f} m"
        print(f"{s.mission_id}: {s.waypoints} waypoints from {s.trajectory_points} trajectory "
              f"points ({s.source}); worst deviation {s.max_deviation_m:.2f} m "
              f"(tolerance {s.tolerance_m:g} m); min no-fly clearance {clear}")
        turn = ("" if s.turn_min_clearance_m is None
                else f", min clearance of the turns {s.turn_min_clearance_m:.2f} m")
        print(f"turns at R = {s.turn_radius_m:.1f} m cut corners by up to "
              f"{s.max_corner_cut_m:.2f} m{turn}")
        print(f"altitude {s.altitude_m:g} m above home, cruise {s.cruise_speed_m_s:g} m/s, "
              f"geofence {s.geofence_circles} exclusion circles")
        if s.takeoff is not None:
            t = s.takeoff
            print(f"ground start: takeoff to {t.altitude_m:g} m at {t.pitch_deg:g}° pitch, climb "
                  f"on a {t.climb_radius_m:g} m circle ({t.climb_flown_radius_m:.1f} m flown by "
                  f"{s.nav_firmware}), join the plan before waypoint {t.join_waypoint}")
        else:
            print("airborne start: the mission begins at the first planned waypoint")
        if s.loiter_radius_m is not None:
            turn = "clockwise" if s.loiter_clockwise else "counter-clockwise"
            print(f"loiter {s.loiter_radius_m:g} m {turn} ({s.loiter_flown_radius_m:.1f} m "
                  f"flown), {s.end} at the end")
        if s.qgc:
            print(f"wrote {s.qgc}")
        if s.wpl:
            print(f"wrote {s.wpl}")
        if s.plot:
            print(f"wrote {s.plot}")
        if s.mavsdk is not None:
            r = s.mavsdk
            print(f"uploaded to {r.autopilot} at {r.url}: {r.mission_items} mission items, "
                  f"{r.fence_items} geofence items, read back and verified")
            for note in r.notes:
                print(f"  note: {note}")
    return 0
