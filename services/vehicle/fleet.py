"""The vehicle service's aircraft, stepped together once per tick.

``GtmFleet`` (``--model gtm``) keeps every mission's GTM T-2 in one ``simulator.fleet.Fleet``
and advances all of them in one call; ``LoopFleet`` steps aircraft objects one by one (the
bare lateral kinematics of ``--model kinematic``, or any ``FlownAircraft``). Both hand out, per
mission, an object with the ``FlownAircraft`` read-outs the service publishes.

Thread rule: ``build`` may run in a mission's spawn thread (it holds no lock while it trims and
linearises); ``add``, ``remove`` and ``step`` take the fleet's own lock, so an aircraft joins
or leaves between two ticks, never during one.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from schemas import MissionRequest
from services.vehicle.gtm_adapter import aircraft_spec
from services.vehicle.models import FlownAircraft, KinematicAircraft
from simulator.fleet import Fleet, FleetSettings, PreparedAircraft
from simulator.lateral import LateralState


class VehicleFleet(Protocol):
    """What the service needs from its aircraft: build one per mission, step them all."""

    def build(self, request: MissionRequest) -> object: ...

    def add(self, mission_id: str, built: object) -> FlownAircraft: ...

    def remove(self, mission_id: str) -> None: ...

    def step(self, commands: Mapping[str, float], dt_s: float) -> None: ...


class FleetMember:
    """One mission's aircraft inside a ``GtmFleet``: the ``FlownAircraft`` read-outs."""

    def __init__(self, fleet: Fleet, mission_id: str) -> None:
        self._fleet = fleet
        self._id = mission_id

    @property
    def lateral(self) -> LateralState:
        return self._fleet.lateral(self._id)

    def step(self, phi_cmd_rad: float, dt_s: float) -> None:
        """This aircraft alone (the service steps the whole fleet instead)."""
        self._fleet.step({self._id: phi_cmd_rad}, dt_s)

    def telemetry_fields(self) -> dict[str, Any]:
        return self._fleet.telemetry_fields(self._id)


class GtmFleet:
    """Every mission's GTM T-2 (``simulator.fleet.Fleet``), stepped in one call per tick."""

    def __init__(self, controller: str = "mpc", settings: FleetSettings | None = None) -> None:
        if controller not in ("mpc", "lqr"):
            raise ValueError(f"controller: {controller!r} is not mpc or lqr")
        self.controller = controller
        self.fleet = Fleet(settings)
        self._lock = threading.Lock()

    def build(self, request: MissionRequest) -> PreparedAircraft:
        return self.fleet.prepare(aircraft_spec(request, self.controller))

    def add(self, mission_id: str, built: object) -> FlownAircraft:
        if not isinstance(built, PreparedAircraft):
            raise TypeError("built: not an aircraft built by this fleet")
        with self._lock:
            self.fleet.insert(mission_id, built)
        return FleetMember(self.fleet, mission_id)

    def remove(self, mission_id: str) -> None:
        with self._lock:
            if mission_id in self.fleet:
                self.fleet.remove(mission_id)

    def step(self, commands: Mapping[str, float], dt_s: float) -> None:
        with self._lock:
            self.fleet.step(commands, dt_s)


class LoopFleet:
    """Aircraft objects stepped one after another (``make`` builds one per mission)."""

    def __init__(self, make: Callable[[MissionRequest], FlownAircraft]) -> None:
        self._make = make
        self._aircraft: dict[str, FlownAircraft] = {}
        self._lock = threading.Lock()

    def build(self, request: MissionRequest) -> FlownAircraft:
        return self._make(request)

    def add(self, mission_id: str, built: object) -> FlownAircraft:
        aircraft: FlownAircraft = built  # type: ignore[assignment]
        with self._lock:
            if mission_id in self._aircraft:
                raise ValueError(f"aircraft {mission_id!r} is already in the fleet")
            self._aircraft[mission_id] = aircraft
        return aircraft

    def remove(self, mission_id: str) -> None:
        with self._lock:
            self._aircraft.pop(mission_id, None)

    def step(self, commands: Mapping[str, float], dt_s: float) -> None:
        with self._lock:
            for mission_id, cmd in commands.items():
                self._aircraft[mission_id].step(cmd, dt_s)


def make_fleet(model: str, controller: str = "mpc") -> VehicleFleet:
    """``gtm``: the batched GTM T-2 fleet with the longitudinal MPC (or LQR); ``kinematic``:
    the bare lateral kinematics of eq. (29), one aircraft after another."""
    if model == "kinematic":
        return LoopFleet(KinematicAircraft)
    if model == "gtm":
        return GtmFleet(controller)
    raise ValueError(f"model: unknown aircraft model {model!r} (gtm or kinematic)")
