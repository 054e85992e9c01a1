"""Log garbage-collector pauses long enough to matter for the 0.25 s replan period."""

from __future__ import annotations

import gc
import logging
import time
from typing import Any

LONG_PAUSE_MS = 30.0

_start: list[float] = []
_stats = {"collections": 0, "long": 0, "max_ms": 0.0}


def watch_gc(log: logging.Logger, threshold_ms: float = LONG_PAUSE_MS) -> dict[str, Any]:
    """Time every collection; warn on those over ``threshold_ms``. Returns the live counters."""

    def callback(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            _start[:] = [time.perf_counter()]
            return
        if not _start:
            return
        ms = (time.perf_counter() - _start[0]) * 1e3
        _stats["collections"] += 1
        _stats["max_ms"] = max(_stats["max_ms"], ms)
        if ms > threshold_ms:
            _stats["long"] += 1
            log.warning("garbage collection of generation %d took %.0f ms (%d collected)",
                        info.get("generation", -1), ms, info.get("collected", 0))

    if callback not in gc.callbacks:
        gc.callbacks.append(callback)
    return _stats
