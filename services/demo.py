"""``skytether demo``: the whole product on the built-in default mission, in one command."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from planners.scenarios import default_mission
from schemas import Telemetry
from services.bus.session import open_client
from services.follow import follow
from services.stack import down, up


def link_segments(tel: list[Telemetry]) -> list[tuple[list[float], list[float], dict[str, Any]]]:
    """The flown path split where the link changes: blue connected, red dashed outage."""
    out: list[tuple[list[float], list[float], dict[str, Any]]] = []
    labelled: set[bool] = set()
    i = 0
    while i < len(tel):
        j = i
        while j + 1 < len(tel) and tel[j + 1].connected == tel[i].connected:
            j += 1
        seg = tel[i : min(j + 2, len(tel))]  # overlap one sample so segments join
        ok = tel[i].connected
        style: dict[str, Any] = (
            {"color": "tab:blue", "lw": 2} if ok else {"color": "tab:red", "lw": 2, "ls": "--"}
        )
        if ok not in labelled:
            style["label"] = "connected" if ok else "no link"
            labelled.add(ok)
        out.append(([t.x_m for t in seg], [t.y_m for t in seg], style))
        i = j + 1
    return out


def run_demo(
    *, out_dir: Path, speed: float = 1.0, as_json: bool = False, model: str = "gtm",
    console: str | None = None, linger: bool = False,
) -> int:
    """Start the stack (with the web console on ``console``), fly the default mission, write the
    MCAP log and a PNG, stop the stack; with ``linger`` the stack (and the page showing the
    finished mission) stays up until Ctrl-C."""
    from services.plots import draw_map

    out_dir.mkdir(parents=True, exist_ok=True)
    request = default_mission(mission_id=f"demo-{int(time.time())}")
    started = time.monotonic()
    before = set(out_dir.glob("**/*.mcap"))
    stack = up(speed=speed, out_dir=out_dir, model=model, console=console)
    if not as_json:
        print(
            f"stack up on {stack['endpoint']} ({', '.join(p.instance for p in stack['processes'])})"
        )
        if stack.get("console_url"):
            print(f"watch it live: {stack['console_url']}  (Foxglove: {stack['foxglove_url']})",
                  flush=True)
        print(f"mission {request.mission_id}: default map (seed 7), W_o1=0.1 W_o2=0.9, no wind")
    session = open_client(stack["endpoint"])
    code = 1
    try:
        from services.client import MissionFollower

        tracker = MissionFollower(session, request)
        code = follow(
            session,
            request,
            as_json=as_json,
            timeout_s=request.planner.time_limit_s * 1.5 / speed + 60,
        )
        tel = tracker.telemetry
        tracker.close()
        if linger and stack.get("console_url"):
            print(f"the console keeps showing the mission at {stack['console_url']}; "
                  "Ctrl-C stops the stack", flush=True)
            try:
                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                pass
    finally:
        session.close()
        down()
    png = out_dir / "demo_path.png"
    draw_map(
        request.map,
        png,
        start=request.start,
        target=request.target,
        wind=request.wind,
        paths=link_segments([t for t in tel if t.mode != "waiting"]),
        title=f"{request.mission_id}: flown path (red dashed: no link)",
    )
    logs = sorted(set(out_dir.glob("**/*.mcap")) - before)
    wall = time.monotonic() - started
    if as_json:
        print(
            json.dumps(
                {
                    "png": str(png),
                    "mcap": [str(p) for p in logs],
                    "wall_s": round(wall, 1),
                    "exit_code": code,
                    "console": stack.get("console_url"),
                }
            )
        )
    else:
        print(f"flown path: {png}")
        print("MCAP log: " + (", ".join(str(p) for p in logs) or "none written"))
        print(f"demo took {wall:.1f} s wall")
    return code
