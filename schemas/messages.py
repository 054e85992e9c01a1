"""Messages on the bus: plans, telemetry, status, errors, metrics."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from schemas.common import BusMessage, Identifier, NonNegative, StrictModel
from schemas.mission import MissionRequest


class Waypoint(StrictModel):
    x_m: float
    y_m: float


class HorizonState(StrictModel):
    """One predicted node of the receding horizon (paper eq. 30 states)."""

    t_s: float
    x_m: float
    y_m: float
    heading_deg: float
    roll_deg: float
    roll_cmd_deg: float


class SolveStats(StrictModel):
    """How the plan was obtained. ``fallback`` is true when the solver's answer was not used."""

    status: str
    solve_ms: NonNegative
    iterations: int = Field(default=0, ge=0)
    fallback: bool = False
    fallbacks_total: int = Field(default=0, ge=0)
    deadline_misses_total: int = Field(default=0, ge=0)
    objective: float | None = None


class Plan(BusMessage):
    """A planned horizon (``skytether/v1/missions/{id}/plan``); the vehicle flies the newest.

    Replicas may briefly both publish while the planner set changes: a planner continues the
    ``sequence`` from the highest it has seen, and the vehicle flies the plan with the highest
    ``sequence`` (for equal sequences, the lexically smallest ``planner_id``).
    """

    mission_id: Identifier
    planner_id: str = Field(min_length=1, max_length=128)
    sequence: int = Field(ge=0)
    valid_from_s: float = Field(ge=0.0)
    step_s: float = Field(gt=0.0)
    waypoints: list[Waypoint] = Field(default_factory=list, max_length=100_000)
    horizon: list[HorizonState] = Field(default_factory=list, max_length=100_000)
    solve: SolveStats


class Telemetry(BusMessage):
    """Vehicle state at 20 Hz (``skytether/v1/vehicles/{id}/telemetry``).

    Angles: heading ψ counter-clockwise from +x (East); roll φ positive in a left
    (counter-clockwise) turn, so that ψ̇ = g tan φ / v (paper eq. 24).
    """

    vehicle_id: Identifier
    mission_id: Identifier
    seq: int = Field(ge=0)
    t_s: float = Field(ge=0.0)
    x_m: float
    y_m: float
    altitude_m: float = 0.0
    heading_deg: float
    roll_deg: float
    airspeed_m_s: float
    alpha_deg: float = 0.0
    pitch_deg: float = 0.0
    pitch_rate_deg_s: float = 0.0
    thrust_n: float = 0.0
    elevator_deg: float = 0.0
    throttle_pct: float = 0.0
    wind_x_m_s: float = 0.0
    wind_y_m_s: float = 0.0
    connected: bool
    serving_station: str | None = None
    mode: Literal["waiting", "tracking", "loiter", "avoid", "done"] = "tracking"
    """waiting: on the ground for the first plan; loiter: no fresh plan for 1 s; avoid: the
    vehicle's geofence overrode the command (it left no way out of a no-fly zone); done: arrived."""
    plan_sequence: int | None = None
    airspeed_ref_m_s: float | None = None
    pitch_ref_deg: float | None = None


ErrorCode = Literal[
        "invalid_json",
        "invalid_request",
        "schema_version",
        "duplicate_mission",
        "unknown_mission",
        "unknown_vehicle",
        "payload_too_large",
        "busy",
        "infeasible",
        "internal",
        "export_failed",
        "unauthorized",
    ]
"""The stable error codes of the contract (docs/bus.md)."""


class ErrorReply(BusMessage):
    """A structured error: ``code`` is stable, ``field`` the dotted path of the bad field."""

    code: ErrorCode
    message: str
    field: str | None = None
    mission_id: str | None = None


class MissionMetrics(StrictModel):
    """Figures of one flown mission (planners/metrics); audit recomputes them from telemetry."""

    reached: bool
    flight_time_s: NonNegative
    disconnection_time_s: NonNegative
    longest_outage_s: NonNegative
    path_length_m: NonNegative
    min_nfz_clearance_m: float | None
    nfz_incursions: int = Field(ge=0)
    time_at_bank_limit_s: NonNegative = 0.0
    outside_area_s: NonNegative = 0.0
    """Time outside the operating area (eq. 49), by the same midpoint rule as disconnection."""
    solves: int = Field(default=0, ge=0)
    solve_ms: dict[str, float] = Field(default_factory=dict)
    fallbacks: int = Field(default=0, ge=0)


MissionState = Literal[
    "accepted", "planning", "flying", "completed", "failed", "aborted", "rejected"
]
TERMINAL_STATES: frozenset[str] = frozenset({"completed", "failed", "aborted", "rejected"})


class MissionStatus(BusMessage):
    """A mission's state (``skytether/v1/missions/{id}/status``), sent on every transition."""

    mission_id: str = Field(min_length=1, max_length=256)
    state: MissionState
    reason: str | None = None
    t_s: float = Field(default=0.0, ge=0.0)
    planner_id: str | None = None
    error: ErrorReply | None = None
    warnings: list[str] = Field(default_factory=list)
    metrics: MissionMetrics | None = None


class MissionRecord(BusMessage):
    """Answer of the ``skytether/v1/missions/{id}`` queryable."""

    request: MissionRequest
    status: MissionStatus
    last_plan: Plan | None = None
