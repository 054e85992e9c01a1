"""Helpers of the recorder and audit tests (no tests here): free ports, a recorder process,
and synthetic-but-physical flights (the paper's lateral model, eq. 29, flown by pure pursuit)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from planners.scenarios import default_mission
from schemas import (
    HorizonState,
    MissionRequest,
    MissionStatus,
    Plan,
    SolveStats,
    Telemetry,
)
from services.bus import keys
from services.recorder.core import Recorder
from simulator.lateral import LateralParams, LateralState, rk4_step

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_recorder(endpoint: str, out: Path, *extra: str, instance: str = "t1"
                   ) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "services.cli.main", "serve", "recorder", "--json",
         "--connect", endpoint, "--out", str(out), "--instance", instance, *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def wait_alive(session: object, instance: str, timeout_s: float = 20.0) -> None:
    """Until the recorder's liveliness token is visible (it subscribes before declaring it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        replies = list(session.liveliness().get(  # type: ignore[attr-defined]
            keys.alive("recorder", instance), timeout=1.0))
        if any(r.ok is not None for r in replies):
            return
        time.sleep(0.05)
    raise TimeoutError(f"recorder {instance} did not come up")


def stop_process(proc: subprocess.Popen[str], sig: int = signal.SIGTERM, timeout_s: float = 20.0
                 ) -> tuple[str, str]:
    """Signal the process by PID and collect its output; SIGKILL if it does not exit."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, sig)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    return out, err


def stats_of(stdout: str) -> dict[str, object]:
    return json.loads(stdout.strip().splitlines()[-1])


def safe_request(mission_id: str = "m1", vehicle_id: str = "uav1") -> MissionRequest:
    """The default mission with the no-fly zones near its straight start→target line removed."""
    req = default_mission(mission_id=mission_id, vehicle_id=vehicle_id)
    sx, sy, tx, ty = req.start.x_m, req.start.y_m, req.target.x_m, req.target.y_m
    L = math.hypot(tx - sx, ty - sy)

    def dist(zx: float, zy: float) -> float:
        u = max(0.0, min(1.0, ((zx - sx) * (tx - sx) + (zy - sy) * (ty - sy)) / L**2))
        return math.hypot(sx + u * (tx - sx) - zx, sy + u * (ty - sy) - zy)

    zones = [z for z in req.map.no_fly_zones if dist(z.x_m, z.y_m) > z.radius_m + 60.0]
    return req.model_copy(update={"map": req.map.model_copy(update={"no_fly_zones": zones})})


def flight_events(
    req: MissionRequest,
    *,
    dt_s: float = 0.05,
    plan_period_s: float = 0.25,
    plan_blackout_s: tuple[float, float] | None = None,
    roll_offset_deg: float = 0.0,
    heading_offset_deg: float = 0.0,
    drop_seq: set[int] | None = None,
    after_arrival_s: float = 2.0,
    max_time_s: float = 200.0,
    horizon_nodes: int = 20,
) -> Iterator[tuple[str, bytes, float]]:
    """(key, payload, mission time) of one flight: statuses, 20 Hz telemetry, plans.

    The aircraft follows eq. (29) (RK4) with φ_cmd from pure pursuit of the target; the plan
    horizon is the straight line ahead. ``roll_offset_deg`` biases φ_cmd past the bank limit
    clip (to produce a bound violation the audit must catch, via the recorded roll).
    """
    p = LateralParams(airspeed_m_s=req.vehicle.airspeed_m_s)
    s = LateralState(req.start.x_m, req.start.y_m, math.radians(req.start.heading_deg
                                                                   + heading_offset_deg))
    mid, vid = req.mission_id, req.vehicle_id
    for state in ("accepted", "planning", "flying"):
        yield keys.status(mid), MissionStatus(mission_id=mid, state=state).model_dump_json(
        ).encode(), 0.0
    t, seq, plan_seq, arrived_at, next_plan = 0.0, 0, 0, None, 0.0
    while t <= max_time_s:
        bearing = math.atan2(req.target.y_m - s.y_m, req.target.x_m - s.x_m)
        err = (bearing - s.psi_rad + math.pi) % (2 * math.pi) - math.pi
        phi_cmd = max(-p.bank_limit_rad, min(p.bank_limit_rad, 2.0 * err))
        dist = math.hypot(req.target.x_m - s.x_m, req.target.y_m - s.y_m)
        if arrived_at is None and dist <= req.planner.arrival_radius_m:
            arrived_at = t
        mode = "done" if arrived_at is not None else "tracking"
        blackout = plan_blackout_s is not None and plan_blackout_s[0] <= t < plan_blackout_s[1]
        if mode == "tracking" and t >= next_plan - 1e-9 and not blackout:
            horizon = [HorizonState(t_s=t + k * 0.05, x_m=s.x_m + k * 1.16 * math.cos(s.psi_rad),
                                    y_m=s.y_m + k * 1.16 * math.sin(s.psi_rad),
                                    heading_deg=math.degrees(s.psi_rad), roll_deg=0.0,
                                    roll_cmd_deg=0.0) for k in range(horizon_nodes)]
            plan = Plan(mission_id=mid, planner_id="p1", sequence=plan_seq, valid_from_s=t,
                        step_s=0.05, horizon=horizon,
                        solve=SolveStats(status="Solve_Succeeded", solve_ms=20.0 + plan_seq % 7,
                                         fallback=plan_seq % 10 == 9))
            yield keys.plan(mid), plan.model_dump_json().encode(), t
            plan_seq += 1
            next_plan = t + plan_period_s
        elif blackout:
            next_plan = t
        if drop_seq is None or seq not in drop_seq:
            tel = Telemetry(
                vehicle_id=vid, mission_id=mid, seq=seq, t_s=round(t, 6), x_m=s.x_m, y_m=s.y_m,
                heading_deg=math.degrees(s.psi_rad), roll_deg=math.degrees(s.phi_rad)
                + roll_offset_deg, airspeed_m_s=23.15 + 0.1 * math.sin(t),
                airspeed_ref_m_s=23.15, pitch_deg=1.0 + 0.2 * math.cos(t), pitch_ref_deg=1.0,
                connected=True, mode=mode, plan_sequence=max(plan_seq - 1, 0))
            yield keys.telemetry(vid), tel.model_dump_json().encode(), t
        seq += 1
        if arrived_at is not None and t - arrived_at >= after_arrival_s:
            break
        s = rk4_step(s, phi_cmd, dt_s, p)
        t = round(t + dt_s, 9)
    yield keys.status(mid), MissionStatus(mission_id=mid, state="completed", t_s=t
                                          ).model_dump_json().encode(), t


def write_log(out: Path, req: MissionRequest, events: Iterator[tuple[str, bytes, float]],
              **options: object) -> tuple[list[Path], Recorder]:
    """Record ``events`` with the real recorder (no bus) into ``out``; returns the files."""
    rec = Recorder(out, options.pop("max_mb", 512.0), "test", **options)  # type: ignore[arg-type]
    rec.learn_request(req)
    t0 = time.time_ns()
    for key, payload, t_s in events:
        rec.on_sample(key, payload, t0 + int(t_s * 1e9))
    stats = rec.close()
    return [Path(f) for f in stats.files], rec
