"""``skytether serve planner|vehicle|recorder|exporter|console``: one service as a process.

Each service is a subcommand with its own options. Every option reaches the service through one
typed settings object built here (:func:`planner_config`, :func:`vehicle_settings`,
:func:`recorder_settings`, :func:`exporter_settings`, :func:`console_settings`), which checks the
values first: a bad value is one line naming the option and exit code 1, before any session is
opened.
"""

from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import json
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from services.cli.common import CliError, handles_errors
from services.cli.connection import add_bus_options, bus_options
from services.runner import default_instance, serve_forever

if TYPE_CHECKING:
    from services.console.server import ConsoleSettings
    from services.export.service import ExporterSettings
    from services.planner.service import PlannerConfig
    from services.recorder.run import RecorderSettings
    from services.vehicle.service import VehicleSettings

SERVICES = ("planner", "vehicle", "recorder", "exporter", "console")
DEFAULT_MAX_MB = 256.0
"""Default of ``serve recorder --max-mb`` (services.recorder.run.DEFAULT_MAX_MB, kept equal by
tests/test_cli_options.py so that the parser need not import the recorder)."""
STOP_REPORT_S = 10.0
"""A service thread still running this long after the stop signal prints every thread's stack
to stderr (faulthandler), so a stop that hangs says where."""
STOP_WAIT_S = 30.0
"""How long a stop waits for a service thread to finish (close its files, undeclare)."""


# ------------------------------------------------------------------ typed settings from args
def planner_config(args: argparse.Namespace) -> PlannerConfig:
    """The planner's typed settings from ``serve planner``'s options."""
    from services.planner.admission import AdmissionSettings
    from services.planner.placement import PlacementSettings
    from services.planner.service import PlannerConfig
    from services.planner.workers import PoolSettings

    if args.workers < 1:
        raise CliError("--workers: at least 1")
    if args.max_workers is not None and args.max_workers < args.workers:
        raise CliError(f"--max-workers: at least --workers ({args.workers})")
    if args.utilisation is not None and not 0.0 < args.utilisation <= 1.0:
        raise CliError("--utilisation: a share of a core, in (0, 1]")
    if args.capacity is not None and args.capacity <= 0.0:
        raise CliError("--capacity: solver-seconds per second, positive")
    if args.speed_prior <= 0.0:
        raise CliError("--speed-prior: positive")
    if args.max_missions is not None and args.max_missions < 1:
        raise CliError("--max-missions: at least 1")
    if args.epsilon < 0.0:
        raise CliError("--epsilon: the load bound's slack, zero or positive")
    admission = AdmissionSettings(workers=args.workers, capacity_s_per_s=args.capacity,
                                  max_missions=args.max_missions, speed_prior=args.speed_prior)
    if args.utilisation is not None:
        admission = dataclasses.replace(admission, utilisation=args.utilisation)
    placement = PlacementSettings(balance=args.placement == "balanced", epsilon=args.epsilon)
    if not 0 <= args.build_nice <= 19:
        raise CliError("--build-nice: between 0 and 19")
    return PlannerConfig(pool=PoolSettings(workers=args.workers, max_workers=args.max_workers,
                                           build_nice=args.build_nice),
                         admission=admission, placement=placement)


def vehicle_settings(args: argparse.Namespace) -> VehicleSettings:
    """The vehicle fleet's typed settings from ``serve vehicle``'s options."""
    from services.vehicle.service import VehicleSettings

    if not args.speed > 0.0:
        raise CliError("--speed: ×real time, positive")
    return VehicleSettings(speed=args.speed, model=args.model, controller=args.controller)


def recorder_settings(args: argparse.Namespace) -> RecorderSettings:
    """The recorder's typed settings from ``serve recorder``'s options."""
    from services.recorder.run import RecorderSettings

    if not args.max_mb > 0.0:
        raise CliError(f"--max-mb: must be positive, got {args.max_mb:g}")
    if not args.fix_hz >= 0.0:
        raise CliError(f"--fix-hz: zero (every sample) or positive, got {args.fix_hz:g}")
    if not args.flush_s > 0.0:
        raise CliError(f"--flush-s: must be positive, got {args.flush_s:g}")
    return RecorderSettings(out_dir=Path(args.out), max_mb=args.max_mb, split=args.split,
                            fix_hz=args.fix_hz, flush_s=args.flush_s)


def exporter_settings(args: argparse.Namespace) -> ExporterSettings:
    """The exporter's typed settings from ``serve exporter``'s options."""
    from services.export.mavsdk_upload import connection_url
    from services.export.service import ExporterSettings

    try:
        connection_url(args.autopilot)
    except ValueError as exc:
        raise CliError(f"--autopilot: {exc}") from None
    return ExporterSettings(autopilot_url=args.autopilot)


def console_settings(args: argparse.Namespace, instance: str) -> ConsoleSettings:
    """The console's typed settings from ``serve console``'s options."""
    from services.console.server import ConsoleSettings, parse_listen

    try:
        host, port = parse_listen(args.listen, 8080)
    except ValueError as exc:
        raise CliError(f"--listen: {exc}") from None
    try:
        fox = None if args.foxglove == "off" else parse_listen(args.foxglove, 8765)
    except ValueError as exc:
        raise CliError(f"--foxglove: {exc}") from None
    return ConsoleSettings(host=host, port=port, instance=instance,
                           foxglove_host=fox[0] if fox else None,
                           foxglove_port=fox[1] if fox else 0)


def instance_of(args: argparse.Namespace) -> str:
    """``--instance``, else ``role-host-pid-xxxx`` (unique per process start)."""
    if args.instance is not None:
        if not args.instance or any(c in args.instance for c in "/*$?# "):
            raise CliError(f"--instance: {args.instance!r} is not a name on the bus "
                           "(no '/', '*', '$', '?', '#' or spaces)")
        return str(args.instance)
    return default_instance(args.name)


# ------------------------------------------------------------------------- running a service
class ServiceThread:
    """A service loop that runs until ``stop`` is set, in a thread of its own.

    A loop that raises sets ``stop`` (the process ends instead of idling as a live service
    without its loop); :meth:`stop_and_join` raises :class:`CliError` with the failure."""

    def __init__(self, name: str, target: Callable[[], Any], stop: threading.Event) -> None:
        self.name = name
        self.stop = stop
        self.result: Any = None
        self.failed: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(target,), name=name)
        self.thread.start()

    def _run(self, target: Callable[[], Any]) -> None:
        try:
            self.result = target()
        except BaseException as exc:
            self.failed = exc
            self.stop.set()

    def stop_and_join(self) -> Any:
        self.stop.set()
        faulthandler.dump_traceback_later(STOP_REPORT_S, exit=False)
        try:
            self.thread.join(STOP_WAIT_S)
        finally:
            faulthandler.cancel_dump_traceback_later()
        if self.failed is not None:
            raise CliError(f"{self.name} failed: {self.failed}")
        if self.thread.is_alive():
            raise CliError(f"{self.name} did not stop within {STOP_WAIT_S:g} s")
        return self.result


def _serve(name: str, args: argparse.Namespace,
           build: Callable[[zenoh.Session, threading.Event], Callable[[], None] | None]) -> int:
    bus = bus_options(args)
    return serve_forever(name, bus.endpoints, bus.config_file, build)


@handles_errors
def _planner(args: argparse.Namespace) -> int:
    config, instance = planner_config(args), instance_of(args)

    def build(session: zenoh.Session, stop: threading.Event) -> Callable[[], None]:
        from services.planner.service import PlannerService

        svc = PlannerService(session, instance, config)
        svc.start()
        return svc.stop

    return _serve("planner", args, build)


@handles_errors
def _vehicle(args: argparse.Namespace) -> int:
    settings, instance = vehicle_settings(args), instance_of(args)

    def build(session: zenoh.Session, stop: threading.Event) -> Callable[[], None]:
        from services.vehicle.service import VehicleService

        veh = VehicleService(session, instance, settings)
        veh.start()
        return veh.stop

    return _serve("vehicle", args, build)


@handles_errors
def _recorder(args: argparse.Namespace) -> int:
    settings, instance = recorder_settings(args), instance_of(args)
    try:
        settings.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--out: cannot create {settings.out_dir}: {exc.strerror or exc}"
                       ) from None

    def build(session: zenoh.Session, stop: threading.Event) -> Callable[[], None]:
        from services.recorder.run import run_recorder

        thread = ServiceThread("recorder", lambda: run_recorder(session, settings, instance, stop),
                               stop)

        def stopper() -> None:
            stats = thread.stop_and_join()
            if args.json:
                print(json.dumps(stats.as_dict()), flush=True)
            else:
                print(f"recorder {instance}: {stats.received} received, {stats.written} written, "
                      f"{stats.dropped} dropped, {len(stats.files)} files", file=sys.stderr,
                      flush=True)

        return stopper

    return _serve("recorder", args, build)


@handles_errors
def _exporter(args: argparse.Namespace) -> int:
    settings, instance = exporter_settings(args), instance_of(args)

    def build(session: zenoh.Session, stop: threading.Event) -> Callable[[], None]:
        from services.export.service import run_exporter

        thread = ServiceThread("exporter", lambda: run_exporter(session, settings, instance, stop),
                               stop)
        return thread.stop_and_join

    return _serve("exporter", args, build)


@handles_errors
def _console(args: argparse.Namespace) -> int:
    settings = console_settings(args, instance_of(args))
    return _serve("console", args, lambda session, stop: _start_console(session, settings))


def _start_console(session: zenoh.Session, settings: ConsoleSettings) -> Callable[[], None]:
    """The web console in a thread of its own event loop; its stop function."""
    from services.console.server import run_console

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


# ---------------------------------------------------------------------------------- parsers
def _service_parser(services: Any, name: str, helptext: str) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = services.add_parser(name, help=helptext, description=helptext)
    add_bus_options(p, "service")
    p.add_argument("--instance", help="instance name on the bus (default ROLE-HOST-PID-XXXX)")
    return p


def register(sub: Any) -> None:
    s = sub.add_parser(
        "serve", help="run one service: planner, vehicle, recorder, exporter or console",
        description="Run one service as a process until SIGTERM or SIGINT. "
                    "`skytether serve SERVICE --help` lists that service's options.")
    services = s.add_subparsers(dest="name", metavar="SERVICE", required=True)

    p = _service_parser(services, "planner",
                        "the planner: trajectory NLP with receding-horizon replanning")
    p.add_argument("--workers", type=int, default=2, help="solver worker processes (default 2)")
    p.add_argument("--build-nice", type=int, default=10,
                   help="builds (warm copies included) and worker start-up run this much nicer "
                        "than the solves, 0-19 (default 10)")
    p.add_argument("--max-workers", type=int, default=None,
                   help="most worker processes, the extra ones taking new maps' builds "
                        "(default --workers + 3)")
    p.add_argument("--capacity", type=float, default=None,
                   help="solver-seconds per second it may spend before new missions get `busy` "
                        "(default --workers × --utilisation)")
    p.add_argument("--utilisation", type=float, default=None,
                   help="share of a core each worker's solves may use, in (0, 1] (default 0.6)")
    p.add_argument("--speed-prior", type=float, default=1.0, dest="speed_prior",
                   help="vehicle clock speed assumed before telemetry shows it (default 1)")
    p.add_argument("--max-missions", type=int, default=None,
                   help="also cap the missions flown at once (default: by cost only)")
    p.add_argument("--placement", choices=("balanced", "primary"), default="balanced",
                   help="place new missions by rendezvous hashing with bounded loads, or on the "
                        "rendezvous owner alone (busy when it is full) (default balanced)")
    p.add_argument("--epsilon", type=float, default=0.25,
                   help="load bound of balanced placement, (1 + ε) × mean utilisation "
                        "(default 0.25)")
    p.set_defaults(func=_planner)

    v = _service_parser(services, "vehicle", "the simulated vehicle fleet (GTM T-2)")
    v.add_argument("--speed", type=float, default=1.0, help="×real time (default 1)")
    v.add_argument("--model", choices=("gtm", "kinematic"), default="gtm",
                   help="GTM T-2 with longitudinal control, or bare kinematics (default gtm)")
    v.add_argument("--controller", choices=("mpc", "lqr"), default="mpc",
                   help="the GTM model's longitudinal controller (default mpc)")
    v.set_defaults(func=_vehicle)

    r = _service_parser(services, "recorder", "the recorder: every bus message into MCAP files")
    r.add_argument("--out", default="out", help="folder of the MCAP files (default out)")
    r.add_argument("--max-mb", type=float, default=DEFAULT_MAX_MB,
                   help=f"start a new part at this size in MB (default {DEFAULT_MAX_MB:g})")
    r.add_argument("--split", choices=("mission", "none"), default="mission",
                   help="a file series per mission, or one fleet file (default mission)")
    r.add_argument("--fix-hz", type=float, default=5.0,
                   help="foxglove.LocationFix rate per vehicle, 0 every sample (default 5)")
    r.add_argument("--flush-s", type=float, default=1.0,
                   help="longest time a chunk stays open: what a SIGKILL can lose (default 1)")
    r.add_argument("--json", action="store_true",
                   help="on exit, print the statistics as one JSON line on stdout")
    r.set_defaults(func=_recorder)

    x = _service_parser(services, "exporter", "the exporter: plans to an autopilot (MAVSDK)")
    x.add_argument("--autopilot", required=True, metavar="URL",
                   help="the autopilot's MAVLink URL, e.g. udpin://0.0.0.0:14540")
    x.set_defaults(func=_exporter)

    c = _service_parser(services, "console", "the web console and the live bus for Foxglove")
    c.add_argument("--listen", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="HTTP address of the page, port 0 a free one (default 127.0.0.1:8080)")
    c.add_argument("--foxglove", default="127.0.0.1:8765", metavar="HOST:PORT",
                   help="address of the Foxglove WebSocket server, or off (default "
                        "127.0.0.1:8765)")
    c.set_defaults(func=_console)
