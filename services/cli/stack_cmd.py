"""``skytether router | up | down | submit | status | abort | health | demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import zenoh

from services.bus.session import DEFAULT_ENDPOINT
from services.cli.common import CliError, handles_errors, load_model, print_json
from services.cli.connection import BusOptions, add_bus_options, bus_options, router_options
from services.cli.serve_cmd import SERVICES
from services.follow import follow
from services.runner import run_router


@handles_errors
def _router(args: argparse.Namespace) -> int:
    opts = router_options(args)
    return run_router(opts.listen, opts.config_file, opts.peers)


@handles_errors
def _up(args: argparse.Namespace) -> int:
    from services.stack import up

    try:
        stack = up(
            planners=args.planners,
            speed=args.speed,
            port=args.port,
            recorder=not args.no_recorder,
            out_dir=Path(args.out),
            model=args.model,
            console=None if args.console == "off" else args.console,
            routers=args.routers,
        )
    except (RuntimeError, TimeoutError, ValueError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print_json(
            {"endpoint": stack["endpoint"], "routers": stack["routers"],
             "console": stack.get("console_url"),
             "foxglove": stack.get("foxglove_url"),
             "processes": [p.__dict__ for p in stack["processes"]]}
        )
    else:
        print(f"stack up on {stack['endpoint']}:")
        for p in stack["processes"]:
            print(f"  {p.role:9s} {p.instance:12s} pid {p.pid}  log {p.log}")
        if stack.get("console_url"):
            print(f"console: {stack['console_url']}  (Foxglove: {stack['foxglove_url']})")
        print("stop it with `skytether down`")
    return 0


@handles_errors
def _down(args: argparse.Namespace) -> int:
    from services.stack import down

    stopped = down()
    if args.json:
        print_json({"stopped": stopped})
    elif not stopped:
        print("no stack is up")
    else:
        print(
            f"stopped {len(stopped)} processes: "
            + ", ".join(f"{p['instance']} ({p['pid']})" for p in stopped)
        )
    return 0


def _stack_routers() -> list[str]:
    """The routers of the local ``skytether up`` stack, or none."""
    from services.stack import read_stack

    stack = read_stack()
    return list(stack.get("routers") or [stack["endpoint"]]) if stack else []


def _client_bus(args: argparse.Namespace) -> BusOptions:
    """--connect, else the local stack's routers, else the default chain."""
    return bus_options(args, default=_stack_routers)


@handles_errors
def _submit(args: argparse.Namespace) -> int:
    from schemas import MissionRequest
    from services.bus.session import open_client
    from services.client import SubmitError

    request = load_model(args.file, MissionRequest)
    bus = _client_bus(args)
    session = open_client(bus.endpoints, config_file=bus.config_file)
    try:
        if args.wait:
            return follow(session, request, as_json=args.json, timeout_s=args.timeout)
        return _submit_once(session, request, args.json)
    except SubmitError as exc:
        raise CliError(str(exc)) from None
    except TimeoutError as exc:
        raise CliError(str(exc)) from None
    finally:
        session.close()


def _submit_once(session: zenoh.Session, request: Any, as_json: bool) -> int:
    from services.client import submit_request

    status = submit_request(session, request)
    if as_json:
        print_json(status)
    else:
        print(f"{status.mission_id}: {status.state} by {status.planner_id}")
    return 0


@handles_errors
def _status(args: argparse.Namespace) -> int:
    from services.bus.session import open_client
    from services.client import SubmitError, fetch_record

    bus = _client_bus(args)
    session = open_client(bus.endpoints, config_file=bus.config_file)
    try:
        if args.mission_id:
            try:
                rec = fetch_record(session, args.mission_id)
            except (SubmitError, TimeoutError) as exc:
                raise CliError(str(exc)) from None
            if args.json:
                print_json(
                    {
                        "mission_id": rec.status.mission_id,
                        "state": rec.status.state,
                        "reason": rec.status.reason,
                        "planner_id": rec.status.planner_id,
                        "t_s": rec.status.t_s,
                        "last_plan_sequence": rec.last_plan.sequence if rec.last_plan else None,
                        "metrics": rec.status.metrics.model_dump() if rec.status.metrics else None,
                    }
                )
            else:
                print(
                    f"{rec.status.mission_id}: {rec.status.state} at t={rec.status.t_s:.1f} s "
                    f"(planner {rec.status.planner_id}"
                    f"{', plan #' + str(rec.last_plan.sequence) if rec.last_plan else ''})"
                    f"{' - ' + rec.status.reason if rec.status.reason else ''}"
                )
            return 0
        from services.bus import keys

        alive: dict[str, list[str]] = {}
        for reply in session.liveliness().get(keys.ALIVE_ANY, timeout=1.5):
            who = keys.alive_of(reply.ok.key_expr) if reply.ok is not None else None
            if who is not None:
                alive.setdefault(who[0], []).append(who[1])
        if args.json:
            print_json({"alive": alive})
        else:
            if not alive:
                print("no services are alive on the bus")
            for role, names in sorted(alive.items()):
                print(f"{role:9s} {', '.join(sorted(names))}")
        return 0
    finally:
        session.close()


def _health(args: argparse.Namespace) -> int:
    """Exit 0 when the bus shows this host's service of ``role`` (for container probes): a
    router accepts an authenticated session; a service's liveliness token is on the bus."""
    import socket
    import time

    import zenoh

    from services.bus.session import client_config, connected

    role = args.role
    try:
        bus = bus_options(args, default=[DEFAULT_ENDPOINT] if role == "router" else [])
    except CliError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    prefix = args.instance_prefix or f"{role}-{socket.gethostname().split('.')[0]}-"
    conf = client_config(bus.endpoints, config_file=bus.config_file)
    conf.insert_json5("connect/timeout_ms", str(max(1, int(args.timeout * 1000))))
    conf.insert_json5("connect/exit_on_failure", "true")  # a probe fails, it does not wait
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        print(f"unhealthy: no session: {exc}", file=sys.stderr)
        return 1
    try:
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            if role == "router":
                if connected(session):
                    print("healthy: the router accepts sessions")
                    return 0
            else:
                from services.bus import keys

                for reply in session.liveliness().get(keys.alive(role, "*"), timeout=1.0):
                    who = keys.alive_of(reply.ok.key_expr) if reply.ok is not None else None
                    if who is not None:
                        name = who[1]
                        if name.startswith(prefix):
                            print(f"healthy: {role} {name} is live on the bus")
                            return 0
            time.sleep(0.1)
        print(f"unhealthy: no {role} {prefix}* on the bus within {args.timeout:g} s",
              file=sys.stderr)
        return 1
    finally:
        session.close()


@handles_errors
def _abort(args: argparse.Namespace) -> int:
    from services.bus.session import open_client
    from services.client import SubmitError, abort

    bus = _client_bus(args)
    session = open_client(bus.endpoints, config_file=bus.config_file)
    try:
        st = abort(session, args.mission_id)
    except (SubmitError, TimeoutError) as exc:
        raise CliError(str(exc)) from None
    finally:
        session.close()
    if args.json:
        print_json(st)
    else:
        print(f"{st.mission_id}: {st.state}")
    return 0


@handles_errors
def _demo(args: argparse.Namespace) -> int:
    from services.demo import run_demo

    console = None if args.console == "off" else args.console
    return run_demo(out_dir=Path(args.out), speed=args.speed, as_json=args.json, model=args.model,
                    console=console, linger=console is not None and sys.stdin.isatty())


def register(sub: Any) -> None:
    r = sub.add_parser("router", help="a Zenoh router (a Python session in router mode)",
                       description="A Zenoh router; --connect names the other routers of its "
                                   "mesh, not routers to be a client of.")
    add_bus_options(r, "router")
    r.set_defaults(func=_router)

    u = sub.add_parser("up", help="start router + services as local processes")
    u.add_argument("--planners", type=int, default=1, help="planner replicas")
    u.add_argument("--routers", type=int, default=1,
                   help="routers: one, or a mesh of N with the services spread over them")
    u.add_argument("--speed", type=float, default=1.0, help="vehicle: ×real time")
    u.add_argument("--port", type=int, help="router port (default 7447, or a free one)")
    u.add_argument("--model", choices=("gtm", "kinematic"), default="gtm")
    u.add_argument("--out", default="out", help="recorder output folder")
    u.add_argument("--no-recorder", action="store_true", help="do not start the recorder")
    u.add_argument("--console", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="web console address (a free port if taken), or off")
    u.add_argument("--json", action="store_true")
    u.set_defaults(func=_up)

    d = sub.add_parser("down", help="stop exactly what `up` started")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=_down)

    for name, helptext in (
        ("submit", "submit a mission (and follow it with --wait)"),
        ("status", "a mission's status, or the live services"),
        ("abort", "abort a mission"),
    ):
        c = sub.add_parser(name, help=helptext)
        if name == "submit":
            c.add_argument("file", help="MissionRequest JSON")
            c.add_argument("--wait", action="store_true", help="follow until the mission ends")
            c.add_argument("--timeout", type=float, default=600.0, help="--wait limit in seconds")
            c.set_defaults(func=_submit)
        elif name == "status":
            c.add_argument("mission_id", nargs="?")
            c.set_defaults(func=_status)
        else:
            c.add_argument("mission_id")
            c.set_defaults(func=_abort)
        add_bus_options(c, "client")
        c.add_argument("--json", action="store_true", help="print JSON")

    h = sub.add_parser("health", help="exit 0 when this host's ROLE is live on the bus "
                       "(container readiness and liveness probes)")
    h.add_argument("role", choices=("router", *SERVICES))
    add_bus_options(h, "probe")
    h.add_argument("--instance-prefix",
                   help="a service's instance name starts with this (default ROLE-HOSTNAME-)")
    h.add_argument("--timeout", type=float, default=3.0, help="seconds before unhealthy")
    h.set_defaults(func=_health)

    m = sub.add_parser("demo", help="the whole stack on the built-in default mission")
    m.add_argument("--out", default="out", help="folder for the MCAP log and the PNG")
    m.add_argument("--speed", type=float, default=1.0, help="vehicle: ×real time")
    m.add_argument("--model", choices=("gtm", "kinematic"), default="gtm")
    m.add_argument("--json", action="store_true", help="print the metrics as JSON")
    m.add_argument("--console", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="web console address (a free port if taken), or off; from a terminal "
                        "the stack stays up after the mission until Ctrl-C")
    m.set_defaults(func=_demo)
