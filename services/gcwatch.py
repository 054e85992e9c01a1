"""Log garbage-collector pauses long enough to matter for the 0.25 s replan period."""

from __future__ import annotations

import gc
import logging
import time
from typing import Any

LONG_PAUSE_MS = 30.0

_watching: set[str] = set()


def watch_gc(log: logging.Logger, threshold_ms: float = LONG_PAUSE_MS) -> None:
    """Warn through ``log`` on every collection over ``threshold_ms`` (once per logger name)."""
    if log.name in _watching:
        return
    _watching.add(log.name)
    started = [0.0]

    def callback(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            started[0] = time.perf_counter()
            return
        ms = (time.perf_counter() - started[0]) * 1e3
        if ms > threshold_ms:
            log.warning("garbage collection of generation %d took %.0f ms (%d collected)",
                        info.get("generation", -1), ms, info.get("collected", 0))

    gc.callbacks.append(callback)
