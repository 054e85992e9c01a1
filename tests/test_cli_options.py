"""Every option of every ``serve`` subcommand reaches the service's typed settings; bad values are
one line and a non-zero exit; the bus options are read the same way by every command."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from services.cli import serve_cmd
from services.cli.connection import BusOptions, RouterOptions, bus_options, router_options
from services.cli.main import build_parser, main

ENDPOINTS = "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447"


@pytest.fixture()
def zenoh_config(tmp_path: Path) -> str:
    path = tmp_path / "client.json5"
    path.write_text('{ mode: "client" }\n')
    return str(path)


def _parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    serve = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    services = next(a for a in serve.choices["serve"]._actions
                    if isinstance(a, argparse._SubParsersAction))
    return services.choices[name]


def _dests(name: str) -> set[str]:
    return {a.dest for a in _subparser(name)._actions if a.dest != "help"}


BUS = ("--connect", ENDPOINTS, "--instance", "svc-7")
"""The options every service has, with values that are not the defaults."""


def _planner(cfg: Any) -> dict[str, Any]:
    return {"workers": cfg.pool.workers == 3 and cfg.admission.workers == 3,
            "max_workers": cfg.pool.max_workers == 9, "build_nice": cfg.pool.build_nice == 3,
            "capacity": cfg.admission.capacity() == 1.7,
            "utilisation": cfg.admission.utilisation == 0.4,
            "speed_prior": cfg.admission.speed_prior == 4.0,
            "max_missions": cfg.admission.max_missions == 12,
            "placement": cfg.placement.balance is False, "epsilon": cfg.placement.epsilon == 0.5}


CASES: dict[str, tuple[tuple[str, ...], Any]] = {
    "planner": (("--workers", "3", "--max-workers", "9", "--build-nice", "3", "--capacity", "1.7",
                 "--utilisation",
                 "0.4", "--speed-prior", "4", "--max-missions", "12", "--placement", "primary",
                 "--epsilon", "0.5"), _planner),
    "vehicle": (("--speed", "3.5", "--model", "kinematic", "--controller", "lqr"),
                lambda s: {"speed": s.speed == 3.5, "model": s.model == "kinematic",
                           "controller": s.controller == "lqr"}),
    "recorder": (("--out", "logs/x", "--max-mb", "64", "--split", "none", "--fix-hz", "0",
                  "--flush-s", "0.25"),
                 lambda s: {"out": s.out_dir == Path("logs/x"), "max_mb": s.max_mb == 64.0,
                            "split": s.split == "none", "fix_hz": s.fix_hz == 0.0,
                            "flush_s": s.flush_s == 0.25}),
    "exporter": (("--autopilot", "tcpout://10.0.0.9:5760"),
                 lambda s: {"autopilot": s.autopilot_url == "tcpout://10.0.0.9:5760"}),
    "console": (("--listen", "0.0.0.0:9090", "--foxglove", "off"),
                lambda s: {"listen": (s.host, s.port) == ("0.0.0.0", 9090),
                           "foxglove": s.foxglove_host is None, "instance": s.instance == "svc-7"}),
}
SETTINGS: dict[str, Callable[[argparse.Namespace], Any]] = {
    "planner": serve_cmd.planner_config, "vehicle": serve_cmd.vehicle_settings,
    "recorder": serve_cmd.recorder_settings, "exporter": serve_cmd.exporter_settings,
    "console": lambda a: serve_cmd.console_settings(a, serve_cmd.instance_of(a)),
}
COMMON = {"connect", "config", "instance", "func", "command", "name"}
"""Handled by every service alike: where it connects, its name, which command runs."""


@pytest.mark.parametrize("name", serve_cmd.SERVICES)
def test_every_option_of_a_service_reaches_its_settings(name: str, zenoh_config: str) -> None:
    extra, check = CASES[name]
    args = _parse("serve", name, *BUS, "--config", zenoh_config, *extra)
    assert args.command == "serve" and args.name == name
    arrived = check(SETTINGS[name](args))
    assert {k for k, ok in arrived.items() if not ok} == set()
    # the table above names every option the parser has: a new one must be wired and listed
    assert _dests(name) - COMMON - {"json"} == set(arrived) - {"instance"}
    assert bus_options(args) == BusOptions(connect=tuple(ENDPOINTS.split(",")),
                                           config_file=zenoh_config)
    assert serve_cmd.instance_of(args) == "svc-7"


@pytest.mark.parametrize("name", serve_cmd.SERVICES)
def test_defaults_are_the_services_own(name: str) -> None:
    """Without options a service gets the defaults of its settings class (one default each)."""
    from services.console.server import ConsoleSettings
    from services.planner.service import PlannerConfig
    from services.recorder.run import RecorderSettings
    from services.vehicle.service import VehicleSettings

    extra = ("--autopilot", "udpin://0.0.0.0:14540") if name == "exporter" else ()
    args = _parse("serve", name, *extra)
    got = SETTINGS[name](args)
    if name == "planner":
        want = PlannerConfig()
        assert (got.pool, got.admission, got.placement) == (want.pool, want.admission,
                                                            want.placement)
    elif name == "vehicle":
        assert got == VehicleSettings()
    elif name == "recorder":
        assert got == RecorderSettings()
    elif name == "console":
        assert got.host == ConsoleSettings.host and got.port == ConsoleSettings.port
        assert (got.foxglove_host, got.foxglove_port) == ("127.0.0.1", 8765)
    assert bus_options(args) == BusOptions()
    assert serve_cmd.instance_of(args).startswith(f"{name}-")


def test_the_recorder_parser_default_is_the_recorders() -> None:
    from services.recorder.run import DEFAULT_MAX_MB

    assert serve_cmd.DEFAULT_MAX_MB == DEFAULT_MAX_MB


def test_a_service_has_only_its_own_options() -> None:
    assert "--autopilot" not in _subparser("planner").format_help()
    assert "--workers" not in _subparser("recorder").format_help()
    for name in serve_cmd.SERVICES:
        for other in set(serve_cmd.SERVICES) - {name}:
            assert f"{other}:" not in _subparser(name).format_help()


def test_router_and_clients_read_the_bus_options_alike(zenoh_config: str) -> None:
    args = _parse("router", "--listen", "tcp/0.0.0.0:7447", "--connect", ENDPOINTS,
                  "--config", zenoh_config)
    assert router_options(args) == RouterOptions(listen=("tcp/0.0.0.0:7447",),
                                                 peers=tuple(ENDPOINTS.split(",")),
                                                 config_file=zenoh_config)
    assert router_options(_parse("router")) == RouterOptions()
    for argv in (["submit", "m.json"], ["status"], ["abort", "m1"], ["health", "planner"]):
        args = _parse(*argv, "--connect", ENDPOINTS, "--config", zenoh_config)
        assert bus_options(args, default=["tcp/unused:1"]).connect == tuple(ENDPOINTS.split(","))
        assert bus_options(_parse(*argv), default=["tcp/d:1"]).connect == ("tcp/d:1",)
    assert "OTHER routers" in " ".join(_subparser_help("router").split())


def _subparser_help(command: str) -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command].format_help()


@pytest.mark.parametrize(
    ("argv", "message", "code"),
    [
        (["serve", "recorder", "--max-mb", "0"], "error: --max-mb: must be positive", 1),
        (["serve", "recorder", "--fix-hz", "-1"], "error: --fix-hz:", 1),
        (["serve", "vehicle", "--speed", "0"], "error: --speed:", 1),
        (["serve", "planner", "--workers", "0"], "error: --workers: at least 1", 1),
        (["serve", "planner", "--workers", "two"], "--workers: invalid int value: 'two'", 2),
        (["serve", "exporter", "--autopilot", "14540"], "error: --autopilot: '14540'", 1),
        (["serve", "exporter"], "the following arguments are required: --autopilot", 2),
        (["serve", "console", "--listen", "host:http"], "error: --listen:", 1),
        (["serve", "vehicle", "--connect", "127.0.0.1:7447"], "is not a Zenoh endpoint", 1),
        (["serve", "vehicle", "--config", "/no/such.json5"], "--config: /no/such.json5: no", 1),
        (["serve", "vehicle", "--instance", "a/b"], "error: --instance:", 1),
        (["router", "--listen", "7447"], "error: --listen: '7447' is not a Zenoh endpoint", 1),
        (["serve", "recorder", "--split", "daily"], "invalid choice: 'daily'", 2),
    ],
)
def test_bad_values_are_one_line_and_a_nonzero_exit(
    argv: list[str], message: str, code: int, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        got = main(argv)
    except SystemExit as exc:  # argparse's own checks (types, choices, required)
        got = int(exc.code or 0)
    err = capsys.readouterr().err
    assert got == code
    assert len(err.strip().splitlines()) == 1 and message in err, err


def test_a_malformed_zenoh_config_is_one_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    assert main(["serve", "vehicle", "--config", str(bad)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not a Zenoh config" in err, err


def test_serve_recorder_process_records_with_its_split(tmp_path: Path) -> None:
    """The real ``skytether serve recorder`` process: ``--split none`` writes the one series
    ``all`` (the option reaches the recorder), ``--json`` prints its statistics on SIGTERM."""
    from test_recorder_support import free_port, start_recorder, stats_of, stop_process, wait_alive

    from services.bus.session import open_router

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    try:
        proc = start_recorder(endpoint, tmp_path, "--split", "none", "--fix-hz", "0")
        try:
            wait_alive(router, "t1")
            router.put("skytether/v1/probe", b'{"hello": 1}')
            time.sleep(1.0)  # delivered before the stop (the recorder drains on stop as well)
        finally:
            out, err = stop_process(proc, signal.SIGTERM)
    finally:
        router.close()
    assert proc.returncode == 0, err
    stats: dict[str, Any] = stats_of(out)
    assert stats["received"] == stats["written"] >= 1
    assert [Path(f).name.split("_")[1] for f in stats["files"]] == ["all"]


def test_serve_help_lists_each_service() -> None:
    r = subprocess.run([sys.executable, "-m", "services.cli.main", "serve", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for name in serve_cmd.SERVICES:
        assert name in r.stdout


def test_a_service_loop_that_fails_stops_the_process_with_its_error() -> None:
    """The recorder's and exporter's loops run in a thread: a failure sets the stop event (the
    process does not idle as a live service without its loop) and the stop reports it."""
    import threading

    from services.cli.common import CliError

    stop = threading.Event()
    thread = serve_cmd.ServiceThread("recorder", lambda: 1 / 0, stop)
    assert stop.wait(5.0)
    with pytest.raises(CliError, match="recorder failed: division by zero"):
        thread.stop_and_join()
    done = threading.Event()
    ok = serve_cmd.ServiceThread("exporter", lambda: done.wait(5.0) and "stopped", done)
    assert ok.stop_and_join() == "stopped"  # the stop sets the loop's event, the loop returns
