"""Shared fixtures: free loopback ports, an in-process Zenoh router, service processes by PID."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from hypothesis import settings

if TYPE_CHECKING:
    from schemas import Plan

ROOT = Path(__file__).resolve().parents[1]

# Property tests draw the same examples on every run and machine (a failure is reproducible, and
# CI does not turn up a new one by chance); HYPOTHESIS_PROFILE=explore draws fresh ones.
# No per-example deadline: with 4 test workers on 2 shared cores an example's time says nothing
# (speed is measured in benchmarks/).
settings.register_profile("repeatable", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("explore", derandomize=False, print_blob=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

# Modules that fly missions through real services go first: the workers then end on the short
# pure tests, and the suite's wall time is not a long end-to-end flight started last. Modules stay
# contiguous, so a module-scoped fixture is built once per worker that runs the module.
END_TO_END_FIXTURES = frozenset({"services", "router_endpoint"})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    end_to_end = {item.module.__name__ for item in items
                  if isinstance(item, pytest.Function)
                  and END_TO_END_FIXTURES & set(item.fixturenames)}
    items.sort(key=lambda item: 0 if isinstance(item, pytest.Function)
               and item.module.__name__ in end_to_end else 1)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """A Python Zenoh session in router mode on a free loopback port."""
    from services.bus.session import open_router

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_router(endpoint)
    try:
        yield endpoint
    finally:
        session.close()


class ServiceProcess:
    """A ``skytether`` subprocess in its own process group, stopped by PID."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.args = args
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.cli.main", *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=ROOT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if " ready" in self.log() or "listening on" in self.log():
                return
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.args[:2]} exited {self.proc.returncode}:\n{self.log()}")
            time.sleep(0.05)
        raise TimeoutError(f"{self.args[:2]} not ready in {timeout_s} s:\n{self.log()}")

    def kill(self, sig: int = signal.SIGKILL) -> None:
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout_s: float = 10.0) -> int | None:
        if self.proc.poll() is None:
            self.kill(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.kill(signal.SIGKILL)
                self.proc.wait(5)
        self.kill(signal.SIGKILL)  # any worker left in the group
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def services(tmp_path: Path) -> Iterator[list[ServiceProcess]]:
    """Start with ``start(services, args)``; every process is stopped by PID at the end."""
    procs: list[ServiceProcess] = []
    yield procs
    for p in reversed(procs):
        p.stop()


def start(
    procs: list[ServiceProcess], tmp_path: Path, *args: str, wait: bool = True
) -> ServiceProcess:
    name = "-".join(a for a in args[:2] if not a.startswith("-"))
    p = ServiceProcess(list(args), tmp_path / f"{name}-{len(procs)}.log")
    procs.append(p)
    if wait:
        p.wait_ready()
    return p


class Collector:
    """Thread-safe list of decoded samples from a Zenoh subscription."""

    def __init__(self) -> None:
        self.items: list[object] = []
        self.lock = threading.Lock()
        self.event = threading.Event()

    def add(self, item: object) -> None:
        with self.lock:
            self.items.append(item)
        self.event.set()

    def snapshot(self) -> list[object]:
        with self.lock:
            return list(self.items)


def quick_mission(
    mission_id: str,
    vehicle_id: str,
    target: tuple[float, float] = (380.0, -300.0),
    **updates: object,
) -> object:
    """A short mission (~480 m, ~21 s) on the default map, for bus tests."""
    from planners.scenarios import default_mission
    from schemas import MissionRequest, Point2

    req = default_mission(mission_id=mission_id, vehicle_id=vehicle_id)
    doc = req.model_dump()
    doc["target"] = Point2(x_m=target[0], y_m=target[1]).model_dump()
    doc.update(updates)
    return MissionRequest.model_validate(doc)


def start_planner_and_vehicle(
    procs: list[ServiceProcess],
    tmp_path: Path,
    endpoint: str,
    *,
    speed: float = 2.0,
    model: str = "kinematic",
    planner_args: tuple[str, ...] = (),
) -> tuple[ServiceProcess, ServiceProcess]:
    """The two services every mission needs: planner ``p0`` and vehicle fleet ``v0``."""
    planner = start(
        procs,
        tmp_path,
        "serve",
        "planner",
        "--connect",
        endpoint,
        "--instance",
        "p0",
        *planner_args,
    )
    vehicle = start_vehicle(procs, tmp_path, endpoint, speed=speed, model=model)
    return planner, vehicle


def assert_outside_zones(req: object, tel: list[object]) -> None:
    """Every telemetry sample is outside every no-fly zone inflated by r_uav (eq. 50)."""
    import math

    r_uav = req.vehicle.safety_radius_m  # type: ignore[attr-defined]
    for t in tel:
        for z in req.map.no_fly_zones:  # type: ignore[attr-defined]
            d = math.hypot(t.x_m - z.x_m, t.y_m - z.y_m)  # type: ignore[attr-defined]
            assert d > z.radius_m + r_uav, f"t={t.t_s}: inside {z.id}"  # type: ignore[attr-defined]


def start_vehicle(
    procs: list[ServiceProcess],
    tmp_path: Path,
    endpoint: str,
    *,
    speed: float = 2.0,
    model: str = "kinematic",
    instance: str = "v0",
) -> ServiceProcess:
    """The simulated vehicle fleet as a process."""
    return start(
        procs,
        tmp_path,
        "serve",
        "vehicle",
        "--connect",
        endpoint,
        "--instance",
        instance,
        "--speed",
        str(speed),
        "--model",
        model,
    )


def straight_plan(req: object, seq: int, t0: float, seconds: float = 30.0) -> Plan:
    """A straight-ahead plan from the start pose of ``req`` (the test acting as a planner)."""
    from schemas import HorizonState, Plan, SolveStats

    s = req.start  # type: ignore[attr-defined]
    psi = math.radians(s.heading_deg)
    v = 23.15
    nodes = [
        HorizonState(
            t_s=t0 + k * 0.25,
            x_m=s.x_m + v * math.cos(psi) * k * 0.25,
            y_m=s.y_m + v * math.sin(psi) * k * 0.25,
            heading_deg=s.heading_deg,
            roll_deg=0.0,
            roll_cmd_deg=0.0,
        )
        for k in range(int(seconds / 0.25))
    ]
    return Plan(
        mission_id=req.mission_id,
        planner_id="test",
        sequence=seq,  # type: ignore[attr-defined]
        valid_from_s=t0,
        step_s=0.25,
        horizon=nodes,
        solve=SolveStats(status="test", solve_ms=0.0),
    )
