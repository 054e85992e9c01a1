"""The console's bookkeeping (pure) and its command decoder under any input."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import ConsoleReply, MissionStatus, Plan, SolveStats, Telemetry
from services.console.state import ConsoleState, Track

from conftest import quick_mission


def tel(t: float, x: float, connected: bool, seq: int = 0, mode: str = "tracking") -> Telemetry:
    return Telemetry(vehicle_id="uav1", mission_id="m1", seq=seq, t_s=t, x_m=x, y_m=0.0,
                     heading_deg=0.0, roll_deg=0.0, airspeed_m_s=23.0, connected=connected,
                     mode=mode)  # type: ignore[arg-type]


def test_disconnection_so_far_is_the_trapezoid_of_the_link_flag() -> None:
    tr = Track("m1")
    for i, c in enumerate([True, True, False, False, True]):
        assert tr.add(tel(i * 0.05, i, c, i))
    # half of each changing interval plus the whole interval between two outage samples
    assert abs(tr.disconnected_s - 0.1) < 1e-12
    assert not tr.add(tel(0.1, 9, True, 9))  # stale: not appended
    assert len(tr.t) == 5
    assert tr.add(tel(0.3, 5, True, 5, mode="waiting")) and len(tr.t) == 5


def test_thinned_trail_keeps_every_link_change_and_the_newest_sample() -> None:
    tr = Track("m1")
    link = [(i // 37) % 2 == 0 for i in range(2000)]
    for i, c in enumerate(link):
        tr.add(tel(i * 0.05, float(i), c, i))
    rows = tr.trail(100)
    assert rows[-1][1] == 1999.0
    changes = {i for i in range(1, 2000) if link[i] != link[i - 1]}
    assert changes <= {int(r[1]) for r in rows}
    assert len(rows) <= 100 + len(changes) + 1


def _plan(seq: int, planner: str) -> Plan:
    return Plan(mission_id="m1", planner_id=planner, sequence=seq, valid_from_s=0.0, step_s=0.05,
                solve=SolveStats(status="ok", solve_ms=1.0))


def test_the_plan_shown_is_the_one_the_vehicle_flies() -> None:
    s = ConsoleState()
    assert s.on_plan(_plan(3, "p1"))
    assert s.on_plan(_plan(3, "p0"))  # same sequence, smaller planner id wins
    assert not s.on_plan(_plan(3, "p1"))
    assert not s.on_plan(_plan(2, "p0"))
    assert s.on_plan(_plan(4, "p9"))
    assert s.tracks["m1"].plan_key == (4, "p9")


def test_summary_and_forgetting_finished_missions() -> None:
    s = ConsoleState(keep_finished=2)
    for i in range(4):
        req = quick_mission(f"m{i}", f"uav{i}")
        s.on_request(req)  # type: ignore[arg-type]
        events = s.on_status(MissionStatus(mission_id=f"m{i}", state="completed",
                                           reason="arrived"))
        assert events[0]["mission"]["state"] == "completed"
        assert any(e["type"] == "log" and "arrived" in e["message"] for e in events)
    assert list(s.tracks) == ["m2", "m3"]
    live = quick_mission("live", "uavL")
    s.on_request(live)  # type: ignore[arg-type]
    s.on_telemetry(Telemetry(vehicle_id="uavL", mission_id="live", seq=1, t_s=1.0, x_m=50.0,
                             y_m=-650.0, heading_deg=45.0, roll_deg=0.0, airspeed_m_s=23.0,
                             connected=False))
    summary = s.tracks["live"].summary()
    target = live.target  # type: ignore[attr-defined]
    assert summary["distance_to_go_m"] == round(((target.x_m - 50) ** 2
                                                 + (target.y_m + 650) ** 2) ** 0.5, 1)
    assert summary["state"] == "unknown" and summary["has_request"]
    snap = s.snapshot()
    json.dumps(snap)  # JSON-ready
    assert [m["mission_id"] for m in snap["missions"]] == ["m2", "m3", "live"]


class _NoBus:
    """Stands in for the bus bridge: bad commands must be answered before reaching it."""

    def __getattr__(self, name: str) -> Any:
        raise AssertionError(f"bad input reached the bus bridge ({name})")


def _console() -> Any:
    from services.console.server import Console, ConsoleSettings

    c = Console(session=None, settings=ConsoleSettings())  # type: ignore[arg-type]
    c.bridge = _NoBus()  # type: ignore[assignment]
    return c


JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(raw=st.binary(max_size=200) | JSONISH.map(lambda v: json.dumps(v).encode()) | st.builds(
    lambda t, extra: json.dumps({"type": t, **extra}).encode(),
    st.sampled_from(["validate", "submit", "abort", "select", "launch"]),
    st.dictionaries(st.sampled_from(["ref", "request", "mission_id", "seed", "x"]), JSONISH,
                    max_size=3)))
def test_any_input_gets_a_reply_and_never_an_exception(raw: bytes) -> None:
    reply = asyncio.run(_console().command(raw))
    assert isinstance(reply, ConsoleReply)
    if not reply.ok:
        assert reply.error is not None and reply.error.code in (
            "invalid_json", "invalid_request", "schema_version", "payload_too_large",
            "unknown_mission")


def test_committed_foxglove_layout_is_fresh() -> None:
    from pathlib import Path

    from services.console.layout import layout_json

    path = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "skytether.json"
    assert path.read_text() == layout_json(), "run python -m services.console.layout"
    doc = json.loads(path.read_text())
    panels = {i["content"]["panelType"]: i["content"] for i in doc["content"]["items"]}
    assert set(panels) == {"Map", "Log"}
    assert panels["Log"]["config"]["topicToRender"] == "foxglove/log"


class _Socket:
    """Stands in for aiohttp's WebSocketResponse: records the frames a page would get."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []
        self.closed: int | None = None

    async def send_frame(self, data: bytes, _opcode: Any) -> None:
        self.frames.append(data)

    async def close(self, code: int, message: bytes) -> None:
        self.closed = code


def _received(frames: list[bytes]) -> list[Any]:
    out: list[Any] = []
    for f in frames:
        doc = json.loads(f)
        out += doc if isinstance(doc, list) else [doc]
    return out


EVENT = st.builds(lambda t, extra: {"type": t, **extra}, st.sampled_from(["telemetry", "log"]),
                  st.dictionaries(st.sampled_from(["x_m", "message", "xy"]), JSONISH,
                                  max_size=3))


@settings(max_examples=60, deadline=None)
@given(batches=st.lists(st.lists(EVENT, min_size=1, max_size=5), max_size=6))
def test_a_page_gets_every_published_event_in_order(batches: list[list[Any]]) -> None:
    from services.console.server import _Page

    async def go() -> list[bytes]:
        c = _console()
        sock = _Socket()
        page = _Page(sock)  # type: ignore[arg-type]
        c.pages.add(page)
        writer = asyncio.get_running_loop().create_task(page.writer())
        for events in batches:
            c.publish(events)
            await asyncio.sleep(0)
        await asyncio.sleep(0)
        page.stop()
        await writer
        return sock.frames

    frames = asyncio.run(go())
    assert _received(frames) == [json.loads(json.dumps(e)) for b in batches for e in b]
    assert len(frames) <= len(batches)  # what waits goes out together


def test_an_event_json_cannot_encode_still_reaches_the_page() -> None:
    from services.console.server import event_json

    ev = {"type": "log", "message": "lone \ud800 surrogate", "xy": [[1.5, -2.25]]}
    assert json.loads(event_json(ev)) == json.loads(json.dumps(ev))


def test_a_page_that_falls_behind_is_disconnected_not_waited_for() -> None:
    from services.console.server import SEND_QUEUE, _Page

    async def go() -> tuple[_Socket, bool, int]:
        c = _console()
        sock = _Socket()
        page = _Page(sock)  # type: ignore[arg-type]
        c.pages.add(page)
        for _ in range(SEND_QUEUE + 1):  # the writer never ran: nothing was sent
            c.publish([{"type": "log", "message": "x"}])
        await page.writer()
        return sock, page in c.pages, c.counters["pages_dropped"]

    sock, kept, dropped = asyncio.run(go())
    assert sock.closed == 1013 and not sock.frames and not kept and dropped == 1


def test_foxglove_gets_each_vehicles_newest_position_per_tick() -> None:
    from services.console.foxglove_live import FoxgloveLive, _Mission

    req = quick_mission("m1", "uav1")
    assert req.map.origin is not None
    live = FoxgloveLive("127.0.0.1", 0)
    live.missions["m1"] = _Mission(req, req.map.origin, "uav1")  # type: ignore[arg-type]
    live.on_events([{"type": "telemetry", "mission_id": "m1", "vehicle_id": "uav1",
                     "x_m": float(i), "y_m": 0.0, "heading_deg": 0.0} for i in range(3)]
                   + [{"type": "telemetry", "mission_id": "other", "vehicle_id": "uav9",
                       "x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0}])
    assert live.fixes == {"uav1": ("m1", 2.0, 0.0, 0.0)}
