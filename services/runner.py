"""Running a service process: logging, signals, and closing the Zenoh session on every exit."""

from __future__ import annotations

import logging
import os
import secrets
import signal
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from services.bus.session import open_client, open_router, split_endpoints


def setup_logging(role: str, level: str | None = None) -> None:
    logging.basicConfig(
        level=(level or os.environ.get("SKYTETHER_LOG", "INFO")).upper(),
        format=f"%(asctime)s {role} %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def stop_event_on_signals() -> threading.Event:
    stop = threading.Event()

    def handler(signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return stop


def default_instance(role: str) -> str:
    """``role-host-pid-xxxx``: unique per process start. A container restarted in place keeps its
    host name and often its pid (1); the random tail keeps the restarted process from being
    taken for the one that died (its successors have already taken its missions over)."""
    return f"{role}-{socket.gethostname().split('.')[0]}-{os.getpid()}-{secrets.token_hex(2)}"


def serve_forever(
    role: str,
    connect: Sequence[str] | None,
    config_file: str | None,
    build: Callable[[zenoh.Session, threading.Event], Callable[[], None] | None],
) -> int:
    """Open a client session, start the service ``build`` returns, wait for SIGTERM/SIGINT (or
    the service setting the event itself).

    ``build`` starts the service and returns its stop function (or None when it runs until the
    event is set). The session is closed on every path out. Exit code 0, or 1 when the stop
    function raised (a service that failed while it ran says so there).
    """
    setup_logging(role)
    stop = stop_event_on_signals()
    session = open_client(connect, config_file=config_file)
    stopper: Callable[[], None] | None = None
    code = 0
    try:
        stopper = build(session, stop)
        print(f"{role} ready", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        if stopper is not None:
            try:
                stopper()
            except Exception as exc:
                logging.getLogger("skytether").error("%s: %s", role, exc)
                code = 1
        session.close()
    return code


def run_router(
    listen: str | Sequence[str],
    config_file: str | None,
    connect: str | Sequence[str] | None = None,
) -> int:
    """A Zenoh router: a Python session in router mode (zenohd's role), until SIGTERM; with
    ``connect``, a member of a mesh with those routers."""
    setup_logging("router")
    stop = stop_event_on_signals()
    session = open_router(listen, config_file, connect)
    try:
        peers = ",".join(split_endpoints(connect))
        mesh = f", mesh peers {peers}" if peers else ""
        print(f"router {session.info.zid()} listening on {','.join(split_endpoints(listen))}"
              f"{mesh}", file=sys.stderr,
              flush=True)
        while not stop.wait(0.5):
            pass
        return 0
    finally:
        session.close()
