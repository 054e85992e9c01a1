"""Solver worker processes: each mission's planner lives in one worker, warm between solves.

A worker is a single-process pool started with ``spawn`` (safe beside Zenoh's threads) that
runs one job at a time. The parent keeps each worker's waiting jobs in deadline order (earliest
deadline first): a replan due in 60 ms goes before one due in 250 ms, and before the first solve
of a new mission (which builds its planner), whatever the order they were asked in. A job, once
started, runs to its end (IPOPT's budget bounds a solve).

Placement keeps slow jobs away from the missions they would delay. A mission's first solve
builds its planner: ~60 ms in a worker that has built the same map, wind class and vehicle
before (its lattices and NLP are cached there), 0.25–1.2 s otherwise (up to several seconds for
a long horizon). So a new mission goes to a worker holding its map if that worker's reserved
cost stays within its share of the capacity; else to a worker with no missions; else, while
fewer than ``max_workers`` run, to a new worker (the mission waits at its start while it
starts); only then to the least-loaded worker. The pool starts ``workers + spares`` workers;
those beyond retire after ``retire_idle_s`` without missions. A build, and a new worker's
start-up, run in a thread of lower OS priority, so they take only the CPU that the workers
flying missions leave. A worker process that dies is replaced; its missions'
planners are rebuilt from their requests on their next solve.
"""

from __future__ import annotations

import functools
import hashlib
import heapq
import itertools
import json
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

_PLANNERS: dict[str, Any] = {}

FIRST_SOLVE_SLACK_S = 1.0
"""A first solve's deadline: this long after it is asked (replans due sooner go first)."""
HOUSEKEEPING_SLACK_S = 5.0
"""Deadline of a warm standby build or of forgetting a mission's planner."""


LOW_PRIORITY_NICE = 10
"""Builds and a worker's start-up (imports) run in a thread this much nicer than the process:
they take the CPU the solves of flying missions, in other workers, leave (``PoolSettings``)."""
_NICE = [LOW_PRIORITY_NICE]
"""This worker process's build niceness, as its pool's settings gave it at start (``_warm``)."""


def _low_priority(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a thread of lower OS priority (Linux: per-thread niceness), waited for;
    its exception is raised here."""
    out: list[Any] = []
    err: list[BaseException] = []

    def run() -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                           min(19, os.getpriority(os.PRIO_PROCESS, 0) + _NICE[0]))
        except (OSError, AttributeError):
            pass  # not on Linux: the same priority
        try:
            out.append(fn(*args))
        except BaseException as exc:
            err.append(exc)

    t = threading.Thread(target=run, name="low-priority", daemon=True)
    t.start()
    t.join()
    if err:
        raise err[0]
    return out[0]


def _imports() -> None:
    # CasADi and the planner once, before the first mission (the package itself loads them
    # lazily, on first use)
    import planners.trajectory.horizon_nlp
    import planners.trajectory.planner  # noqa: F401


def _warm(nice: int = LOW_PRIORITY_NICE) -> int:
    import logging

    from services.gcwatch import watch_gc

    _NICE[0] = nice
    _low_priority(_imports)
    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s worker %(process)d %(levelname)s %(message)s")
    watch_gc(logging.getLogger("skytether.worker"))

    return os.getpid()


def _build(mission_id: str, request_json: str) -> Any:
    """The mission's planner, refusing (``GuidanceInfeasible``) a mission whose flyable
    lattice's shortest flight exceeds its time limit (planners/feasibility.py)."""
    from planners.feasibility import LATTICE_SLACK, lattice_least_time_s, time_limit_refusal
    from planners.guidance import GuidanceInfeasible
    from planners.heading_lattice import build_heading_lattice
    from planners.trajectory import MissionPlanner
    from schemas import MissionRequest

    req = MissionRequest.model_validate_json(request_json)
    planner = MissionPlanner(req)
    if req.planner.preset == "skytether":
        lattice = build_heading_lattice(req, margin_m=2.0, bank_fraction=1.0)
        late = time_limit_refusal(lattice_least_time_s(lattice, req), req,
                                  "the flyable lattice's shortest flight", LATTICE_SLACK)
        if late is not None:
            raise GuidanceInfeasible(late)
    _PLANNERS[mission_id] = planner
    return planner


def _solve(
    mission_id: str, request_json: str, state: tuple[float, float, float, float], t_s: float
) -> dict[str, Any]:
    from simulator.lateral import LateralState

    t0, c0 = time.perf_counter(), time.process_time()
    planner = _PLANNERS.get(mission_id)
    built = planner is None
    if planner is None:
        planner = _low_priority(_build, mission_id, request_json)
    out = planner.plan(LateralState(*state), t_s)
    return {
        "horizon": [h.model_dump() for h in out.horizon],
        "stats": out.stats.model_dump(),
        "job_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t0,
        "built": built,
        "pid": os.getpid(),
    }


def _prepare(mission_id: str, request_json: str) -> bool:
    """Build a mission's planner ahead of need (a successor's warm standby)."""
    if mission_id not in _PLANNERS:
        _low_priority(_build, mission_id, request_json)
    return True


def _forget(mission_id: str) -> bool:
    return _PLANNERS.pop(mission_id, None) is not None


def build_key(request_json: str) -> str:
    """What a worker's caches hold for a mission's planner: the map, wind, vehicle and horizon
    (missions that differ only in start, target or weights share their lattices and NLP)."""
    try:
        doc = json.loads(request_json)
    except ValueError:  # the worker will say what is wrong with it
        return hashlib.blake2b(request_json.encode(), digest_size=12).hexdigest()
    if not isinstance(doc, dict):
        doc = {}
    key = [doc.get("map", {}).get(k) for k in ("bounds", "no_fly_zones", "base_stations")]
    key += [doc.get("wind"), doc.get("vehicle"),
            {k: v for k, v in doc.get("planner", {}).items()
             if k in ("preset", "horizon_steps", "step_s", "arrival_radius_m", "solve_budget_s")}]
    return hashlib.blake2b(json.dumps(key, sort_keys=True).encode(), digest_size=12).hexdigest()


@dataclass(frozen=True)
class PoolSettings:
    """Worker processes of one planner (typed settings, passed in)."""

    workers: int = 2
    """Workers kept running."""
    spares: int = 1
    """Extra workers started with the pool and kept, idle, for new maps' builds."""
    max_workers: int | None = None
    """Most workers at once (None: ``workers + spares + 2``)."""
    retire_idle_s: float = 30.0
    """An extra worker with no mission for this long stops."""
    build_nice: int = LOW_PRIORITY_NICE
    """Builds and a worker's start-up run this much nicer than the solves (0: as nice)."""

    @property
    def limit(self) -> int:
        return (self.max_workers if self.max_workers is not None
                else self.workers + self.spares + 2)


@dataclass(order=True)
class _Job:
    deadline: float
    seq: int
    outer: Future[Any] = field(compare=False)
    fn: Callable[..., Any] = field(compare=False)
    args: tuple[Any, ...] = field(compare=False)
    asked: float = field(compare=False, default=0.0)


class _Worker:
    def __init__(self, index: int, ctx: Any, nice: int) -> None:
        self.index = index
        self.executor = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
        self.ready: Future[int] = self.executor.submit(_warm, nice)
        self.pending: list[_Job] = []
        self.running: _Job | None = None
        self.missions: set[str] = set()
        self.standby: set[str] = set()
        """Missions built here as another planner's warm successor (they make no worker busy)."""
        self.keys: set[str] = set()
        self.idle_since = time.monotonic()
        self.retiring = False


class SolverPool:
    """Worker processes with per-worker earliest-deadline-first queues (module docstring)."""

    def __init__(self, settings: PoolSettings | int | None = None,
                 load_of: Callable[[str], float] | None = None,
                 capacity_s_per_s: float | None = None) -> None:
        """``load_of(mission_id)``: a mission's reserved cost (solver-seconds per second);
        ``capacity_s_per_s``: the planner's capacity (default: one per worker)."""
        if isinstance(settings, int):
            settings = PoolSettings(workers=settings)
        self.settings = settings or PoolSettings()
        self._ctx = mp.get_context("spawn")
        self._lock = threading.RLock()
        self._seq = itertools.count()
        n = self.settings.workers + self.settings.spares
        self._workers = [_Worker(i, self._ctx, self.settings.build_nice) for i in range(n)]
        self._next_index = n
        self._assigned: dict[str, _Worker] = {}
        self._load_of = load_of or (lambda _mid: 0.0)
        self._capacity = (capacity_s_per_s if capacity_s_per_s is not None
                          else float(self.settings.workers))
        self.counters = {"jobs": 0, "spawned": 0, "retired": 0, "replaced": 0}
        self._closed = False

    # ------------------------------------------------------------------ lifecycle
    def warm(self) -> list[int]:
        """Wait until every worker has started and imported the planner; their PIDs."""
        return [w.ready.result() for w in list(self._workers)]

    def shutdown(self) -> None:
        """Stop the workers: each finishes (at most) its current job, then exits."""
        with self._lock:
            self._closed = True
            workers = list(self._workers)
            for w in workers:
                for job in w.pending:
                    job.outer.cancel()
                w.pending.clear()
        pids = self.worker_pids()
        for w in workers:
            w.executor.shutdown(wait=True, cancel_futures=True)
        for pid in pids:  # a worker that did not exit (it should have)
            try:
                os.kill(pid, 9)
            except OSError:
                pass

    def worker_pids(self) -> list[int]:
        pids: list[int] = []
        with self._lock:
            workers = list(self._workers)
        for w in workers:
            procs = getattr(w.executor, "_processes", None) or {}
            pids.extend(procs.keys())
        return pids

    def worker_count(self) -> int:
        with self._lock:
            return len(self._workers)

    # ------------------------------------------------------------------ placement
    def _load(self, w: _Worker) -> float:
        return sum(self._load_of(mid) for mid in w.missions)

    def _share(self) -> float:
        """What one worker should carry (solver-seconds per second): the capacity over the
        workers kept running; a worker holding a mission's map takes it only within that."""
        return self._capacity / self.settings.workers

    def _place(self, mission_id: str, key: str | None, standby: bool = False) -> _Worker:
        """The worker a new mission goes to (module docstring); a ``standby`` build goes to a
        worker holding its map or the least-loaded one, never to a new worker. Locked."""
        w = self._assigned.get(mission_id)
        if w is not None:
            if not standby and mission_id in w.standby:
                w.standby.discard(mission_id)
                w.missions.add(mission_id)
            return w
        live = [w for w in self._workers if not w.retiring]
        cost = self._load_of(mission_id)
        share = self._share()
        holders = [w for w in live if key is not None and key in w.keys
                   and (standby or self._load(w) + cost <= share + 1e-12)]
        idle = [w for w in live if not w.missions]
        if holders:
            w = min(holders, key=self._load)
        elif standby:
            w = min(live, key=self._load)
        elif idle:
            w = min(idle, key=lambda w: (not w.ready.done(), w.index))
        elif len(self._workers) < self.settings.limit:
            w = _Worker(self._next_index, self._ctx, self.settings.build_nice)
            self._next_index += 1
            self._workers.append(w)
            self.counters["spawned"] += 1
        else:
            w = min(live, key=self._load)
        (w.standby if standby else w.missions).add(mission_id)
        if key is not None:
            w.keys.add(key)
        self._assigned[mission_id] = w
        return w

    def worker_of(self, mission_id: str) -> int | None:
        """The index of the worker a mission sticks to (None before its first job)."""
        with self._lock:
            w = self._assigned.get(mission_id)
            return None if w is None else w.index

    # ------------------------------------------------------------------ jobs
    def solve(
        self,
        mission_id: str,
        request_json: str,
        state: tuple[float, float, float, float],
        t_s: float,
        *,
        first: bool = False,
        deadline: float | None = None,
    ) -> Future[dict[str, Any]]:
        """One solve in the mission's worker, queued by ``deadline`` (monotonic wall time; a
        ``first`` solve, which builds the planner, defaults to ``FIRST_SOLVE_SLACK_S`` from
        now, a replan to now)."""
        now = time.monotonic()
        if deadline is None:
            deadline = now + (FIRST_SOLVE_SLACK_S if first else 0.0)
        key = build_key(request_json) if first or mission_id not in self._assigned else None
        return self._submit(mission_id, key, deadline, _solve,
                            (mission_id, request_json, state, t_s))

    def prepare(self, mission_id: str, request_json: str) -> Future[bool]:
        """Build a mission's planner ahead of need (queued behind every replan)."""
        return self._submit(mission_id, build_key(request_json),
                            time.monotonic() + HOUSEKEEPING_SLACK_S, _prepare,
                            (mission_id, request_json), standby=True)

    def forget(self, mission_id: str) -> None:
        with self._lock:
            w = self._assigned.pop(mission_id, None)
            if w is None:
                return
            w.missions.discard(mission_id)
            w.standby.discard(mission_id)
            if not w.missions:
                w.idle_since = time.monotonic()
            self._enqueue(w, time.monotonic() + HOUSEKEEPING_SLACK_S, _forget, (mission_id,))

    def _submit(self, mission_id: str, key: str | None, deadline: float,
                fn: Callable[..., Any], args: tuple[Any, ...], standby: bool = False
                ) -> Future[Any]:
        with self._lock:
            if self._closed:
                f: Future[Any] = Future()
                f.set_exception(RuntimeError("the solver pool is shut down"))
                return f
            w = self._place(mission_id, key, standby)
            return self._enqueue(w, deadline, fn, args)

    def _enqueue(self, w: _Worker, deadline: float, fn: Callable[..., Any],
                 args: tuple[Any, ...]) -> Future[Any]:
        outer: Future[Any] = Future()
        heapq.heappush(w.pending, _Job(deadline, next(self._seq), outer, fn, args,
                                       time.monotonic()))
        self._pump(w)
        return outer

    def queued(self) -> dict[int, int]:
        """Jobs waiting (not running) per worker index."""
        with self._lock:
            return {w.index: len(w.pending) for w in self._workers}

    def _pump(self, w: _Worker) -> None:
        """Start the worker's most urgent job if it is free (locked)."""
        if w.running is not None or not w.pending or self._closed:
            return
        job = heapq.heappop(w.pending)
        if job.outer.cancelled():
            self._pump(w)
            return
        w.running = job
        self.counters["jobs"] += 1
        try:
            inner = w.executor.submit(job.fn, *job.args)
        except Exception:  # a broken or shut-down executor: replace the process, retry once
            self._replace(w)
            try:
                inner = w.executor.submit(job.fn, *job.args)
            except Exception as exc:
                w.running = None
                job.outer.set_exception(exc)
                self._pump(w)
                return
        inner.add_done_callback(functools.partial(self._done, w, job))

    def _done(self, w: _Worker, job: _Job, inner: Future[Any]) -> None:
        from concurrent.futures.process import BrokenProcessPool

        exc = inner.exception() if not inner.cancelled() else RuntimeError("cancelled")
        with self._lock:
            if w.running is job:
                w.running = None
            if isinstance(exc, BrokenProcessPool):
                self._replace(w)
            self._pump(w)
        if job.outer.cancelled():
            return
        if exc is not None:
            job.outer.set_exception(exc)
        else:
            job.outer.set_result(inner.result())

    def _replace(self, w: _Worker) -> None:
        """A dead worker process: a new one in its place (its planners are rebuilt on demand;
        locked)."""
        try:
            w.executor.shutdown(wait=False, cancel_futures=True)
        except Exception:
            pass
        w.executor = ProcessPoolExecutor(max_workers=1, mp_context=self._ctx)
        w.ready = w.executor.submit(_warm, self.settings.build_nice)
        w.keys.clear()
        self.counters["replaced"] += 1

    def maintain(self) -> None:
        """Retire extra workers idle for ``retire_idle_s`` (call now and then)."""
        now = time.monotonic()
        retire: list[_Worker] = []
        with self._lock:
            for w in list(self._workers):
                keep = self.settings.workers + self.settings.spares
                if (len(self._workers) - len(retire) > keep and not w.missions
                        and w.running is None and not w.pending and w.ready.done()
                        and now - w.idle_since > self.settings.retire_idle_s):
                    w.retiring = True
                    retire.append(w)
            for w in retire:
                self._workers.remove(w)
                self.counters["retired"] += 1
        for w in retire:
            w.executor.shutdown(wait=False)
