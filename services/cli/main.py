"""The ``skytether`` command line.

Each command group lives in its own module with a ``register(subparsers)`` function; handlers
return the process exit code. Only the module of the command being run is imported (the others
appear in ``--help`` from the table below), so a command starts without loading CasADi, SciPy or
MAVSDK unless it needs them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

COMMANDS: dict[str, tuple[str, str]] = {
    "mission": ("services.cli.mission_cmd", "validate a mission request or print the default one"),
    "map": ("services.cli.map_cmd", "generate, draw, export and import scenario maps"),
    "schema": ("services.cli.schema_cmd", "export the JSON Schema of every message and file"),
    "reproduce": ("services.cli.reproduce_cmd", "reproduce the paper's Figure 4 or Tables 3-4"),
    "longitudinal": (
        "services.cli.longitudinal_cmd",
        "GTM T-2 longitudinal control: trim, LQR vs MPC on the plant model",
    ),
    "plan": ("services.cli.plan_cmd", "fly one mission offline (planner + kinematic vehicle)"),
    "pareto": ("services.cli.plan_cmd", "flight time vs disconnection: weights, presets, envelope"),
    "router": ("services.cli.stack_cmd", "a Zenoh router (a Python session in router mode)"),
    "serve": (
        "services.cli.serve_cmd",
        "run one service: planner, vehicle, recorder, exporter or console",
    ),
    "up": ("services.cli.stack_cmd", "start router + services as local processes"),
    "down": ("services.cli.stack_cmd", "stop exactly what `up` started"),
    "submit": ("services.cli.stack_cmd", "submit a mission (and follow it with --wait)"),
    "status": ("services.cli.stack_cmd", "a mission's status, or the live services"),
    "abort": ("services.cli.stack_cmd", "abort a mission"),
    "demo": ("services.cli.stack_cmd", "the whole stack on the built-in default mission"),
    "health": ("services.cli.stack_cmd", "exit 0 when this host's service is live on the bus"),
    "audit": ("services.cli.audit_cmd", "audit an MCAP log: what a flight did, was it safe"),
    "export": (
        "services.cli.export_cmd",
        "export a plan to QGroundControl, Mission Planner or an autopilot (MAVSDK)",
    ),
}


class Parser(argparse.ArgumentParser):
    """A usage error is one line on stderr, exit code 2 (its subcommands' parsers too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser(load: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser with the modules of ``load`` (commands; default: all) fully registered."""
    parser = Parser(
        prog="skytether",
        description="Connectivity-aware mission planning for fixed-wing UAVs over Eclipse Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = set(COMMANDS) if load is None else set(load) & set(COMMANDS)
    modules = sorted({COMMANDS[c][0] for c in wanted})
    registered: set[str] = set()
    for name in modules:
        before = set(sub.choices)
        importlib.import_module(name).register(sub)
        registered |= set(sub.choices) - before
    for command, (_, helptext) in COMMANDS.items():
        if command not in registered:
            sub.add_parser(command, help=helptext)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in args_in if not a.startswith("-")), None)
    parser = build_parser([command] if command in COMMANDS else [])
    args = parser.parse_args(args_in)
    try:
        code = int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        code = 130
    return code


if __name__ == "__main__":
    sys.exit(main())
