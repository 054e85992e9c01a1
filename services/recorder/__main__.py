"""``python -m services.recorder``: a stand-alone recorder process (SIGTERM stops it cleanly).

``skytether serve recorder`` is the usual way to run it; this entry point exists for tests,
benchmarks and debugging. On exit it prints its statistics as one JSON line.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import signal
import sys
import threading
from pathlib import Path

from services.bus.session import open_client
from services.recorder.run import run_recorder

STOP_REPORT_S = 10.0
"""After a stop signal, stacks are dumped if the recorder is still running this long."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.recorder")
    p.add_argument("--connect", default=None, help="router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--out", default="out/logs", help="folder of the MCAP files")
    p.add_argument("--max-mb", type=float, default=512.0, help="start a new file at this size")
    p.add_argument("--instance", default="r1")
    p.add_argument("--split", choices=("mission", "none"), default="mission")
    p.add_argument("--fix-hz", type=float, default=5.0, help="LocationFix rate per vehicle")
    p.add_argument("--flush-s", type=float, default=1.0, help="longest time a chunk stays open")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    if args.max_mb <= 0:
        print(f"error: --max-mb: must be positive, got {args.max_mb:g}", file=sys.stderr)
        return 2
    try:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: --out: cannot create {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(*_: object) -> None:
        stop.set()
        # a stop that hangs (seen once in CI: no exit 20 s after SIGTERM) prints every
        # thread's stack to stderr, so the next one says where
        faulthandler.dump_traceback_later(STOP_REPORT_S, exit=False)

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    session = open_client(args.connect)
    try:
        stats = run_recorder(session, Path(args.out), args.max_mb, args.instance, stop,
                             split=args.split, fix_hz=args.fix_hz, flush_s=args.flush_s)
    finally:
        session.close()
    print(json.dumps(stats.as_dict()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
