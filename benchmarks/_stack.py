"""Shared helpers of the bus and load benchmarks: a stack on free ports, /proc readings."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from services.stack import free_port

CLK_TCK = os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    """pid and every process below it (planner worker processes)."""
    out = [pid]
    children_file = Path(f"/proc/{pid}/task/{pid}/children")
    try:
        kids = [int(c) for c in children_file.read_text().split()]
    except OSError:
        kids = []
    for k in kids:
        out.extend(descendants(k))
    return out


def cpu_seconds(pid: int) -> float:
    total = 0.0
    for p in descendants(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / CLK_TCK
    return total


def peak_rss_mb(pid: int) -> float:
    """Sum over the process tree of each process's peak resident set (VmHWM)."""
    total = 0
    for p in descendants(pid):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024.0


def start_stack(
    state_dir: Path,
    *,
    planners: int = 1,
    speed: float = 1.0,
    model: str = "gtm",
    recorder: bool = False,
    out_dir: Path | None = None,
    console: bool = False,
) -> dict[str, Any]:
    from services.stack import up

    return up(
        planners=planners,
        speed=speed,
        port=free_port(),
        recorder=recorder,
        out_dir=out_dir or state_dir / "out",
        model=model,
        state_dir=state_dir,
        console="127.0.0.1:0" if console else None,
    )


def stop_stack(state_dir: Path) -> None:
    from services.stack import down

    down(state_dir=state_dir)


def percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values), q)) if values else float("nan")

