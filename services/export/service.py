"""Exporting a source to files and autopilots, and the exporter service on the bus.

The service answers ``skytether/v1/export/{mission_id}``: it fetches the mission record from
``skytether/v1/missions/{mission_id}``, uploads the newest plan to its autopilot with MAVSDK and
replies with the :class:`~services.export.report.ExportSummary` JSON (upload report included), or
with ``reply_err`` carrying an ErrorReply (``unknown_mission``, ``export_failed``).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field, replace
from typing import Any

import zenoh
from pydantic import ValidationError

from planners.mission_items import (
    MAV_CMD_NAV_WAYPOINT,
    ExportError,
    ExportSettings,
    MissionExport,
    build_export,
)
from schemas import ErrorReply, MissionRecord
from services.bus import keys
from services.bus.codec import JSON, encode
from services.export import qgc as qgc_file
from services.export import wpl as wpl_file
from services.export.mavsdk_upload import (
    DEFAULT_CONNECT_TIMEOUT_S,
    Progress,
    UploadError,
    probe,
    upload,
)
from services.export.report import ExportSummary, TakeoffSummary
from services.export.source import Source, from_record

log = logging.getLogger("skytether.exporter")

RECORD_TIMEOUT_S = 3.0
POLL_S = 0.05


def export_source(
    source: Source,
    settings: ExportSettings = ExportSettings(),
    *,
    qgc: str | None = None,
    wpl: str | None = None,
    plot: str | None = None,
    mavsdk_url: str | None = None,
    firmware: qgc_file.Firmware = "px4",
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    progress: Progress | None = None,
    system_id: int | None = None,
) -> ExportSummary:
    """Build the mission, write the files asked for, upload when a URL is given.

    Raises ExportError (bad input) or UploadError (the autopilot side); an UploadError carries
    the whole summary in ``summary`` (its ``mavsdk`` the report with ``error``)."""
    export = build_export(source.request, source.trajectory, settings)
    simp = export.simplification
    summary = ExportSummary(
        mission_id=export.mission_id, source=source.kind,
        trajectory_points=simp.dense_count, waypoints=simp.count,
        tolerance_m=simp.tolerance_m, max_deviation_m=simp.max_deviation_m,
        min_clearance_m=simp.min_clearance_m, max_corner_cut_m=export.turns.max_corner_cut_m,
        turn_min_clearance_m=export.turns.min_clearance_m, altitude_m=export.altitude_m,
        ceiling_m=settings.ceiling_m, cruise_speed_m_s=export.cruise_speed_m_s,
        turn_radius_m=export.turn_radius_m,
        loiter_radius_m=None if export.loiter is None else export.loiter.radius_m,
        loiter_flown_radius_m=None if export.loiter is None else export.loiter.flown_radius_m,
        loiter_clockwise=None if export.loiter is None else export.loiter.clockwise,
        loiter_target_pass_m=None if export.loiter is None else export.loiter.target_pass_m,
        start=settings.start, end=settings.end, nav_firmware=export.nav.firmware,
        takeoff=None if export.takeoff is None else takeoff_summary(export),
        first_waypoint=export.first_waypoint, last_waypoint=export.last_waypoint,
        tracking_margin_m=settings.tracking_margin(),
        mission_waypoints=sum(i.command == MAV_CMD_NAV_WAYPOINT
                              for i in export.mission_items()),
        geofence_circles=len(export.fence_circles),
        warnings=[*source.notes, *export.warnings], notes=list(export.notes),
    )
    if qgc is not None:
        summary.qgc = str(_write(lambda: qgc_file.write_plan(export, qgc, firmware), "--qgc", qgc))
    if wpl is not None:
        summary.wpl = str(_write(lambda: wpl_file.write_wpl(export, wpl), "--wpl", wpl))
    if plot is not None:
        from services.export.plot import plot_export

        summary.plot = str(_write(lambda: plot_export(source.request, source.trajectory, export,
                                                      plot), "--plot", plot))
    if mavsdk_url is not None:
        try:
            summary.mavsdk = upload(export, mavsdk_url, connect_timeout_s=connect_timeout_s,
                                    progress=progress, system_id=system_id)
        except UploadError as exc:
            summary.mavsdk = exc.report
            exc.summary = summary
            raise
    return summary


def takeoff_summary(export: MissionExport) -> TakeoffSummary:
    to = export.takeoff
    assert to is not None
    c = to.climb
    return TakeoffSummary(
        launch_lat_deg=to.launch_lat_deg, launch_lon_deg=to.launch_lon_deg,
        heading_deg=c.heading_deg, altitude_m=to.altitude_m, pitch_deg=to.pitch_deg,
        climb_centre_xy_m=c.centre_xy, climb_radius_m=to.circle.radius_m,
        climb_flown_radius_m=c.flown_radius_m, climb_clockwise=c.clockwise,
        join_xy_m=c.join_xy, join_waypoint=c.join_leg + 1, skipped_m=c.skipped_m)


def _write(write: Any, option: str, path: str) -> Any:
    try:
        return write()
    except OSError as exc:
        raise ExportError(option, f"cannot write {path}: {exc.strerror or exc}") from None


# -- the service on the bus ---------------------------------------------------------------------

def fetch_record(session: zenoh.Session, mission_id: str,
                 timeout_s: float = RECORD_TIMEOUT_S) -> MissionRecord | ErrorReply:
    """The mission record, or the ErrorReply saying why there is none."""
    for reply in session.get(keys.mission(mission_id), timeout=timeout_s):
        sample = reply.ok if reply.ok is not None else reply.err
        if sample is None:
            continue
        raw = sample.payload.to_bytes()
        if reply.ok is not None:
            try:
                return MissionRecord.model_validate_json(raw)
            except ValidationError:
                pass
        try:
            return ErrorReply.model_validate_json(raw)
        except ValidationError:
            continue
    return ErrorReply(code="unknown_mission", mission_id=mission_id,
                      message=f"no mission record for {mission_id!r} within {timeout_s:g} s")


def handle_export(
    session: zenoh.Session, mission_id: str, autopilot_url: str,
    settings: ExportSettings = ExportSettings(),
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> ExportSummary | ErrorReply:
    """Upload the newest plan of ``mission_id``; the summary, or the ErrorReply to send."""
    found = fetch_record(session, mission_id)
    if isinstance(found, ErrorReply):
        if found.code != "unknown_mission":
            found = ErrorReply(code="unknown_mission", mission_id=mission_id,
                               message=f"mission {mission_id!r}: {found.message}")
        return found
    try:
        source = from_record(found)
        probed = probe(autopilot_url, connect_timeout_s=connect_timeout_s)
        if probed.autopilot == "ardupilot":
            settings = replace(settings, firmware="ardupilot")
        elif probed.autopilot == "px4":
            settings = replace(settings, firmware="px4")
        return export_source(source, settings, mavsdk_url=autopilot_url,
                             connect_timeout_s=connect_timeout_s)
    except ExportError as exc:
        return ErrorReply(code="export_failed", mission_id=mission_id, field=exc.field,
                          message=exc.reason)
    except UploadError as exc:
        return ErrorReply(code="export_failed", mission_id=mission_id, message=str(exc))


@dataclass(frozen=True)
class ExporterSettings:
    """Everything the exporter service is configured with (``skytether serve exporter``)."""

    autopilot_url: str
    """The autopilot's MAVSDK connection URL (``udpin://0.0.0.0:14540``, ``serial://…``)."""
    export: ExportSettings = field(default_factory=ExportSettings)
    """How a plan becomes mission items (simplification tolerance, ceiling, take-off, end)."""
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
    """How long an export waits for the autopilot's heartbeat."""


def run_exporter(session: zenoh.Session, settings: ExporterSettings, instance: str,
                 stop: threading.Event) -> None:
    """Serve ``skytether/v1/export/*`` until ``stop`` is set; one export at a time."""
    queryable = session.declare_queryable(keys.export("*"))
    token = session.liveliness().declare_token(keys.alive("exporter", instance))
    log.info("exporter %s serving %s for %s", instance, keys.EXPORT_ANY, settings.autopilot_url)
    try:
        while not stop.is_set():
            query = queryable.try_recv()
            if query is None:
                stop.wait(POLL_S)
                continue
            with query:
                _answer(session, query, settings.autopilot_url, settings.export,
                        settings.connect_timeout_s)
    finally:
        token.undeclare()
        queryable.undeclare()


def _answer(session: zenoh.Session, query: Any, autopilot_url: str, settings: ExportSettings,
            connect_timeout_s: float) -> None:
    key = str(query.key_expr)
    mission_id = keys.export_mission_of(key) or ""
    if not mission_id or "*" in mission_id or "$" in mission_id:
        query.reply_err(encode(ErrorReply(code="invalid_request", field="mission_id",
                                          message=f"export needs one mission id, got {key!r}")),
                        encoding=JSON)
        return
    result = handle_export(session, mission_id, autopilot_url, settings, connect_timeout_s)
    if isinstance(result, ErrorReply):
        log.warning("export of %s failed: %s", mission_id, result.message)
        query.reply_err(encode(result), encoding=JSON)
    else:
        query.reply(keys.export(mission_id), encode(result), encoding=JSON)
