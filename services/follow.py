"""Follow a submitted mission from a terminal: status transitions, a progress line (distance to
go, link state) and the final metrics (``skytether submit --wait`` and ``skytether demo``)."""

from __future__ import annotations

import sys
import time
from typing import Any

import zenoh

from services.cli.common import print_json


def follow(session: zenoh.Session, request: Any, *, as_json: bool, timeout_s: float) -> int:
    """Submit, then print transitions and a progress line until the mission ends."""
    from services.client import MissionFollower, submit_request

    quiet = as_json or not sys.stderr.isatty()
    last_line = [0.0]

    def on_status(st: Any) -> None:
        if not as_json:
            reason = f" ({st.reason})" if st.reason else ""
            print(f"\r{st.mission_id}: {st.state}{reason}" + " " * 20, flush=True)

    def on_tel(tel: Any) -> None:
        now = time.monotonic()
        if quiet or now - last_line[0] < 0.5:
            return
        last_line[0] = now
        togo = follower.distance_to_go() or 0.0
        link = f"link {tel.serving_station}" if tel.connected else "NO LINK"
        print(
            f"\r  t={tel.t_s:6.1f} s  to go {togo:7.1f} m  {tel.mode:8s} {link:12s}",
            end="",
            file=sys.stderr,
            flush=True,
        )

    follower = MissionFollower(session, request, on_status=on_status, on_telemetry=on_tel)
    try:
        follower.feed(submit_request(session, request))
        if not follower.done.wait(timeout_s):
            raise TimeoutError(f"mission {request.mission_id!r} did not end within {timeout_s:g} s")
        final = follower.final
        assert final is not None
        if not quiet:
            print(file=sys.stderr)
        if as_json:
            print_json(
                {
                    "mission_id": final.mission_id,
                    "state": final.state,
                    "reason": final.reason,
                    "metrics": final.metrics.model_dump() if final.metrics else None,
                    "telemetry_messages": len(follower.telemetry),
                }
            )
        elif final.metrics is not None:
            print_metrics(final.metrics.model_dump())
        return 0 if final.state == "completed" else 1
    finally:
        follower.close()


def print_metrics(m: dict[str, Any]) -> None:
    rows = [
        ("reached", m["reached"]),
        ("flight time", f"{m['flight_time_s']:.2f} s"),
        ("disconnection time", f"{m['disconnection_time_s']:.2f} s"),
        ("longest outage", f"{m['longest_outage_s']:.2f} s"),
        ("path length", f"{m['path_length_m']:.1f} m"),
        (
            "min no-fly clearance",
            "n/a" if m["min_nfz_clearance_m"] is None else f"{m['min_nfz_clearance_m']:.2f} m",
        ),
        ("no-fly incursions", m["nfz_incursions"]),
        ("solves", m["solves"]),
        ("fallbacks", m["fallbacks"]),
    ]
    if m.get("solve_ms"):
        rows.append(
            (
                "solve ms p50/p99/max",
                "/".join(
                    f"{m['solve_ms'].get(k, float('nan')):.1f}" for k in ("p50", "p99", "max")
                ),
            )
        )
    for k, v in rows:
        print(f"  {k:22s} {v}")
