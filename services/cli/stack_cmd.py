"""``skytether router | serve NAME | up | down | submit | status | abort | demo``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

from services.bus.session import DEFAULT_ENDPOINT
from services.cli.common import CliError, handles_errors, load_model, print_json
from services.follow import follow
from services.runner import default_instance, run_router, serve_forever

SERVICES = ("planner", "vehicle", "recorder", "exporter", "console")
def _router(args: argparse.Namespace) -> int:
    return run_router(args.listen, args.config, args.connect)


def _serve(args: argparse.Namespace) -> int:
    name = args.name
    instance = args.instance or default_instance(name)

    def build(session: zenoh.Session, stop: threading.Event) -> Any:
        if name == "planner":
            from services.planner.service import PlannerService

            svc = PlannerService(session, instance, planner_config(args))
            svc.start()
            return svc.stop
        if name == "vehicle":
            from services.vehicle.service import VehicleService

            veh = VehicleService(
                session, instance, speed=args.speed, model=args.model, controller=args.controller
            )
            veh.start()
            return veh.stop
        if name == "recorder":
            from services.recorder import run_recorder

            t = threading.Thread(
                target=run_recorder,
                args=(session, Path(args.out), args.max_mb, instance, stop),
                name="recorder",
            )
            t.start()
            return lambda: t.join(timeout=10.0)
        if name == "exporter":
            if not args.autopilot:
                raise CliError("--autopilot: the exporter needs the autopilot's MAVLink URL")
            from services.export.service import run_exporter

            t = threading.Thread(
                target=run_exporter, args=(session, args.autopilot, instance, stop), name="exporter"
            )
            t.start()
            return lambda: t.join(timeout=10.0)
        if name == "console":
            return _start_console(session, args, instance)
        raise CliError(f"unknown service {name!r}")

    try:
        return serve_forever(name, args.connect, args.config, build)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code


def planner_config(args: argparse.Namespace) -> Any:
    """The planner's typed settings from its command line."""
    from services.planner.admission import AdmissionSettings
    from services.planner.placement import PlacementSettings
    from services.planner.service import PlannerConfig
    from services.planner.workers import PoolSettings

    if args.workers < 1:
        raise CliError("--workers: at least 1")
    if args.utilisation is not None and not 0.0 < args.utilisation <= 1.0:
        raise CliError("--utilisation: a share of a core, in (0, 1]")
    if args.capacity is not None and args.capacity <= 0.0:
        raise CliError("--capacity: solver-seconds per second, positive")
    if args.speed_prior <= 0.0:
        raise CliError("--speed-prior: positive")
    admission = AdmissionSettings(workers=args.workers, capacity_s_per_s=args.capacity,
                                  max_missions=args.max_missions, speed_prior=args.speed_prior)
    if args.utilisation is not None:
        admission = dataclasses.replace(admission, utilisation=args.utilisation)
    if args.epsilon < 0.0:
        raise CliError("--epsilon: the load bound's slack, zero or positive")
    placement = PlacementSettings(balance=args.placement == "balanced", epsilon=args.epsilon)
    return PlannerConfig(pool=PoolSettings(workers=args.workers, max_workers=args.max_workers),
                         admission=admission, placement=placement)


def _start_console(session: zenoh.Session, args: argparse.Namespace, instance: str) -> Any:
    """The web console in a thread of its own event loop; its stop function."""
    from services.console.server import ConsoleSettings, parse_listen, run_console

    try:
        host, port = parse_listen(args.listen or "127.0.0.1:8080", 8080)
        fox = None if args.foxglove == "off" else parse_listen(args.foxglove, 8765)
    except ValueError as exc:
        raise CliError(f"--listen/--foxglove: {exc}") from None
    settings = ConsoleSettings(host=host, port=port, instance=instance,
                               foxglove_host=fox[0] if fox else None,
                               foxglove_port=fox[1] if fox else 0)
    stop, ready = threading.Event(), threading.Event()
    failed: list[BaseException] = []

    def run() -> None:
        try:
            run_console(session, settings, stop, ready)
        except BaseException as exc:
            failed.append(exc)
            ready.set()

    t = threading.Thread(target=run, name="console")
    t.start()
    ready.wait(30.0)
    if failed:
        raise CliError(f"console: {failed[0]}")

    def stopper() -> None:
        stop.set()
        t.join(timeout=10.0)

    return stopper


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


def _endpoint(args: argparse.Namespace) -> str | None:
    """--connect, else the local stack's, else None: $SKYTETHER_ZENOH_CONNECT, the config
    file's endpoints or the loopback default (services.bus.session.client_endpoints)."""
    if args.connect:
        return str(args.connect)
    from services.stack import read_stack

    stack = read_stack()
    return ",".join(stack.get("routers") or [stack["endpoint"]]) if stack else None


@handles_errors
def _submit(args: argparse.Namespace) -> int:
    from schemas import MissionRequest
    from services.bus.session import open_client
    from services.client import SubmitError

    request = load_model(args.file, MissionRequest)
    session = open_client(_endpoint(args), config_file=args.config)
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

    session = open_client(_endpoint(args), config_file=args.config)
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
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                alive.setdefault(parts[3], []).append(parts[4])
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
    endpoint = args.connect or ("tcp/127.0.0.1:7447" if role == "router" else None)
    prefix = args.instance_prefix or f"{role}-{socket.gethostname().split('.')[0]}-"
    conf = client_config(endpoint, config_file=args.config)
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
                    if reply.ok is not None:
                        name = str(reply.ok.key_expr).rsplit("/", 1)[-1]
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

    session = open_client(_endpoint(args), config_file=args.config)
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
    r = sub.add_parser("router", help="a Zenoh router (a Python session in router mode)")
    r.add_argument("--listen", default="tcp/127.0.0.1:7447", help="endpoint to listen on")
    r.add_argument("--config", help="Zenoh config file (json5)")
    r.add_argument("--connect", help="the other routers of the mesh, comma-separated endpoints")
    r.set_defaults(func=_router)

    s = sub.add_parser(
        "serve", help="run one service: planner, vehicle, recorder, exporter or console")
    s.add_argument("name", choices=SERVICES)
    s.add_argument(
        "--connect",
        help="router endpoints, comma-separated: the nearest first, the others as fall-backs "
        f"(default $SKYTETHER_ZENOH_CONNECT, the config file's, or {DEFAULT_ENDPOINT})",
    )
    s.add_argument("--config", help="Zenoh config file (json5) for the session")
    s.add_argument("--instance", help="instance name on the bus (default role-host-pid)")
    s.add_argument("--workers", type=int, default=2, help="planner: solver worker processes")
    s.add_argument("--max-workers", type=int, default=None,
                   help="planner: most worker processes, extra ones taking new maps' builds "
                        "(default --workers + 2)")
    s.add_argument("--capacity", type=float, default=None,
                   help="planner: solver-seconds per second it may spend before new missions "
                        "get `busy` (default --workers x --utilisation)")
    s.add_argument("--utilisation", type=float, default=None,
                   help="planner: share of a core each worker's solves may use (default 0.5)")
    s.add_argument("--speed-prior", type=float, default=1.0, dest="speed_prior",
                   help="planner: vehicle clock speed assumed before telemetry shows it")
    s.add_argument(
        "--max-missions",
        type=int,
        default=None,
        help="planner: also cap the missions flown at once (default: by cost only)",
    )
    s.add_argument(
        "--placement",
        choices=("balanced", "primary"),
        default="balanced",
        help="planner: place new missions by rendezvous hashing with bounded loads, or on the "
        "rendezvous owner alone (busy when it is full)",
    )
    s.add_argument("--epsilon", type=float, default=0.25,
                   help="planner: load bound of balanced placement, (1 + ε) × mean utilisation")
    s.add_argument("--speed", type=float, default=1.0, help="vehicle: ×real time")
    s.add_argument(
        "--model",
        choices=("gtm", "kinematic"),
        default="gtm",
        help="vehicle: GTM T-2 with longitudinal MPC, or bare kinematics",
    )
    s.add_argument(
        "--controller",
        choices=("mpc", "lqr"),
        default="mpc",
        help="vehicle: longitudinal controller",
    )
    s.add_argument("--out", default="out", help="recorder: folder for MCAP files")
    s.add_argument("--max-mb", type=float, default=256.0, help="recorder: roll files at this size")
    s.add_argument("--split", choices=("mission", "none"), default="mission",
                   help="recorder: a file series per mission, or one fleet file")
    s.add_argument("--fix-hz", type=float, default=5.0,
                   help="recorder: rate of the foxglove.LocationFix positions")
    s.add_argument("--autopilot", help="exporter: MAVLink URL, e.g. udp://:14540")
    s.add_argument("--listen", help="console: HTTP address of the page (default 127.0.0.1:8080)")
    s.add_argument("--foxglove", default="127.0.0.1:8765",
                   help="console: address of the Foxglove WebSocket server, or off")
    s.set_defaults(func=_serve)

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
        c.add_argument("--connect", help="router endpoints, comma-separated (default: the "
                       "stack's, $SKYTETHER_ZENOH_CONNECT, the config file's, or 7447)")
        c.add_argument("--config", help="Zenoh config file (json5), e.g. with credentials")
        c.add_argument("--json", action="store_true", help="print JSON")

    h = sub.add_parser("health", help="exit 0 when this host's ROLE is live on the bus "
                       "(container readiness and liveness probes)")
    h.add_argument("role", choices=("router", *SERVICES))
    h.add_argument("--connect", help="router endpoints (router: default tcp/127.0.0.1:7447)")
    h.add_argument("--config", help="Zenoh config file (json5) with the probe's credentials")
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
