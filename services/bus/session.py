"""Opening Zenoh sessions: clients of a router on loopback by default, multicast scouting off.

A client names one or more routers (``--connect A,B,C``: its nearest first, the others as
fall-backs): Zenoh connects to the first that answers and, when that router is lost, to the next
that does. A router names the other routers of its mesh (``--connect``) and keeps retrying each
of them, so a mesh forms in any start order and heals when a router comes back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENDPOINT_ENV = "SKYTETHER_ZENOH_CONNECT"
RETRY = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}
"""Reconnection back-off of clients and of a router's mesh links: 0.2 s doubling to 1 s."""


def split_endpoints(text: str | Sequence[str] | None) -> list[str]:
    """``"tcp/a:7447, tcp/b:7447"`` (or a list of such strings) as a list of endpoints."""
    if text is None:
        return []
    items = [text] if isinstance(text, str) else list(text)
    return [e.strip() for item in items for e in item.split(",") if e.strip()]


def default_endpoint() -> str:
    return os.environ.get(ENDPOINT_ENV, DEFAULT_ENDPOINT)


def _file_endpoints(conf: zenoh.Config, mode: str = "client") -> list[str]:
    raw = json.loads(conf.get_json("connect/endpoints") or "[]")
    if isinstance(raw, dict):  # per-mode form: {"client": [...], "router": [...]}
        raw = raw.get(mode) or []
    return [str(e) for e in raw]


def client_endpoints(
    connect: str | Sequence[str] | None, conf: zenoh.Config | None = None
) -> list[str]:
    """Where a client connects, first match wins: ``connect``, ``$SKYTETHER_ZENOH_CONNECT``, the
    config file's ``connect/endpoints``, the loopback default."""
    for candidate in (split_endpoints(connect), split_endpoints(os.environ.get(ENDPOINT_ENV))):
        if candidate:
            return candidate
    from_file = _file_endpoints(conf) if conf is not None else []
    return from_file or [DEFAULT_ENDPOINT]


def client_config(
    connect: str | Sequence[str] | None = None,
    config_file: str | Path | None = None,
    user: str | None = None,
    password: str | None = None,
) -> zenoh.Config:
    """A client-mode config; a config file, when given, is the base (credentials, TLS)."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    endpoints = client_endpoints(connect, conf)
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Keep retrying forever, at most 1 s apart: services must survive a router restart (or move
    # to the next router of the list) and be back within a few seconds.
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/retry", json.dumps(RETRY))
    if user is not None and password is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    return conf


def router_config(
    listen: str | Sequence[str],
    config_file: str | Path | None = None,
    connect: str | Sequence[str] | None = None,
) -> zenoh.Config:
    """A router: ``listen`` for clients and peers, ``connect`` to the other routers of a mesh
    (retried forever; a router's own address in the list is harmless)."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps(split_endpoints(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    peers = split_endpoints(connect)
    if peers:
        conf.insert_json5("connect/endpoints", json.dumps(peers))
    if peers or _file_endpoints(conf, "router"):
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/retry", json.dumps(RETRY))
    return conf


def connected(session: zenoh.Session) -> bool:
    """Whether the session has a router right now."""
    return any(True for _ in session.info.routers_zid())


def open_client(connect: str | Sequence[str] | None = None, **kwargs: Any) -> zenoh.Session:
    return zenoh.open(client_config(connect, **kwargs))


def open_router(
    listen: str | Sequence[str],
    config_file: str | Path | None = None,
    connect: str | Sequence[str] | None = None,
) -> zenoh.Session:
    return zenoh.open(router_config(listen, config_file, connect))
