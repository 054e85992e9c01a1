"""The local stack: a Zenoh router and the services as separate processes on loopback.

``up`` writes what it started to ``./.skytether/stack.json``; ``down`` stops exactly those PIDs.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

STATE_DIR = Path(".skytether")
STACK_FILE = STATE_DIR / "stack.json"


@dataclass
class Proc:
    role: str
    instance: str
    pid: int
    log: str


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_is_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def wait_for_port(port: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"router did not listen on port {port} within {timeout_s:g} s")


def skytether_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli.main", *args]


def spawn(role: str, instance: str, args: list[str], log_dir: Path) -> Proc:
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{instance}.log"
    with open(log_path, "ab") as log:
        p = subprocess.Popen(
            skytether_cmd(*args),
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    return Proc(role=role, instance=instance, pid=p.pid, log=str(log_path))


def wait_alive(endpoint: str, expected: dict[str, int], timeout_s: float = 60.0) -> dict[str, int]:
    """Wait until the liveliness tokens of ``expected`` (role → count) are all on the bus."""
    from services.bus import keys
    from services.bus.session import open_client

    session = open_client(endpoint)
    try:
        deadline = time.monotonic() + timeout_s
        seen: dict[str, int] = {}
        while time.monotonic() < deadline:
            seen = {}
            for reply in session.liveliness().get(keys.ALIVE_ANY, timeout=1.0):
                who = keys.alive_of(reply.ok.key_expr) if reply.ok is not None else None
                if who is not None:
                    seen[who[0]] = seen.get(who[0], 0) + 1
            if all(seen.get(r, 0) >= n for r, n in expected.items()):
                return seen
            time.sleep(0.2)
        raise TimeoutError(
            f"services not ready within {timeout_s:g} s: expected {expected}, saw {seen}"
        )
    finally:
        session.close()


def up(
    *,
    planners: int = 1,
    speed: float = 1.0,
    port: int | None = None,
    recorder: bool = True,
    out_dir: Path = Path("out"),
    model: str = "gtm",
    workers: int | None = None,
    state_dir: Path = STATE_DIR,
    console: str | None = None,
    routers: int = 1,
) -> dict[str, Any]:
    """Start routers (one, or a full mesh of ``routers``), planners, vehicle fleet (and
    recorder, and the web console on ``console`` = ``HOST:PORT``); return the stack description.
    In a mesh, planner i sits at router i mod N, the fleet at the last router, the recorder and
    console at the first; each service lists the other routers as fall-backs."""
    from services.bus.mesh import mesh, nearest_first

    stack_file = state_dir / "stack.json"
    if stack_file.exists():
        raise RuntimeError(f"a stack is already up ({stack_file}); run `skytether down` first")
    if routers < 1:
        raise ValueError("--routers: at least 1")
    if port is None:
        port = 7447 if port_is_free(7447) else free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    specs = mesh([endpoint] + [f"tcp/127.0.0.1:{free_port()}" for _ in range(routers - 1)],
                 layout="full")
    log_dir = state_dir / "logs"
    procs = []
    for i, spec in enumerate(specs):
        args = ["router", "--listen", spec.endpoint]
        if spec.peers:
            args += ["--connect", ",".join(spec.peers)]
        procs.append(spawn("router", "router" if i == 0 else f"router-{i}", args, log_dir))
    near = [",".join(nearest_first(specs, i)) for i in range(routers)]
    stack: dict[str, Any] = {"endpoint": endpoint, "started_unix_s": time.time(),
                             "processes": procs, "routers": [s.endpoint for s in specs]}
    try:
        for spec in specs:
            wait_for_port(int(spec.endpoint.rsplit(":", 1)[1]))
        for i in range(planners):
            args = ["serve", "planner", "--connect", near[i % routers], "--instance",
                    f"planner-{i}", "--speed-prior", str(speed)]
            if workers is not None:
                args += ["--workers", str(workers)]
            procs.append(spawn("planner", f"planner-{i}", args, log_dir))
        procs.append(
            spawn(
                "vehicle",
                "vehicle-0",
                [
                    "serve",
                    "vehicle",
                    "--connect",
                    near[-1],
                    "--instance",
                    "vehicle-0",
                    "--speed",
                    str(speed),
                    "--model",
                    model,
                ],
                log_dir,
            )
        )
        expected = {"planner": planners, "vehicle": 1}
        if recorder:
            procs.append(
                spawn(
                    "recorder",
                    "recorder-0",
                    [
                        "serve",
                        "recorder",
                        "--connect",
                        near[0],
                        "--instance",
                        "recorder-0",
                        "--out",
                        str(out_dir),
                    ],
                    log_dir,
                )
            )
            expected["recorder"] = 1
        if console is not None:
            stack.update(_console_addresses(console))
            procs.append(
                spawn(
                    "console",
                    "console-0",
                    ["serve", "console", "--connect", near[0], "--instance", "console-0",
                     "--listen", stack["console_listen"], "--foxglove", stack["foxglove_listen"]],
                    log_dir,
                )
            )
            expected["console"] = 1
        _write(stack_file, stack)
        wait_alive(endpoint, expected)
    except BaseException:
        down(state_dir=state_dir, procs=procs)
        raise
    return stack


def _console_addresses(listen: str) -> dict[str, str]:
    """The console's page and Foxglove addresses: the given port (a free one when it is taken
    or 0), the Foxglove server on 8765 (or a free port; always a free one when the page's port
    is 0, as tests ask, so that stacks started side by side never race for 8765)."""
    host, _, port_text = listen.rpartition(":")
    host = host or "127.0.0.1"
    port = int(port_text or 8080)
    any_port = port == 0
    if any_port or not port_is_free(port):
        port = free_port()
    fox = 8765 if not any_port and port_is_free(8765) else free_port()
    return {
        "console_listen": f"{host}:{port}",
        "foxglove_listen": f"{host}:{fox}",
        "console_url": f"http://{host}:{port}/",
        "foxglove_url": f"ws://{host}:{fox}",
    }


def _write(stack_file: Path, stack: dict[str, Any]) -> None:
    stack_file.parent.mkdir(parents=True, exist_ok=True)
    doc = dict(stack, processes=[asdict(p) for p in stack["processes"]])
    stack_file.write_text(json.dumps(doc, indent=2) + "\n")


def read_stack(state_dir: Path = STATE_DIR) -> dict[str, Any] | None:
    f = state_dir / "stack.json"
    return json.loads(f.read_text()) if f.exists() else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child of ours is not alive
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


def _signal(pid: int, sig: int) -> None:
    """Signal the process group the stack started (the process alone if it has none)."""
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def stop_pids(pids: list[int], timeout_s: float = 8.0) -> list[int]:
    """SIGTERM each (its process group), wait, SIGKILL the survivors. Returns those killed."""
    for pid in pids:
        _signal(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    killed = [pid for pid in pids if _alive(pid)]
    for pid in killed:
        _signal(pid, signal.SIGKILL)
    return killed


def down(*, state_dir: Path = STATE_DIR, procs: list[Proc] | None = None) -> list[dict[str, Any]]:
    """Stop exactly the processes of the stack file (services first, the router last)."""
    if procs is None:
        stack = read_stack(state_dir)
        if stack is None:
            return []
        plist = [Proc(**p) for p in stack["processes"]]
    else:
        plist = list(procs)
    services = [p for p in plist if p.role != "router"]
    routers = [p for p in plist if p.role == "router"]
    stop_pids([p.pid for p in services])
    stop_pids([p.pid for p in routers])
    (state_dir / "stack.json").unlink(missing_ok=True)
    return [asdict(p) for p in plist]
