"""The web console against a real stack (`skytether up` processes on free ports) and a real
browser (Debian's headless Chromium driven by Playwright), plus the Foxglove bridge spoken to
with the Foxglove WebSocket protocol, and bad input through the console."""

from __future__ import annotations

import asyncio
import json
import math
import os
import struct
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from schemas import ConsoleCommand, MissionRequest
from services.bus.codec import BadMessage, decode
from services.bus.keys import MAX_PAYLOAD_BYTES
from services.recorder import foxglove as fx

from conftest import ROOT, quick_mission

pytestmark = pytest.mark.timeout(300)

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]
SHOTS = Path(os.environ.get("SKYTETHER_CONSOLE_SHOTS", "")) if os.environ.get(
    "SKYTETHER_CONSOLE_SHOTS") else None
"""When set, the screenshots are also copied there (docs/console.png is one of them)."""


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """Router, planner, vehicle (kinematic, 2x) and console as `skytether up` starts them."""
    from services.stack import down, free_port, up

    state = tmp_path_factory.mktemp("stack")
    desc = up(planners=1, speed=2.0, port=free_port(), recorder=False, model="kinematic",
              state_dir=state, console="127.0.0.1:0")
    try:
        yield desc
    finally:
        down(state_dir=state)


@pytest.fixture(scope="module")
def browser(stack: dict[str, Any]) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            tempfile.mkdtemp(prefix="skytether-chromium-"), executable_path=CHROMIUM,
            headless=True, args=CHROMIUM_FLAGS, viewport={"width": 1400, "height": 850},
            accept_downloads=True)
        try:
            yield ctx
        finally:
            ctx.close()


class Page:
    """A console page with every console error and page error collected."""

    def __init__(self, ctx: Any, url: str) -> None:
        self.page = ctx.new_page()
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(f"{m.type}: {m.text}")
                     if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.goto(url)
        self.page.wait_for_function("document.getElementById('conn').dataset.state === 'open'")

    def js(self, expr: str, arg: Any = None) -> Any:
        return self.page.evaluate(expr, arg)

    def new_mission(self) -> None:
        self.page.click('#tabs button[data-tab="new"]')
        self.page.wait_for_function("window.skytether.form.map !== null")

    def drag_start(self, x: float, y: float, heading_deg: float) -> None:
        """Press at (x, y) m and drag towards the heading, as an operator does."""
        a = self.js("([x, y]) => window.skytether.view.toClient(x, y)", [x, y])
        h = math.radians(heading_deg)
        self.page.mouse.move(a["x"], a["y"])
        self.page.mouse.down()
        self.page.mouse.move(a["x"] + 40 * math.cos(h), a["y"] - 40 * math.sin(h), steps=6)
        self.page.mouse.up()

    def click_at(self, x: float, y: float) -> None:
        a = self.js("([x, y]) => window.skytether.view.toClient(x, y)", [x, y])
        self.page.mouse.click(a["x"], a["y"])

    def validated(self, before: int) -> None:
        self.page.wait_for_function(f"Number(document.body.dataset.validations || 0) > {before}")

    def validations(self) -> int:
        return int(self.js("Number(document.body.dataset.validations || 0)"))

    def shot(self, tmp_path: Path, name: str) -> Path:
        path = tmp_path / name
        self.page.screenshot(path=str(path))
        if SHOTS is not None:
            SHOTS.mkdir(parents=True, exist_ok=True)
            (SHOTS / name).write_bytes(path.read_bytes())
        return path


def skytether(*args: str) -> Any:
    out = subprocess.run([sys.executable, "-m", "services.cli.main", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout)


def run_async(coro: Any) -> Any:
    """Run a coroutine in a thread of its own (Playwright's sync API holds this thread's loop)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coro).result()


def wait_for(cond: Any, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def test_a_mission_started_by_clicking_flies_live_and_shows_the_status_metrics(
        stack: dict[str, Any], browser: Any, tmp_path: Path) -> None:
    page = Page(browser, stack["console_url"])
    page.new_mission()
    start = (50.0, -650.0)
    page.drag_start(*start, heading_deg=45.0)
    page.click_at(380.0, -300.0)
    mid = page.js("document.getElementById('mission-id').value")
    v = page.validations()
    page.validated(v)  # validated after the clicks: no problem shown
    assert page.js("document.getElementById('problems').children.length") == 0
    req = page.js("window.skytether.form.request()")
    assert abs(req["start"]["x_m"] - start[0]) < 3 and abs(req["start"]["y_m"] - start[1]) < 3
    assert abs(req["start"]["heading_deg"] - 45.0) <= 3
    page.shot(tmp_path, "console-new-mission.png")
    page.page.click("#submit")
    page.page.wait_for_function(
        "document.getElementById('submit-result').textContent.includes('accepted')")

    # the aircraft appears on the map and moves
    trail = f"window.skytether.store.trails.get({mid!r})"
    wait_for(lambda: page.js(f"({trail} || {{x: []}}).x.length") > 5, 30, "telemetry")
    p0 = page.js(f"[{trail}.x.at(-1), {trail}.y.at(-1)]")
    time.sleep(1.0)
    p1 = page.js(f"[{trail}.x.at(-1), {trail}.y.at(-1)]")
    assert math.dist(p0, p1) > 10.0, (p0, p1)  # 2x real time at 23 m/s
    drawn = page.js(f"""() => {{
        const v = window.skytether.view, t = {trail};
        const s = v.toScreen(t.x.at(-1), t.y.at(-1));
        const d = v.ctx.getImageData(Math.round(s.x * v.dpr), Math.round(s.y * v.dpr), 1, 1).data;
        return [d[0], d[1], d[2], d[3]];
    }}""")
    assert drawn[3] > 0 and max(drawn[:3]) < 120, drawn  # the aircraft's dark arrowhead
    page.shot(tmp_path, "console-flying.png")

    # it completes and the page shows the metrics `skytether status` reports
    page.page.wait_for_function(
        f"document.querySelector('#missions tr[data-mission=\"{mid}\"]')?.dataset.state"
        " === 'completed'", timeout=90_000)
    page.page.wait_for_function("document.getElementById('metrics').dataset.final === 'true'")
    status = skytether("status", mid, "--json", "--connect", stack["endpoint"])
    assert status["state"] == "completed"
    shown = page.js("""Object.fromEntries([...document.querySelectorAll('#metrics dd')]
        .map(d => [d.dataset.key, [JSON.parse(d.dataset.value), d.textContent]]))""")
    for key in ("reached", "flight_time_s", "disconnection_time_s", "longest_outage_s",
                "path_length_m", "nfz_incursions", "solves", "fallbacks"):
        value, text = shown[key]
        assert value == status["metrics"][key], key
        assert text.split()[0] in (f"{value}", f"{value:.2f}", f"{value:.1f}",
                                   str(value).lower()), (key, text)
    page.shot(tmp_path, "console-completed.png")

    # export of the finished mission, downloaded by the page
    from services.export.wpl import parse_wpl

    with page.page.expect_download() as dl:
        page.page.click("#export-wpl")
    items = parse_wpl(Path(dl.value.path()).read_text())
    assert len(items) >= 3 and items[0].seq == 0
    with page.page.expect_download() as dl:
        page.page.click("#export-plan")
    plan = json.loads(Path(dl.value.path()).read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["items"]
    assert page.errors == []


def test_start_inside_a_zone_shows_the_field_and_the_reason(
        stack: dict[str, Any], browser: Any, tmp_path: Path) -> None:
    page = Page(browser, stack["console_url"])
    page.new_mission()
    zone = page.js("window.skytether.form.map.no_fly_zones[0]")
    v = page.validations()
    page.drag_start(zone["x_m"], zone["y_m"], heading_deg=0.0)
    page.click_at(380.0, -300.0)
    page.validated(v)
    page.page.wait_for_function(
        "document.querySelector('.field-error[data-field=\"start\"]').textContent !== ''")
    before = page.page.inner_text('.field-error[data-field="start"]')
    assert f"inside no-fly zone '{zone['id']}'" in before
    # sent anyway: refused with the same field and reason, nothing flies
    page.page.click("#submit")
    page.page.wait_for_function(
        "document.getElementById('submit-result').textContent.startsWith('refused')")
    assert "invalid_request" in page.page.inner_text("#submit-result")
    assert page.page.inner_text('.field-error[data-field="start"]') == before
    assert page.js("[...document.querySelectorAll('#problems li')].map(l => l.dataset.field)"
                   )[0] == "start"
    page.shot(tmp_path, "console-invalid.png")
    mid = page.js("document.getElementById('mission-id').value")
    assert page.js(f"window.skytether.store.missions.has({mid!r})") is False
    assert page.errors == []


def test_abort_from_the_page(stack: dict[str, Any], browser: Any, tmp_path: Path) -> None:
    from services.bus.session import open_client
    from services.client import submit_request

    req = quick_mission("console-abort", "uav-abort", target=(950.0, 250.0))
    session = open_client(stack["endpoint"])
    try:
        submit_request(session, req)
    finally:
        session.close()
    page = Page(browser, stack["console_url"])
    row = '#missions tr[data-mission="console-abort"]'
    page.page.wait_for_selector(row)
    page.page.click(row)
    page.page.wait_for_function(
        "window.skytether.store.trails.get('console-abort')?.x.length > 3")
    page.page.click("#abort")
    page.page.wait_for_function(
        f"document.querySelector('{row}').dataset.state === 'aborted'", timeout=10_000)
    status = skytether("status", "console-abort", "--json", "--connect", stack["endpoint"])
    assert status["state"] == "aborted"
    assert "aborted" in page.page.inner_text("#log")
    assert page.errors == []


# -- the Foxglove bridge ---------------------------------------------------------------------

RESUBSCRIBE_S = 5.0
"""A wanted Foxglove channel silent this long after its subscription is subscribed again."""


async def _foxglove_session(url: str, mission_id: str, vehicle_id: str) -> dict[str, list[Any]]:
    """Speak the Foxglove WebSocket protocol: read the advertised channels, subscribe to the
    mission's map, plan path and the vehicle's location, collect decoded messages."""
    import aiohttp

    got: dict[str, list[Any]] = {"location": [], "map": [], "plan": []}
    async with aiohttp.ClientSession() as http, http.ws_connect(
            url, protocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        assert ws.protocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
        channels: dict[int, dict[str, Any]] = {}
        subs: dict[int, str] = {}
        wanted = {fx_topic: kind for kind, fx_topic in (
            ("location", f"foxglove/vehicles/{vehicle_id}/location"),
            ("map", f"foxglove/missions/{mission_id}/map"),
            ("plan", f"foxglove/missions/{mission_id}/plan_path"))}
        # the first plan waits for its planner's build: tens of seconds on a loaded machine
        deadline = time.monotonic() + 90
        asked: dict[int, float] = {}  # channel id → when last subscribed
        while time.monotonic() < deadline and not all(len(v) >= 2 or (k == "map" and v)
                                                      for k, v in got.items()):
            # a subscription sent just after the advertisement can reach the server before the
            # channel is registered for this client ("unknown channel", dropped): ask again
            # for a wanted channel that stays silent, as a client that retries would
            now = time.monotonic()
            again = [cid for cid, at in asked.items() if now - at > RESUBSCRIBE_S
                     and not got[wanted[channels[cid]["topic"]]]]
            if again:
                new = []
                for cid in again:
                    sid = len(subs) + 1
                    subs[sid] = channels[cid]["topic"]
                    new.append({"id": sid, "channelId": cid})
                    asked[cid] = now
                await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": new}))
            try:
                msg = await ws.receive(timeout=min(1.0, deadline - time.monotonic()))
            except TimeoutError:
                continue  # after the deadline the caller says which stream stayed empty
            if msg.type == aiohttp.WSMsgType.TEXT:
                doc = json.loads(msg.data)
                if doc["op"] == "advertise":
                    new = []
                    for ch in doc["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in wanted and ch["id"] not in asked:
                            sid = len(subs) + 1
                            subs[sid] = ch["topic"]
                            new.append({"id": sid, "channelId": ch["id"]})
                            asked[ch["id"]] = time.monotonic()
                    if new:
                        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif msg.type == aiohttp.WSMsgType.BINARY:
                data = msg.data
                if data[0] != 0x01:  # messageData
                    continue
                sid, _log_time = struct.unpack_from("<IQ", data, 1)
                topic = subs[sid]
                ch = next(c for c in channels.values() if c["topic"] == topic)
                got[wanted[topic]].append((ch, json.loads(data[13:])))
            else:
                break
    return got


def test_foxglove_client_receives_location_fixes_and_geojson_of_a_flying_mission(
        stack: dict[str, Any]) -> None:
    from planners.geo import wgs84_to_enu
    from services.bus.session import open_client
    from services.client import abort, submit_request

    req = quick_mission("console-foxglove", "uav-fox", target=(950.0, 250.0))
    session = open_client(stack["endpoint"])
    try:
        submit_request(session, req)
        got = run_async(_foxglove_session(stack["foxglove_url"], req.mission_id,
                                            req.vehicle_id))
        abort(session, req.mission_id)
    finally:
        session.close()
    schema_of = {"location": fx.LOCATION_FIX_SCHEMA, "map": fx.GEOJSON_SCHEMA,
                 "plan": fx.GEOJSON_SCHEMA}
    origin = req.map.origin
    assert origin is not None
    for kind, msgs in got.items():
        assert msgs, f"no {kind} message"
        for ch, doc in msgs:
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            assert ch["schemaName"] == schema_of[kind]["title"]
            jsonschema.validate(doc, schema_of[kind])
            if kind == "location":
                e, n, _ = wgs84_to_enu(doc["latitude"], doc["longitude"], origin)
                assert req.map.bounds.contains(e, n, margin_m=-50.0), (e, n)
            else:
                inner = json.loads(doc["geojson"])
                assert inner["type"] == "FeatureCollection" and inner["features"]
    kinds = {f["properties"].get("kind") for _, d in got["map"]
             for f in json.loads(d["geojson"])["features"]}
    assert {"base_station", "no_fly_zone", "coverage", "no_fly_zone_disc", "bounds"} <= kinds
    # the fixes move: a live stream, not one repeated sample
    first, last = got["location"][0][1], got["location"][-1][1]
    assert (first["latitude"], first["longitude"]) != (last["latitude"], last["longitude"])


# -- bad input through the console -----------------------------------------------------------

async def _ws_exchange(url: str, frames: list[str | bytes]) -> list[Any]:
    """Send frames on one connection; the reply to each (or the close code)."""
    import aiohttp

    out: list[Any] = []
    async with aiohttp.ClientSession() as http, http.ws_connect(
            url, max_msg_size=16 * MAX_PAYLOAD_BYTES) as ws:
        for frame in frames:
            try:
                if isinstance(frame, bytes):
                    await ws.send_bytes(frame)
                else:
                    await ws.send_str(frame)
            except ConnectionError:  # the server closed while the frame was being sent
                out.append(("closed", ws.close_code))
                return out
            while True:
                msg = await ws.receive(timeout=15)
                if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                aiohttp.WSMsgType.CLOSING):
                    out.append(("closed", ws.close_code))
                    return out
                data = json.loads(msg.data)
                reply = next((d for d in (data if isinstance(data, list) else [data])
                              if d.get("type") == "reply"), None)
                if reply is not None:
                    out.append(reply)
                    break
    return out


def test_bad_input_gets_the_bus_errors_and_the_console_keeps_serving(
        stack: dict[str, Any]) -> None:
    from services.bus.session import open_client
    from services.client import SubmitError, submit

    ws_url = stack["console_url"].replace("http://", "ws://") + "ws"
    bad_request = quick_mission("console-bad", "uav-bad").model_dump(mode="json")
    bad_request["map"]["no_fly_zones"][2]["radius_m"] = -1
    in_zone = quick_mission("console-bad2", "uav-bad2").model_dump(mode="json")
    z = in_zone["map"]["no_fly_zones"][0]
    in_zone["start"] = {"x_m": z["x_m"], "y_m": z["y_m"], "heading_deg": 0}
    frames: list[str | bytes] = [
        "{not json",
        b"\xff\xfe not utf-8",
        json.dumps({"type": "launch", "ref": 3}),
        json.dumps({"type": "abort", "ref": 4}),
        json.dumps({"type": "submit", "ref": 5, "request": bad_request}),
        json.dumps({"type": "submit", "ref": 6, "request": in_zone}),
        json.dumps({"type": "validate", "ref": 7,
                    "request": {"x": "a" * (MAX_PAYLOAD_BYTES + 10)}}),
        json.dumps({"type": "map", "ref": 8, "seed": 7}),
    ]
    replies = run_async(_ws_exchange(ws_url, frames))
    assert len(replies) == len(frames), replies
    for frame, reply in zip(frames, replies, strict=True):
        raw = frame if isinstance(frame, bytes) else frame.encode()
        if reply["ref"] == 8:
            assert reply["ok"] and reply["result"]["map"]["no_fly_zones"]  # still serving
            continue
        assert reply["ok"] is False
        try:  # the envelope's own error, as the bus codec gives it
            cmd = decode(raw, ConsoleCommand)
        except BadMessage as exc:
            assert reply["error"] == exc.reply.model_dump(), reply
            continue
        # a bad request inside: the very ErrorReply a planner answers for these bytes
        payload = json.dumps(cmd.request).encode()
        session = open_client(stack["endpoint"])
        try:
            with pytest.raises(SubmitError) as bus:
                submit(session, payload)
        finally:
            session.close()
        assert reply["error"] == bus.value.reply.model_dump(), reply
        assert reply["problems"][0]["field"] == reply["error"]["field"]
    assert [r["error"]["code"] for r in replies[:7]] == [
        "invalid_json", "invalid_json", "invalid_request", "invalid_request", "invalid_request",
        "invalid_request", "payload_too_large"]
    assert replies[4]["error"]["field"] == "map.no_fly_zones.2.radius_m"
    assert replies[5]["error"]["field"] == "start"

    # a frame past the WebSocket limit closes that connection; a new one works
    closed = run_async(_ws_exchange(ws_url, ["x" * (5 * MAX_PAYLOAD_BYTES)]))
    assert closed[0][0] == "closed", closed
    again = run_async(_ws_exchange(ws_url, [json.dumps({"type": "map", "ref": 9, "seed": 3})]))
    assert again[0]["ok"] is True

    # uploads: oversized, bad GeoJSON, bad mission; then a good GeoJSON map
    from planners.geo import map_to_geojson
    from planners.scenarios import generate_map

    def post(body: bytes) -> tuple[int, dict[str, Any]]:
        r = urllib.request.Request(stack["console_url"] + "api/maps", data=body, method="POST",
                                   headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(r, timeout=20) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read())

    code, err = post(b" " * (2 * MAX_PAYLOAD_BYTES))
    assert code == 413 and err["code"] == "payload_too_large" and str(MAX_PAYLOAD_BYTES) in err[
        "message"]
    geo = map_to_geojson(generate_map(5))
    geo["features"][3]["properties"].pop("radius_m")
    code, err = post(json.dumps(geo).encode())
    assert code == 422 and err == {"schema_version": 1, "code": "invalid_request",
                                   "field": "features.3.properties.radius_m",
                                   "message": "missing", "mission_id": None}
    code, err = post(json.dumps(in_zone).encode())
    with pytest.raises(BadMessage) as local:
        decode(json.dumps(in_zone).encode(), MissionRequest)
    assert code == 422 and err == local.value.reply.model_dump()
    good = map_to_geojson(generate_map(5))
    code, doc = post(json.dumps(good).encode())
    assert code == 200 and doc["kind"] == "GeoJSON map"
    assert len(doc["map"]["no_fly_zones"]) == len(generate_map(5).no_fly_zones)

    with urllib.request.urlopen(stack["console_url"] + "healthz", timeout=5) as resp:
        health = json.loads(resp.read())
    assert health["ok"] and health["bus_connected"]
    assert health["counters"]["bad_commands"] >= 7 and health["counters"]["bad_uploads"] >= 3
