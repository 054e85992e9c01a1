"""The console's HTTP and WebSocket server (aiohttp): one page, its modules, ``/ws``, uploads
and exports (docs/console.md).

Every inbound WebSocket message is decoded with the bus codec as a
:class:`~schemas.console.ConsoleCommand`, and a request inside it as a MissionRequest, so bad
input gets the ErrorReply the bus gives for the same bytes, and the connection stays open. Each
page has its own bounded send queue; a page that cannot keep up is disconnected (it reconnects
and gets a fresh snapshot) rather than slowing the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Literal

import zenoh
from aiohttp import WSMsgType, web
from pydantic import ValidationError
from pydantic_core import PydanticSerializationError, to_json

from planners.mission_items import ExportError
from schemas import (
    ConsoleCommand,
    ConsoleReply,
    ErrorReply,
    FieldProblem,
    MissionRequest,
    MissionStatus,
    field_errors,
)
from services.bus.codec import BadMessage, decode
from services.bus.keys import MAX_PAYLOAD_BYTES
from services.bus.session import connected
from services.console import files
from services.console.bridge import BusBridge
from services.console.foxglove_live import TICK_S, FoxgloveLive
from services.console.state import ConsoleState, Event

log = logging.getLogger("skytether.console")

WEB_DIR = Path(__file__).resolve().parent / "web"
WS_FRAME_LIMIT = 4 * MAX_PAYLOAD_BYTES
"""Frames up to this size are read and answered (``payload_too_large`` above 1 MiB); a larger
frame closes that page's connection (aiohttp's message-too-big close; the page reconnects)."""
UPLOAD_DRAIN_LIMIT = 64 * MAX_PAYLOAD_BYTES
"""An oversized upload is read (and dropped) up to this size so the browser sees the answer."""
SEND_QUEUE = 5000
"""Events waiting for one page (while a frame to it is being sent); past this the page is too
slow and is disconnected."""
CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
                 ".svg": "image/svg+xml", ".json": "application/json"}


def _version() -> str:
    try:
        return version("skytether")
    except PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class ConsoleSettings:
    """Everything the console is configured with (``skytether serve console``); port 0 picks a
    free port; ``foxglove_host`` None: no Foxglove server."""

    host: str = "127.0.0.1"
    port: int = 8080
    foxglove_host: str | None = "127.0.0.1"
    foxglove_port: int = 8765
    instance: str = "console"


def parse_listen(text: str, default_port: int) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``HOST`` → (host, port); port 0 picks a free one."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port)
    if not host:
        host = "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: the port must be a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{text!r}: the port must be 0-65535")
    return host.strip("[]"), p


def event_json(ev: Event) -> bytes:
    """One event as compact JSON (pydantic-core's encoder: a fraction of ``json.dumps``' cost;
    a string it cannot encode, such as a lone surrogate, falls back to ``json.dumps``)."""
    try:
        return to_json(ev)
    except PydanticSerializationError:
        return json.dumps(ev, separators=(",", ":")).encode()


class _Page:
    """One connected page: its socket and the encoded events waiting for it.

    Events wait as runs of comma-joined JSON (one run per publish); the writer sends all that
    waits as one frame (a JSON array when more than one event)."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.runs: list[bytes] = []
        self.waiting = 0
        """Events in ``runs``."""
        self.wake = asyncio.Event()
        self.dropped = False
        self.stopping = False

    def push(self, run: bytes, events: int = 1) -> None:
        if self.dropped or self.stopping:
            return
        if self.waiting + events > SEND_QUEUE:
            self.dropped = True
            self.runs, self.waiting = [], 0
        else:
            self.runs.append(run)
            self.waiting += events
        self.wake.set()

    def stop(self) -> None:
        self.stopping = True
        self.wake.set()

    async def writer(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            if self.dropped:
                await self.ws.close(code=1013, message=b"too slow: reconnect for a snapshot")
                return
            if self.stopping:
                return
            if not self.runs:
                continue
            runs, n = self.runs, self.waiting
            self.runs, self.waiting = [], 0
            data = runs[0] if n == 1 else b"[" + b",".join(runs) + b"]"
            try:
                await self.ws.send_frame(data, WSMsgType.TEXT)
            except (ConnectionError, RuntimeError):
                return


class Console:
    """The console process's state: bus bridge, pages, Foxglove server, HTTP app."""

    def __init__(self, session: zenoh.Session, settings: ConsoleSettings) -> None:
        self.session = session
        self.settings = settings
        self.state = ConsoleState()
        self.pages: set[_Page] = set()
        self.bridge: BusBridge | None = None
        self.foxglove: FoxgloveLive | None = None
        self.counters = {"commands": 0, "bad_commands": 0, "uploads": 0, "bad_uploads": 0,
                         "exports": 0, "pages_dropped": 0}
        self.url = ""

    # ------------------------------------------------------------------ fan-out
    def publish(self, events: list[Event]) -> None:
        if self.foxglove is not None:
            for ev in events:
                if ev["type"] == "mission":
                    tr = self.state.tracks.get(ev["mission"]["mission_id"])
                    if tr is not None and tr.request is not None:
                        self.foxglove.learn(tr.request)
            self.foxglove.on_events(events)
        if not self.pages or not events:
            return
        run = b",".join([event_json(ev) for ev in events])
        for page in list(self.pages):
            page.push(run, len(events))
            if page.dropped:
                self.counters["pages_dropped"] += 1
                self.pages.discard(page)

    # ------------------------------------------------------------------ app
    def app(self) -> web.Application:
        app = web.Application(client_max_size=UPLOAD_DRAIN_LIMIT)
        app.router.add_get("/", self._index)
        app.router.add_get("/healthz", self._health)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/missions", self._missions)
        app.router.add_post("/api/maps", self._upload)
        app.router.add_get("/api/missions/{mission_id}/export.{fmt}", self._export)
        app.router.add_get("/static/{path:.+}", self._static)
        return app

    async def _index(self, _req: web.Request) -> web.StreamResponse:
        return web.FileResponse(WEB_DIR / "index.html",
                                headers={"Cache-Control": "no-cache"})

    async def _static(self, req: web.Request) -> web.StreamResponse:
        rel = Path(req.match_info["path"])
        path = (WEB_DIR / rel).resolve()
        if WEB_DIR not in path.parents or not path.is_file():
            raise web.HTTPNotFound()
        ctype = CONTENT_TYPES.get(path.suffix, "application/octet-stream")
        return web.FileResponse(path, headers={"Content-Type": ctype,
                                               "Cache-Control": "no-cache"})

    async def _health(self, _req: web.Request) -> web.Response:
        return web.json_response({
            "ok": True, "bus_connected": connected(self.session), "pages": len(self.pages),
            "missions": len(self.state.tracks), "counters": {**self.counters,
                                                              **self.state.counters},
            "foxglove": self.foxglove.url if self.foxglove else None,
            "foxglove_sent": self.foxglove.sent if self.foxglove else None})

    async def _missions(self, _req: web.Request) -> web.Response:
        return web.json_response([t.summary() for t in self.state.tracks.values()])

    # ------------------------------------------------------------------ uploads and exports
    @staticmethod
    def _error(err: ErrorReply, status: int) -> web.Response:
        return web.Response(status=status, text=err.model_dump_json(),
                            content_type="application/json")

    async def _upload(self, req: web.Request) -> web.Response:
        self.counters["uploads"] += 1
        declared = req.content_length
        raw = await req.content.read(MAX_PAYLOAD_BYTES + 1)
        if len(raw) > MAX_PAYLOAD_BYTES or (declared or 0) > MAX_PAYLOAD_BYTES:
            total = len(raw)
            while total <= UPLOAD_DRAIN_LIMIT:  # let the browser finish sending
                chunk = await req.content.read(1 << 16)
                if not chunk:
                    break
                total += len(chunk)
            self.counters["bad_uploads"] += 1
            size = max(total, declared or 0)
            return self._error(ErrorReply(
                code="payload_too_large",
                message=f"upload of {size} bytes exceeds {MAX_PAYLOAD_BYTES} bytes"), 413)
        try:
            parsed = files.parse_upload(raw)
        except BadMessage as exc:
            self.counters["bad_uploads"] += 1
            return self._error(exc.reply, 422 if exc.reply.code == "invalid_request" else 400)
        return web.json_response(parsed)

    async def _export(self, req: web.Request) -> web.Response:
        mid = req.match_info["mission_id"]
        fmt: files.ExportFormat = "plan" if req.match_info["fmt"] == "plan" else "wpl"
        firmware: Literal["px4", "ardupilot"] = (
            "ardupilot" if req.query.get("firmware") == "ardupilot" else "px4")
        if req.match_info["fmt"] not in ("plan", "wpl") or req.query.get(
                "firmware", "px4") not in ("px4", "ardupilot"):
            return self._error(ErrorReply(
                code="invalid_request", field="format",
                message="export as .plan (?firmware=px4|ardupilot) or .wpl"), 400)
        tr = self.state.tracks.get(mid)
        if tr is None:
            return self._error(ErrorReply(code="unknown_mission", mission_id=mid,
                                          message=f"the console has not seen mission {mid!r}"),
                               404)
        if not tr.terminal or tr.request is None:
            return self._error(ErrorReply(code="export_failed", mission_id=mid,
                                          message=f"mission {mid!r} has not finished"), 409)
        try:
            text, warnings = await asyncio.get_running_loop().run_in_executor(
                None, files.export_flown, tr.request, list(tr.t), tr.flown_xy(), fmt, firmware)
        except ExportError as exc:
            return self._error(ErrorReply(code="export_failed", mission_id=mid,
                                          field=exc.field, message=exc.reason), 422)
        self.counters["exports"] += 1
        name = f"{mid}.{'plan' if fmt == 'plan' else 'waypoints'}"
        headers = {"Content-Disposition": f'attachment; filename="{name}"'}
        if warnings:
            headers["X-Skytether-Warnings"] = json.dumps(warnings)[:4000]
        return web.Response(text=text, headers=headers,
                            content_type="application/json" if fmt == "plan" else "text/plain")

    # ------------------------------------------------------------------ the WebSocket
    def _hello(self) -> Event:
        return {"type": "hello", "version": _version(), "console": self.settings.instance,
                "max_upload_bytes": MAX_PAYLOAD_BYTES,
                "foxglove": self.foxglove.url if self.foxglove else None,
                "bus_connected": connected(self.session)}

    async def _ws(self, req: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(max_msg_size=WS_FRAME_LIMIT, compress=False,
                                   heartbeat=20.0, decode_text=False)
        await ws.prepare(req)
        page = _Page(ws)
        page.push(event_json(self._hello()))
        page.push(event_json(self.state.snapshot()))
        self.pages.add(page)
        writer = asyncio.get_running_loop().create_task(page.writer())
        try:
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    data = msg.data if isinstance(msg.data, bytes) else msg.data.encode()
                    reply = await self.command(data)
                    page.push(reply.model_dump_json().encode())
                elif msg.type == WSMsgType.ERROR:
                    log.info("page connection error: %s", ws.exception())
        finally:
            self.pages.discard(page)
            page.stop()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(writer, 2.0)
        return ws

    async def command(self, raw: bytes) -> ConsoleReply:
        """Answer one inbound message; never raises for bad input."""
        self.counters["commands"] += 1
        try:
            cmd = decode(raw, ConsoleCommand)
        except BadMessage as exc:
            self.counters["bad_commands"] += 1
            return ConsoleReply(ref=_peek_ref(raw), ok=False, error=exc.reply)
        try:
            return await self._run(cmd)
        except Exception as exc:  # a bug must not take the page down
            log.exception("command %s failed", cmd.type)
            return ConsoleReply(ref=cmd.ref, command=cmd.type, ok=False,
                                error=ErrorReply(code="internal", message=str(exc)[:500]))

    async def _run(self, cmd: ConsoleCommand) -> ConsoleReply:
        ok = {"ref": cmd.ref, "command": cmd.type}
        bridge = self.bridge
        assert bridge is not None
        if cmd.type in ("validate", "submit"):
            raw = json.dumps(cmd.request).encode()
            try:
                request = decode(raw, MissionRequest)
            except BadMessage as exc:
                self.counters["bad_commands"] += 1
                return ConsoleReply(**ok, ok=False, error=exc.reply, problems=_problems(raw))
            if cmd.type == "validate":
                return ConsoleReply(**ok, ok=True, result={"warnings": request.warnings()})
            found = await bridge.submit(request)
            if isinstance(found, ErrorReply):
                problems = [FieldProblem(field=found.field, message=found.message)]
                return ConsoleReply(**ok, ok=False, error=found, problems=problems)
            return ConsoleReply(**ok, ok=True, result=found.model_dump(mode="json"))
        if cmd.type == "abort":
            assert cmd.mission_id is not None
            st = await bridge.abort(cmd.mission_id)
            if isinstance(st, MissionStatus):
                return ConsoleReply(**ok, ok=True, result=st.model_dump(mode="json"))
            return ConsoleReply(**ok, ok=False, error=st)
        if cmd.type == "select":
            assert cmd.mission_id is not None
            tr = self.state.tracks.get(cmd.mission_id)
            if tr is None:
                return ConsoleReply(**ok, ok=False, error=ErrorReply(
                    code="unknown_mission", mission_id=cmd.mission_id,
                    message=f"the console has not seen mission {cmd.mission_id!r}"))
            return ConsoleReply(**ok, ok=True, result=tr.detail())
        assert cmd.seed is not None
        result = await asyncio.get_running_loop().run_in_executor(None, files.seed_map, cmd.seed)
        return ConsoleReply(**ok, ok=True, result=result)


def _peek_ref(raw: bytes) -> int:
    """The ``ref`` of a command that failed validation, when one can be read (else 0)."""
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return 0
    ref = doc.get("ref") if isinstance(doc, dict) else None
    return ref if isinstance(ref, int) and 0 <= ref <= 2**53 else 0


def _problems(raw: bytes) -> list[FieldProblem]:
    """Every bad field of a request (the ErrorReply names the first)."""
    try:
        MissionRequest.model_validate_json(raw)
    except ValidationError as exc:
        return [FieldProblem(field=f, message=m) for f, m in field_errors(exc)]
    except ValueError:
        return []
    return []


async def serve(session: zenoh.Session, settings: ConsoleSettings, stop: threading.Event,
                ready: threading.Event | None = None) -> Console:
    """Run the console until ``stop`` is set; returns it (with its counters) when stopped."""
    loop = asyncio.get_running_loop()
    console = Console(session, settings)
    if settings.foxglove_host is not None:
        console.foxglove = FoxgloveLive(settings.foxglove_host, settings.foxglove_port)
        console.foxglove.start()
    console.bridge = BusBridge(session, settings.instance, console.state, loop, console.publish)
    runner = web.AppRunner(console.app(), access_log=None, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, settings.host, settings.port, shutdown_timeout=2.0)
    try:
        await site.start()
        port = runner.addresses[0][1]
        console.url = f"http://{settings.host}:{port}/"
        console.bridge.start()
        fox = f"; Foxglove on {console.foxglove.url}" if console.foxglove else ""
        log.info("console listening on %s%s", console.url, fox)
        print(f"console listening on {console.url}{fox}", flush=True)
        if ready is not None:
            ready.set()
        while not stop.is_set():
            await asyncio.sleep(TICK_S)
            if console.foxglove is not None:
                console.foxglove.flush()
    finally:
        console.bridge.close()
        for page in list(console.pages):
            with contextlib.suppress(Exception):
                await page.ws.close(code=1001, message=b"console stopping")
        await runner.cleanup()
        if console.foxglove is not None:
            console.foxglove.stop()
    return console


def run_console(session: zenoh.Session, settings: ConsoleSettings, stop: threading.Event,
                ready: threading.Event | None = None) -> None:
    """:func:`serve` on a fresh event loop in the calling thread."""
    t0 = time.monotonic()
    console = asyncio.run(serve(session, settings, stop, ready))
    log.info("console stopped after %.0f s: %s %s", time.monotonic() - t0, console.counters,
             console.state.counters)
