"""Admission by cost: what a planner can afford, in solver-seconds per second of wall time.

A mission costs ``job_s × speed / period`` solver-seconds per second: ``job_s`` the worker's CPU
time for one replan (solve, checks, fallbacks; CPU, not wall time, so that a machine busy with
other work does not make every mission look dearer), ``period`` its replan period in mission
time and
``speed`` how fast its vehicle's clock runs against the wall clock (a fleet at ``--speed K``
makes every mission K times dearer; learnt from the telemetry's ``t_s`` against arrival times).
Each planner has a ``capacity()`` in the same unit: its workers × the share of a core each may
use, × the share of the CPU its workers actually get (CPU time over wall time of their replans,
a moving average: on a machine other work keeps busy, a replan of 20 ms of CPU took 100 ms of
wall time, and the planner admits that much less). A new mission is admitted when the
reservations of the missions this planner owns plus the new one's stay within the capacity;
otherwise the planner answers ``busy``.

A mission's reservation (its *budget*) is its expected cost times ``headroom``: predicted from
its horizon nodes and planned zones before it has flown (scaled by what this planner's earlier
missions measured against their predictions, so the prior follows the machine), then set from
its own first ``calibrate_solves`` replans. A mission whose measured cost later exceeds its
budget by more than ``overrun`` takes more capacity if there is some; otherwise it degrades
alone (a longer replan period, up to ``MAX_REPLAN_PERIOD_S``), and when even that is over
budget it is failed with the figures; it never takes the other missions' reservations.

This object is what other code reads (``capacity()``, ``admitted_cost()``,
``measured_cost()``, ``snapshot()``): e.g. ownership across planners can compare admitted cost
with capacity without knowing how costs are estimated. Thread-safe; no I/O; the clock is
passed in.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Literal

from schemas import MissionRequest
from schemas.common import MAX_REPLAN_PERIOD_S

DEGRADE_FACTOR = 1.5
"""A degraded mission's replan period grows by this factor per step."""
EWMA = 0.2
"""Weight of the newest replan in a mission's measured job time."""
SHARE_EWMA = 0.05
"""Weight of the newest replan in the CPU share the workers get (slow: the capacity follows
the machine, not one replan)."""
MIN_SHARE = 0.1
"""The capacity never falls below this share of the configured one."""
SPEED_WINDOW_S = 3.0
"""Wall seconds of telemetry over which a vehicle's clock speed is measured: samples reach a busy
planner up to a few hundred milliseconds late, which must not read as a faster fleet (over 1 s
a 0.4 s delay read ×1.4 at ×1 and withdrew a mission)."""
DEFAULT_NODES = 24
"""Nodes of the default horizon (6 s at 0.25 s), the unit of the prior."""


@dataclass(frozen=True)
class AdmissionSettings:
    """How a planner prices missions (typed settings, passed in)."""

    workers: int = 2
    utilisation: float = 0.6
    """Share of one core each worker's solves may use: the rest is left for the vehicles,
    the router, other services on the machine, and timing noise."""
    capacity_s_per_s: float | None = None
    """Capacity in solver-seconds per second; None: ``workers × utilisation``."""
    prior_job_s: float = 0.013
    """Worker CPU time of one replan of a default-horizon mission on a map with few zones
    (11.4–14.2 ms mean over five load-benchmark flights offline: median 8.5–9.4 ms, p90
    18–26 ms near the target)."""
    prior_node_job_s: float = 0.00035
    """... and per horizon node beyond ``DEFAULT_NODES`` (16.8 ms at 48 nodes, 28.9 at 80)."""
    prior_zone_job_s: float = 0.000017
    """... and per planned no-fly zone (the rollout checks: 31.7 ms at 1,000 zones, 187 at
    10,000)."""
    headroom: float = 1.3
    """A mission's budget is its expected cost times this (a default flight's mean replan is
    1.1–1.3 times that of its first eight)."""
    probation: float = 1.5
    """... and, until its own replans have set it, times this too (a burst of new missions
    is admitted on a prior, before the machine has shown what they cost)."""
    calibrate_solves: int = 8
    """The budget is set from the mission's own first this-many replans."""
    overrun: float = 1.5
    """A mission is over its budget when its measured replans cost more than this times it
    (a flight's replans near zones and the target cost more than on its first straight leg:
    ordinary missions stay within 1.5 × 1.5 of their first replans)."""
    speed_prior: float = 1.0
    """The clock speed assumed for a vehicle before its telemetry says (at least; a faster
    fleet seen recently raises it)."""
    max_missions: int | None = None
    """Optionally also a cap on the number of missions."""

    def capacity(self) -> float:
        if self.capacity_s_per_s is not None:
            return self.capacity_s_per_s
        return self.workers * self.utilisation


@dataclass
class MissionCost:
    """One mission's price (all times in seconds)."""

    mission_id: str
    predicted_job_s: float
    budget_job_s: float
    period_s: float
    base_period_s: float
    speed: float
    measured_job_s: float | None = None
    solves: int = 0
    calibrated: bool = False
    speed_measured: bool = False
    anchor: tuple[float, float] | None = None
    """(t_s, wall) at the start of the current speed window."""
    over: int = 0
    """Consecutive replans over budget at the longest period."""

    @property
    def expected_job_s(self) -> float:
        return self.measured_job_s if self.measured_job_s is not None else self.predicted_job_s

    @property
    def reserved(self) -> float:
        """Reserved solver-seconds per second."""
        return self.budget_job_s * self.speed / self.period_s

    @property
    def measured(self) -> float:
        """Measured (or, before any replan, expected) solver-seconds per second."""
        return self.expected_job_s * self.speed / self.period_s


Verdict = Literal["ok", "grown", "degraded", "failed"]


@dataclass
class Decision:
    """What a replan's measurement means for its mission."""

    verdict: Verdict
    period_s: float
    reason: str = ""


@dataclass
class AdmissionControl:
    """The cost ledger of one planner (module docstring)."""

    settings: AdmissionSettings = field(default_factory=AdmissionSettings)

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._missions: dict[str, MissionCost] = {}
        self._ratio: float | None = None
        """Measured / predicted job time of this planner's calibrated missions (EWMA)."""
        self._fleet_speed: dict[str, float] = {}
        """Last measured clock speed per mission (kept after the mission ends, bounded)."""
        self._share = 1.0
        """CPU time over wall time of the workers' replans (moving average)."""

    # ------------------------------------------------------------------ figures
    def capacity(self) -> float:
        """Solver-seconds per second this planner may spend: the configured capacity times the
        CPU share its workers get."""
        return self.settings.capacity() * self._share

    def configured_capacity(self) -> float:
        """The capacity the planner was given (workers × utilisation, or ``capacity_s_per_s``)."""
        return self.settings.capacity()

    def cpu_share(self) -> float:
        """CPU time over wall time of the workers' replans (1: the machine is theirs)."""
        return self._share

    def admitted_cost(self) -> float:
        """Solver-seconds per second reserved by the missions this planner flies."""
        with self._lock:
            return sum(m.reserved for m in self._missions.values())

    def measured_cost(self) -> float:
        """Solver-seconds per second the missions spend, as measured (expected before their
        first replan)."""
        with self._lock:
            return self._measured()

    def _measured(self) -> float:
        return sum(m.measured for m in self._missions.values())

    def missions(self) -> int:
        with self._lock:
            return len(self._missions)

    def snapshot(self) -> dict[str, object]:
        """Every figure of the ledger, for logs, status and other planners."""
        with self._lock:
            per = {mid: {"reserved": round(m.reserved, 4), "measured": round(m.measured, 4),
                         "job_ms": round(1e3 * m.expected_job_s, 2),
                         "budget_job_ms": round(1e3 * m.budget_job_s, 2),
                         "period_s": m.period_s, "speed": round(m.speed, 3)}
                   for mid, m in self._missions.items()}
            return {"capacity": self.capacity(), "cpu_share": round(self._share, 3),
                    "admitted": round(sum(m.reserved for m in self._missions.values()), 4),
                    "measured": round(sum(m.measured for m in self._missions.values()), 4),
                    "missions": per}

    def cost(self, mission_id: str) -> MissionCost | None:
        with self._lock:
            return self._missions.get(mission_id)

    # ------------------------------------------------------------------ prices
    def fleet_speed(self) -> float:
        """The clock speed to assume for a vehicle not yet measured: the fastest seen."""
        with self._lock:
            return max([self.settings.speed_prior, *self._fleet_speed.values()])

    def predict_job_s(self, planned: MissionRequest, nodes: int) -> float:
        """Expected worker time of one replan of ``planned`` (the request the workers get)."""
        s = self.settings
        raw = (s.prior_job_s + s.prior_node_job_s * max(0, nodes - DEFAULT_NODES)
               + s.prior_zone_job_s * len(planned.map.no_fly_zones))
        with self._lock:
            ratio = self._ratio
        return raw * (ratio if ratio is not None else 1.0)

    def quote(self, planned: MissionRequest, nodes: int) -> MissionCost:
        """The price of a new mission (not yet admitted)."""
        job = self.predict_job_s(planned, nodes)
        period = planned.planner.replan_period_s
        s = self.settings
        return MissionCost(mission_id=planned.mission_id, predicted_job_s=job,
                           budget_job_s=job * s.headroom * s.probation, period_s=period,
                           base_period_s=period, speed=self.fleet_speed())

    def admit(self, quote: MissionCost) -> str | None:
        """Reserve ``quote``; None when admitted, else the reason for ``busy``."""
        with self._lock:
            if quote.mission_id in self._missions:
                return None
            cap = self.capacity()
            used = sum(m.reserved for m in self._missions.values())
            n = len(self._missions)
            limit = self.settings.max_missions
            if limit is not None and n >= limit:
                return (f"flying {n} missions (limit {limit}); retry later or add a planner")
            if used + quote.reserved > cap + 1e-12:
                return (f"its capacity is {cap:.3g} solver-s/s; the {n} missions it flies "
                        f"reserve {used:.3g} and this one would need {quote.reserved:.3g} "
                        f"({1e3 * quote.budget_job_s:.1f} ms a replan every "
                        f"{quote.period_s:g} s at ×{quote.speed:g} speed); retry later, "
                        f"lengthen replan_period_s or add a planner")
            self._missions[quote.mission_id] = quote
            return None

    def adopt(self, quote: MissionCost) -> None:
        """Reserve a mission taken over from a planner that left, whatever the capacity (it
        is flying: refusing it would ground nothing)."""
        with self._lock:
            self._missions.setdefault(quote.mission_id, quote)

    def release(self, mission_id: str) -> None:
        with self._lock:
            m = self._missions.pop(mission_id, None)
            if m is not None and m.speed_measured:
                self._fleet_speed[mission_id] = m.speed
                while len(self._fleet_speed) > 64:
                    self._fleet_speed.pop(next(iter(self._fleet_speed)))

    # ------------------------------------------------------------------ measurements
    def observe_clock(self, mission_id: str, t_s: float, wall_s: float) -> None:
        """A telemetry sample of the mission's vehicle: mission time ``t_s`` at ``wall_s``."""
        with self._lock:
            m = self._missions.get(mission_id)
            if m is None or t_s <= 0.0:
                return
            if m.anchor is None:
                m.anchor = (t_s, wall_s)
                return
            t0, w0 = m.anchor
            if wall_s - w0 < SPEED_WINDOW_S:
                return
            speed = max(1e-3, (t_s - t0) / (wall_s - w0))
            m.speed = speed if not m.speed_measured else 0.5 * (m.speed + speed)
            m.speed_measured = True
            m.anchor = (t_s, wall_s)
            self._fleet_speed[mission_id] = m.speed

    def observe_replan(self, mission_id: str, job_s: float, wall_window_s: float | None = None,
                       wall_s: float | None = None) -> Decision:
        """One replan took ``job_s`` of worker CPU time (``wall_s`` of wall time);
        ``wall_window_s`` is the wall time its result had before the next replan was due.
        Returns what the mission must do."""
        s = self.settings
        with self._lock:
            if wall_s is not None and wall_s > 0.0:
                share = min(1.0, max(MIN_SHARE, job_s / wall_s))
                self._share = (1 - SHARE_EWMA) * self._share + SHARE_EWMA * share
            m = self._missions.get(mission_id)
            if m is None:
                return Decision("ok", 0.0)
            m.solves += 1
            m.measured_job_s = job_s if m.measured_job_s is None else (
                (1 - EWMA) * m.measured_job_s + EWMA * job_s)
            if not m.calibrated:
                if m.solves < s.calibrate_solves:
                    return Decision("ok", m.period_s)
                m.calibrated = True
                ratio = m.measured_job_s / max(1e-9, m.predicted_job_s)
                self._ratio = ratio if self._ratio is None else 0.7 * self._ratio + 0.3 * ratio
                # the budget follows the measurement (as long as the planner can afford it);
                # not below the prior: the first replans fly the easy straight leg
                wanted = max(m.measured_job_s, m.predicted_job_s) * s.headroom
                if wanted <= m.budget_job_s or self._affords(m, wanted):
                    m.budget_job_s = wanted
                    return Decision("ok", m.period_s)
            late = wall_window_s is not None and job_s > wall_window_s > 0.0
            if m.measured_job_s <= m.budget_job_s * s.overrun and not late:
                m.over = 0
                return Decision("ok", m.period_s)
            wanted = max(m.measured_job_s, job_s if late else 0.0) * s.headroom
            if not late and self._affords(m, wanted):
                m.budget_job_s = wanted
                return Decision("grown", m.period_s)
            if m.period_s < MAX_REPLAN_PERIOD_S - 1e-9:
                m.period_s = min(MAX_REPLAN_PERIOD_S, m.period_s * DEGRADE_FACTOR)
                m.over = 0
                return Decision("degraded", m.period_s,
                                f"replans take {1e3 * m.measured_job_s:.1f} ms against a "
                                f"budget of {1e3 * m.budget_job_s:.1f} ms: replan period "
                                f"{m.period_s:g} s")
            m.over += 1
            if m.over < s.calibrate_solves:
                return Decision("ok", m.period_s)
            if self._measured() <= self.capacity():
                m.over = 0  # its overrun takes nothing the others need: it flies on, degraded
                return Decision("ok", m.period_s)
            return Decision("failed", m.period_s,
                            f"its replans take {1e3 * m.measured_job_s:.1f} ms of solver time "
                            f"(budget {1e3 * m.budget_job_s:.1f} ms) even at the longest "
                            f"replan period {m.period_s:g} s at ×{m.speed:.2g} speed: over its "
                            f"share of the planner, which keeps the other missions on time")

    def _affords(self, m: MissionCost, budget_job_s: float) -> bool:
        """Whether the capacity holds ``m`` at ``budget_job_s`` next to the others (locked)."""
        others = sum(o.reserved for o in self._missions.values() if o is not m)
        return others + budget_job_s * m.speed / m.period_s <= self.capacity() + 1e-12

    def speed_of(self, mission_id: str) -> float:
        """The mission's clock speed (the fleet's prior before it is measured)."""
        with self._lock:
            m = self._missions.get(mission_id)
            return m.speed if m is not None else max(
                [self.settings.speed_prior, *self._fleet_speed.values()])

    def period_of(self, mission_id: str, default: float) -> float:
        with self._lock:
            m = self._missions.get(mission_id)
            return m.period_s if m is not None else default


def wall_window_s(period_s: float, speed: float) -> float:
    """Wall seconds between two replans of a mission."""
    return period_s / max(speed, 1e-9) if math.isfinite(speed) else period_s
