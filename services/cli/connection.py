"""The bus options of every command that opens a Zenoh session: one declaration, one reading.

``add_bus_options(parser, kind)`` declares ``--connect`` and ``--config`` (a router also
``--listen``) with the help of that kind of process; :func:`bus_options` (clients) and
:func:`router_options` (routers) turn the parsed arguments into the typed endpoints and config
file the session is opened with (:mod:`services.bus.session`), or raise :class:`CliError` with one
line naming the option.

A client's ``--connect`` lists routers, the nearest first and the others as fall-backs; a
router's ``--connect`` lists the *other* routers of its mesh, retried forever.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from services.bus.session import DEFAULT_ENDPOINT, ENDPOINT_ENV, split_endpoints
from services.cli.common import CliError

Kind = Literal["service", "client", "probe", "router"]
"""``service``: ``serve NAME``; ``client``: submit, status, abort (the local stack's routers
first); ``probe``: ``health`` (a router probes itself); ``router``: ``router``."""

_ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/\S+$")
"""A Zenoh endpoint ``PROTOCOL/ADDRESS`` (tcp/host:port, tls/…, udp/…, quic/…, ws/…)."""

_CHAIN = (f"${ENDPOINT_ENV}, the config file's connect/endpoints, or {DEFAULT_ENDPOINT}")
_CONNECT_HELP: dict[Kind, str] = {
    "service": "router endpoints, comma-separated: the nearest first, the others as fall-backs "
               f"(default {_CHAIN})",
    "client": "router endpoints, comma-separated: the nearest first, the others as fall-backs "
              f"(default the routers of the local `skytether up` stack, else {_CHAIN})",
    "probe": "router endpoints, comma-separated (default for ROLE router: "
             f"{DEFAULT_ENDPOINT}, the router on this host; for a service: {_CHAIN})",
    "router": "the OTHER routers of this router's mesh, comma-separated endpoints, each retried "
              "until it answers, so a mesh forms in any start order (default none: a lone "
              "router). Not a client's router list: clients name routers with `serve --connect`",
}
_CONFIG_HELP: dict[Kind, str] = {
    "service": "Zenoh config file (json5) for the session: credentials, TLS; --connect "
               "overrides its connect/endpoints",
    "client": "Zenoh config file (json5) for the session, e.g. with credentials",
    "probe": "Zenoh config file (json5) with the probe's credentials",
    "router": "Zenoh router config file (json5): users, access control, TLS",
}


@dataclass(frozen=True)
class BusOptions:
    """Where a client session meets the bus.

    ``connect`` are the routers given (the nearest first); empty means the default chain of
    :func:`services.bus.session.client_endpoints`. ``config_file`` is the Zenoh config the
    session starts from (credentials, TLS), or None."""

    connect: tuple[str, ...] = ()
    config_file: str | None = None

    @property
    def endpoints(self) -> list[str] | None:
        """``connect`` as :func:`services.bus.session.open_client` takes it (None: the chain)."""
        return list(self.connect) or None


@dataclass(frozen=True)
class RouterOptions:
    """A router: the endpoints it listens on, the other routers of its mesh, its config file."""

    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    peers: tuple[str, ...] = ()
    config_file: str | None = None


def add_bus_options(parser: argparse.ArgumentParser, kind: Kind) -> None:
    """``--connect`` and ``--config`` (a router also ``--listen``) with the help of ``kind``."""
    if kind == "router":
        parser.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="EP[,EP…]",
                            help=f"endpoints to listen on for clients and the mesh's routers "
                                 f"(default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", metavar="EP[,EP…]", help=_CONNECT_HELP[kind])
    parser.add_argument("--config", metavar="FILE", help=_CONFIG_HELP[kind])


def _endpoints(option: str, text: str | None) -> tuple[str, ...]:
    items = split_endpoints(text)
    if text is not None and not items:
        raise CliError(f"{option}: no endpoint given")
    for e in items:
        if not _ENDPOINT.match(e):
            raise CliError(f"{option}: {e!r} is not a Zenoh endpoint "
                           f"(PROTOCOL/ADDRESS, e.g. {DEFAULT_ENDPOINT})")
    return tuple(items)


def _config_file(path: str | None) -> str | None:
    """The config file, checked now: a missing or malformed one is one line, not a traceback."""
    if path is None:
        return None
    if not Path(path).is_file():
        raise CliError(f"--config: {path}: no such file")
    import zenoh

    try:
        zenoh.Config.from_file(path)
    except Exception as exc:  # zenoh raises ZError (untyped) for every unreadable config
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CliError(f"--config: {path}: not a Zenoh config: {first}") from None
    return path


def bus_options(
    args: argparse.Namespace,
    default: Sequence[str] | Callable[[], Sequence[str]] = (),
) -> BusOptions:
    """The client session's endpoints and config file from ``args``: ``--connect`` when given,
    else ``default`` (a callable is asked only then), else the default chain."""
    connect = _endpoints("--connect", args.connect)
    if not connect:
        connect = tuple(default() if callable(default) else default)
    return BusOptions(connect=connect, config_file=_config_file(args.config))


def router_options(args: argparse.Namespace) -> RouterOptions:
    """A router's listen endpoints, mesh peers and config file from ``args``."""
    listen = _endpoints("--listen", args.listen)
    return RouterOptions(listen=listen or (DEFAULT_ENDPOINT,),
                         peers=_endpoints("--connect", args.connect),
                         config_file=_config_file(args.config))
