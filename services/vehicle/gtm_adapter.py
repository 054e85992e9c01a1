"""The vehicle service's default aircraft: the GTM T-2 plant with its longitudinal autopilot
(simulator/aircraft.py) flying the mission's lateral commands."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from schemas import MissionRequest
from simulator.aircraft import Aircraft
from simulator.fleet import AircraftSpec
from simulator.lateral import LateralParams, LateralState, start_state


def aircraft_spec(request: MissionRequest, controller: str = "mpc") -> AircraftSpec:
    """The mission's aircraft: its airspeed, roll lag, bank limit, wind, turbulence and seed,
    at its start pose and altitude."""
    v, s, w = request.vehicle, request.start, request.wind
    return AircraftSpec(
        controller=controller,  # type: ignore[arg-type]
        wind=w.components_m_s,
        turbulence=None if w.turbulence == "none" else w.turbulence,
        seed=w.seed,
        start=start_state(s),
        lateral=LateralParams(airspeed_m_s=v.airspeed_m_s,
                              roll_time_constant_s=v.roll_time_constant_s,
                              bank_limit_rad=math.radians(v.bank_limit_deg)),
        altitude_m=request.altitude_m,
    )


class GtmAircraft:
    def __init__(self, request: MissionRequest, controller: str = "mpc") -> None:
        spec = aircraft_spec(request, controller)
        self._aircraft = Aircraft(**{f.name: getattr(spec, f.name)
                                     for f in dataclasses.fields(spec)})

    @property
    def lateral(self) -> LateralState:
        return self._aircraft.lateral

    def step(self, phi_cmd_rad: float, dt_s: float) -> None:
        self._aircraft.step(phi_cmd_rad, dt_s)

    def telemetry_fields(self) -> dict[str, Any]:
        return self._aircraft.telemetry_fields()
