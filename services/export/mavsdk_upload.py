"""Upload a mission and its geofence with MAVSDK 4.x (native binding, ``mission_raw`` plugin),
download both back and verify them item by item.

Order: geofence first, then the mission, so that a vehicle never holds the new mission without
its fence. A MAVLink transfer is all or nothing: a refused upload leaves the autopilot's previous
items in place, and the report says which parts were stored.
"""

from __future__ import annotations

import asyncio
import re
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, ClassVar, TypeVar

from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio.plugins.mission_raw import (
    MissionItem,
    MissionPlan,
    MissionRawAsync,
    MissionRawError,
    MissionRawResult,
)
from mavsdk.logging import LogLevel, log_subscribe

from planners.mission_items import MissionExport, RawItem
from services.export.report import UploadReport, compare, describe
from services.export.storage import Firmware

DEFAULT_CONNECT_TIMEOUT_S = 10.0
"""How long to wait for an autopilot's HEARTBEAT."""
DEFAULT_STEP_TIMEOUT_S = 12.0
"""Safety net per transfer on top of MAVSDK's own (0.5 s × retries ≈ 2.5 s on loopback)."""

T = TypeVar("T")
Progress = Callable[[str, float], None]
"""``progress(stage, fraction)``: stage is ``connect``, ``geofence``, ``mission`` or ``verify``."""

_URL = re.compile(r"^(udpin|udpout|tcpin|tcpout|tcp|serial)://.+")


class UploadError(RuntimeError):
    """An upload that failed; ``report`` says what the vehicle holds now."""

    def __init__(self, message: str, report: UploadReport) -> None:
        super().__init__(message)
        report.error = message
        self.report = report
        self.summary: Any = None
        """The export summary when the error came during an export (service.export_source)."""


def connection_url(url: str) -> str:
    """A MAVSDK 4 connection URL. The deprecated ``udp://[host]:port`` (listen) becomes
    ``udpin://host:port``, with host 0.0.0.0 when empty."""
    if url.startswith("udp://"):
        host, sep, port = url[len("udp://"):].rpartition(":")
        if not sep or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"{url!r} is not udp://[host]:port")
        return f"udpin://{host or '0.0.0.0'}:{port}"
    if not _URL.match(url):
        raise ValueError(f"{url!r} is not a MAVSDK connection URL (udp://:14540, "
                         "udpin://host:port, udpout://host:port, tcpout://host:port, "
                         "serial:///dev/ttyUSB0:57600)")
    return url


class _MavsdkLog:
    """MAVSDK's log, kept off the terminal: warnings and errors go to the active reports."""

    lock: ClassVar[threading.Lock] = threading.Lock()
    sinks: ClassVar[list[list[str]]] = []
    installed: ClassVar[bool] = False

    @classmethod
    def _on_log(cls, level: LogLevel, message: str, _file: str | None, _line: int) -> bool:
        if level >= LogLevel.WARN:
            with cls.lock:
                for sink in cls.sinks:
                    sink.append(f"{level.name.lower()}: {message}")
        return True  # suppress MAVSDK's own printing

    @classmethod
    def collect(cls, sink: list[str]) -> None:
        with cls.lock:
            if not cls.installed:
                log_subscribe(cls._on_log)
                cls.installed = True
            cls.sinks.append(sink)

    @classmethod
    def release(cls, sink: list[str]) -> None:
        with cls.lock:
            if sink in cls.sinks:
                cls.sinks.remove(sink)


def to_mavsdk(item: RawItem) -> MissionItem:
    return MissionItem(seq=item.seq, frame=item.frame, command=item.command,
                       current=item.current, autocontinue=item.autocontinue,
                       param1=item.param1, param2=item.param2, param3=item.param3,
                       param4=item.param4, x=item.x, y=item.y, z=item.z,
                       mission_type=item.mission_type)


def from_mavsdk(m: Any) -> RawItem:
    return RawItem(int(m.seq), int(m.frame), int(m.command), int(m.current),
                   int(m.autocontinue), float(m.param1), float(m.param2), float(m.param3),
                   float(m.param4), int(m.x), int(m.y), float(m.z), int(m.mission_type))


def _reason(result: MissionRawResult) -> str:
    return {
        MissionRawResult.TOO_MANY_MISSION_ITEMS: "the autopilot has no space for that many items "
                                                 "(MISSION_ACK NO_SPACE)",
        MissionRawResult.TIMEOUT: "the autopilot stopped answering (timeout)",
        MissionRawResult.INVALID_ARGUMENT: "the autopilot rejected it as invalid "
                                           "(MISSION_ACK INVALID)",
        MissionRawResult.DENIED: "the autopilot denied it (MISSION_ACK DENIED)",
        MissionRawResult.UNSUPPORTED: "the autopilot does not support it (MISSION_ACK UNSUPPORTED)",
        MissionRawResult.BUSY: "the link is busy with another transfer",
        MissionRawResult.NO_SYSTEM: "the autopilot is gone",
    }.get(result, f"MAVSDK result {result.name}")


async def _bounded(aw: Awaitable[T], timeout_s: float, what: str) -> T:
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except TimeoutError:
        raise MissionRawError(MissionRawResult.TIMEOUT, what) from None


async def _upload_mission(plugin: MissionRawAsync, items: list[MissionItem],
                          progress: Progress | None, timeout_s: float) -> None:
    """Upload with progress; on failure, ``sent`` items of the MissionRawError reached it."""
    sent = 0
    n = len(items)

    async def run() -> None:
        nonlocal sent
        stream: AsyncIterator[Any] = plugin.upload_mission_with_progress(MissionPlan(items))
        async for result, data in stream:
            if result == MissionRawResult.NEXT:
                # MAVSDK 4.1 reports k / (n + 1) after the MISSION_COUNT (k = 0) and each item.
                sent = round(float(data.progress) * (n + 1))
                if progress is not None:
                    progress("mission", min(1.0, sent / n))

    try:
        await _bounded(run(), timeout_s, "upload_mission_with_progress()")
    except MissionRawError as exc:
        exc.sent = sent
        raise


def _mission_failure(exc: MissionRawError, items: list[RawItem], home_item: bool) -> str:
    n = len(items)
    sent = getattr(exc, "sent", 0)
    why = _reason(exc.result)
    kept = "the vehicle keeps its previous mission"
    if exc.result == MissionRawResult.TOO_MANY_MISSION_ITEMS:
        return f"mission upload refused: {n} items, {why}; {kept}"
    if sent == 0:
        return f"mission upload failed before the first item: {why}; {kept}"
    k = sent - 1
    label = f"item {k}" + (" (home)" if home_item and k == 0 else "")
    where = "after" if exc.result == MissionRawResult.TIMEOUT else "at"
    return f"mission upload failed {where} {label} of {n} ({describe(items[k])}): {why}; {kept}"


REFUSED_PATTERNS = ("Connection refused", "connection refused")
POLL_S = 0.2


def _autopilot_name(kind: Any) -> str:
    return {Autopilot.PX4: "px4", Autopilot.ARDUPILOT: "ardupilot"}.get(
        kind, str(getattr(kind, "name", kind)).lower())


async def _connect(sdk: Mavsdk, url: str, murl: str, report: UploadReport, log_sink: list[str],
                   connect_timeout_s: float, system_id: int | None) -> Any:
    """The autopilot on ``url``, or an UploadError that says why not as soon as it is known:
    the connection refused (at once), no heartbeat within the timeout (naming any non-autopilot
    systems heard), or an autopilot with another system id."""
    t0 = time.monotonic()
    try:
        await sdk.add_any_connection(murl)
    except MavsdkConnectionError as exc:
        raise UploadError(f"cannot open {url}: {exc}", report) from None
    deadline = t0 + connect_timeout_s
    others: set[int] = set()
    while True:
        refused = [m for m in log_sink if any(p in m for p in REFUSED_PATTERNS)]
        if refused:
            raise UploadError(f"cannot connect to {url}: connection refused (nothing listens "
                              "there: is the autopilot running?)", report)
        left = deadline - time.monotonic()
        system = await sdk.first_autopilot(timeout_s=max(0.0, min(POLL_S, left)))
        if system is not None:
            sid = int(await system.get_system_id())
            if system_id is None or sid == system_id:
                return system
            others.add(sid)
        if time.monotonic() >= deadline:
            break
    heard = []
    for sys_ in await sdk.get_systems():
        sid = int(await sys_.get_system_id())
        if not await sys_.has_autopilot():
            heard.append(f"system {sid} (no autopilot)")
        elif sid in others:
            heard.append(f"autopilot system {sid}")
    if system_id is not None and others:
        raise UploadError(f"the autopilot on {url} is system {sorted(others)[0]}, not "
                          f"{system_id} (wrong system)", report)
    tail = f"; heard only {', '.join(heard)}" if heard else ""
    raise UploadError(f"no autopilot heartbeat on {url} within {connect_timeout_s:g} s{tail}",
                      report)


async def probe_async(url: str, *, connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                      system_id: int | None = None) -> UploadReport:
    """Connect, wait for the autopilot and read its type; nothing is uploaded. Raises
    UploadError like :func:`upload_async`. Run before planning so that a wrong URL fails fast."""
    report = UploadReport(url=url)
    try:
        murl = connection_url(url)
    except ValueError as exc:
        raise UploadError(str(exc), report) from None
    log_sink: list[str] = []
    _MavsdkLog.collect(log_sink)
    t0 = time.monotonic()
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            system = await _connect(sdk, url, murl, report, log_sink, connect_timeout_s,
                                    system_id)
            report.connect_s = time.monotonic() - t0
            report.autopilot = _autopilot_name(await system.autopilot_type())
    finally:
        _MavsdkLog.release(log_sink)
        report.mavsdk_warnings = log_sink
    return report


def probe(url: str, **kwargs: Any) -> UploadReport:
    """Blocking :func:`probe_async`."""
    return asyncio.run(probe_async(url, **kwargs))


async def upload_async(export: MissionExport, url: str, *,
                       connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                       step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S,
                       progress: Progress | None = None,
                       system_id: int | None = None) -> UploadReport:
    report = UploadReport(url=url)
    try:
        murl = connection_url(url)
    except ValueError as exc:
        raise UploadError(str(exc), report) from None
    log_sink: list[str] = []
    _MavsdkLog.collect(log_sink)
    t0 = time.monotonic()
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            if progress is not None:
                progress("connect", 0.0)
            system = await _connect(sdk, url, murl, report, log_sink, connect_timeout_s,
                                    system_id)
            report.connect_s = time.monotonic() - t0
            await _transfer(system, export, report, step_timeout_s, progress)
    finally:
        _MavsdkLog.release(log_sink)
        report.mavsdk_warnings = log_sink
    return report


async def _transfer(system: Any, export: MissionExport, report: UploadReport,
                    step_timeout_s: float, progress: Progress | None) -> None:
    kind = await system.autopilot_type()
    report.autopilot = _autopilot_name(kind)
    ardupilot = kind == Autopilot.ARDUPILOT
    report.home_convention = "ardupilot" if ardupilot else "px4"
    if kind not in (Autopilot.PX4, Autopilot.ARDUPILOT):
        report.notes.append(f"autopilot type {report.autopilot}: using PX4's conventions "
                            "(no home item)")
    mission = export.mission_items(home_item=ardupilot)
    fence = export.fence_items()
    report.mission_items, report.fence_items = len(mission), len(fence)
    plugin = MissionRawAsync(system)
    try:
        t = time.monotonic()
        if progress is not None:
            progress("geofence", 0.0)
        try:
            await _bounded(plugin.upload_geofence([to_mavsdk(i) for i in fence]),
                           step_timeout_s, "upload_geofence()")
        except MissionRawError as exc:
            raise UploadError(f"geofence upload failed ({len(fence)} items): "
                              f"{_reason(exc.result)}; nothing was stored", report) from None
        report.fence_uploaded = True
        report.fence_upload_s = time.monotonic() - t
        if progress is not None:
            progress("geofence", 1.0)
        t = time.monotonic()
        try:
            await _upload_mission(plugin, [to_mavsdk(i) for i in mission], progress,
                                  step_timeout_s)
        except MissionRawError as exc:
            raise UploadError(_mission_failure(exc, mission, ardupilot)
                              + " (the new geofence was stored)", report) from None
        report.mission_uploaded = True
        report.mission_upload_s = time.monotonic() - t
        t = time.monotonic()
        if progress is not None:
            progress("verify", 0.0)
        try:
            got_mission = await _bounded(plugin.download_mission(), step_timeout_s,
                                         "download_mission()")
            got_fence = await _bounded(plugin.download_geofence(), step_timeout_s,
                                       "download_geofence()")
        except MissionRawError as exc:
            raise UploadError(f"read-back failed: {_reason(exc.result)}; the mission and the "
                              "geofence were stored but are not verified", report) from None
        report.download_s = time.monotonic() - t
        firmware: Firmware = "ardupilot" if ardupilot else "px4"
        if export.nav.firmware != firmware:
            report.notes.append(f"the circles were sized for {export.nav.firmware}'s navigation, "
                                f"the autopilot is {firmware}")
        report.mismatches = compare(mission, [from_mavsdk(m) for m in got_mission],
                                    firmware=firmware, skip_home=ardupilot, notes=report.notes)
        report.mismatches += compare(fence, [from_mavsdk(m) for m in got_fence],
                                     firmware=firmware, kind="geofence", notes=report.notes)
        report.verified = not report.mismatches
        if report.mismatches:
            m = report.mismatches[0]
            report.error = (f"read-back differs: {m.kind} seq {m.seq} {m.field} uploaded "
                            f"{m.uploaded!r}, read back {m.downloaded!r} "
                            f"({len(report.mismatches)} differences)")
        if progress is not None:
            progress("verify", 1.0)
    finally:
        plugin.destroy()


def upload(export: MissionExport, url: str, **kwargs: Any) -> UploadReport:
    """Blocking :func:`upload_async`; raises :class:`UploadError`."""
    return asyncio.run(upload_async(export, url, **kwargs))
