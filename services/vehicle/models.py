"""The aircraft a simulated vehicle flies: the GTM with its longitudinal autopilot, or the bare
lateral kinematics (``--model kinematic``, for load tests and as the planner's own model)."""

from __future__ import annotations

import math
from typing import Any, Protocol

from schemas import MissionRequest
from simulator.lateral import LateralParams, LateralState, rk4_step, start_state


class FlownAircraft(Protocol):
    @property
    def lateral(self) -> LateralState: ...

    def step(self, phi_cmd_rad: float, dt_s: float) -> None: ...

    def telemetry_fields(self) -> dict[str, Any]: ...


class KinematicAircraft:
    """Paper eq. (24), (28)–(29) integrated with RK4 at 100 Hz; constant airspeed and altitude."""

    SUBSTEP_S = 0.01

    def __init__(self, request: MissionRequest) -> None:
        v = request.vehicle
        self.params = LateralParams(
            airspeed_m_s=v.airspeed_m_s,
            roll_time_constant_s=v.roll_time_constant_s,
            bank_limit_rad=math.radians(v.bank_limit_deg),
        )
        self.wind = request.wind.components_m_s
        s = request.start
        self.lateral = start_state(s)
        self.altitude_m = request.altitude_m

    def step(self, phi_cmd_rad: float, dt_s: float) -> None:
        n = max(1, round(dt_s / self.SUBSTEP_S))
        for _ in range(n):
            self.lateral = rk4_step(self.lateral, phi_cmd_rad, dt_s / n, self.params, *self.wind)

    def telemetry_fields(self) -> dict[str, Any]:
        s = self.lateral
        return {
            "x_m": s.x_m,
            "y_m": s.y_m,
            "heading_deg": math.degrees(s.psi_rad),
            "roll_deg": math.degrees(s.phi_rad),
            "airspeed_m_s": self.params.airspeed_m_s,
            "altitude_m": self.altitude_m,
            "wind_x_m_s": self.wind[0],
            "wind_y_m_s": self.wind[1],
        }


def make_aircraft(request: MissionRequest, model: str, controller: str = "mpc") -> FlownAircraft:
    """``gtm``: the GTM T-2 plant with the longitudinal MPC (or LQR); ``kinematic``: eq. (29)."""
    if model == "kinematic":
        return KinematicAircraft(request)
    if model == "gtm":
        from services.vehicle.gtm_adapter import GtmAircraft

        return GtmAircraft(request, controller)
    raise ValueError(f"model: unknown aircraft model {model!r} (gtm or kinematic)")
