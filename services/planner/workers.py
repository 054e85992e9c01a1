"""Solver worker processes: each mission's planner lives in one worker, warm between solves.

A worker is a single-process pool started with ``spawn`` (safe beside Zenoh's threads). The
parent sends (mission id, request JSON, state, time) and gets back the horizon and solve stats.

A mission's first solve also builds its planner (guidance lattice ~0.1 s; the NLP, 0.4 s, once
per map). Those are paced: at most one first solve per worker is queued at a time, so a burst of
new missions cannot hold up the replans of the missions already flying on that worker (their
vehicles wait at the start until their first plan arrives, which is not a missed deadline).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

_PLANNERS: dict[str, Any] = {}


def _warm() -> int:
    import logging

    import planners.trajectory  # noqa: F401  (import CasADi once, before the first mission)
    from services.gcwatch import watch_gc

    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s worker %(process)d %(levelname)s %(message)s")
    watch_gc(logging.getLogger("skytether.worker"))

    return os.getpid()


def _solve(
    mission_id: str, request_json: str, state: tuple[float, float, float, float], t_s: float
) -> dict[str, Any]:
    from planners.trajectory import MissionPlanner
    from schemas import MissionRequest
    from simulator.lateral import LateralState

    planner = _PLANNERS.get(mission_id)
    if planner is None:
        planner = MissionPlanner(MissionRequest.model_validate_json(request_json))
        _PLANNERS[mission_id] = planner
    out = planner.plan(LateralState(*state), t_s)
    return {
        "horizon": [h.model_dump() for h in out.horizon],
        "stats": out.stats.model_dump(),
    }


def _prepare(mission_id: str, request_json: str) -> bool:
    """Build a mission's planner ahead of need (a successor's warm standby)."""
    from planners.trajectory import MissionPlanner
    from schemas import MissionRequest

    if mission_id not in _PLANNERS:
        _PLANNERS[mission_id] = MissionPlanner(MissionRequest.model_validate_json(request_json))
    return True


def _forget(mission_id: str) -> bool:
    return _PLANNERS.pop(mission_id, None) is not None


class SolverPool:
    """``n`` worker processes; a mission sticks to the worker it was first given."""

    def __init__(self, n: int) -> None:
        ctx = mp.get_context("spawn")
        self._workers = [ProcessPoolExecutor(max_workers=1, mp_context=ctx) for _ in range(n)]
        self._load = [0] * n
        self._assigned: dict[str, int] = {}
        self._lock = threading.Lock()
        self._first_busy = [False] * n
        self._first_queue: list[deque[tuple[Future[Any], Any, tuple[Any, ...]]]] = [
            deque() for _ in range(n)]

    def warm(self) -> list[int]:
        """Start every worker and import the planner there; returns their PIDs."""
        return [f.result() for f in [w.submit(_warm) for w in self._workers]]

    def _worker_of(self, mission_id: str) -> int:
        if mission_id not in self._assigned:
            i = min(range(len(self._workers)), key=lambda k: self._load[k])
            self._assigned[mission_id] = i
            self._load[i] += 1
        return self._assigned[mission_id]

    def solve(
        self,
        mission_id: str,
        request_json: str,
        state: tuple[float, float, float, float],
        t_s: float,
        *,
        first: bool = False,
    ) -> Future[dict[str, Any]]:
        """One solve in the mission's worker. A mission's ``first`` solve (it builds the
        planner) is queued behind the worker's other first solves, never more than one of them
        in the worker at once."""
        args = (mission_id, request_json, state, t_s)
        if first:
            return self._paced(mission_id, _solve, args)
        return self._workers[self._worker_of(mission_id)].submit(_solve, *args)

    def _paced(self, mission_id: str, fn: Any, args: tuple[Any, ...]) -> Future[Any]:
        outer: Future[Any] = Future()
        i = self._worker_of(mission_id)
        with self._lock:
            self._first_queue[i].append((outer, fn, args))
            start = not self._first_busy[i]
            self._first_busy[i] = True
        if start:
            self._next_first(i)
        return outer

    def _next_first(self, i: int) -> None:
        with self._lock:
            if not self._first_queue[i]:
                self._first_busy[i] = False
                return
            outer, fn, args = self._first_queue[i].popleft()
        try:
            inner = self._workers[i].submit(fn, *args)
        except Exception as exc:  # the pool is shut down or broken
            outer.set_exception(exc)
            self._next_first(i)
            return

        def relay(f: Future[Any]) -> None:
            try:
                outer.set_result(f.result())
            except Exception as exc:  # GuidanceInfeasible and worker errors reach the caller
                outer.set_exception(exc)
            self._next_first(i)

        inner.add_done_callback(relay)

    def prepare(self, mission_id: str, request_json: str) -> Future[bool]:
        """Build a mission's planner ahead of need (paced like a first solve)."""
        return self._paced(mission_id, _prepare, (mission_id, request_json))

    def forget(self, mission_id: str) -> None:
        i = self._assigned.pop(mission_id, None)
        if i is not None:
            self._load[i] -= 1
            self._workers[i].submit(_forget, mission_id)

    def worker_pids(self) -> list[int]:
        pids: list[int] = []
        for w in self._workers:
            procs = getattr(w, "_processes", None) or {}
            pids.extend(procs.keys())
        return pids

    def shutdown(self) -> None:
        """Stop the workers: each finishes (at most) its current solve, then exits."""
        pids = self.worker_pids()
        for w in self._workers:
            w.shutdown(wait=True, cancel_futures=True)
        for pid in pids:  # a worker that did not exit (it should have)
            try:
                os.kill(pid, 9)
            except OSError:
                pass
