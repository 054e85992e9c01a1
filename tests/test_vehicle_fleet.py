"""The vehicle service's tick through its fleet: the batched GTM fleet publishes what the
per-aircraft loop of GTM aircraft published, mission by mission (tolerance: tests/test_fleet.py).

No bus here: ``_tick`` is driven directly and each mission's telemetry publisher is a recording
sink; the bus path is covered by tests/test_vehicle_service.py and the e2e tests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.geofence import Geofence
from schemas import HorizonState, MissionRequest, Plan, SolveStats, Telemetry
from services.bus.codec import decode
from services.vehicle.fleet import GtmFleet, LoopFleet, VehicleFleet, make_fleet
from services.vehicle.models import KinematicAircraft, make_aircraft
from services.vehicle.service import SimVehicle, VehicleService, VehicleSettings

from conftest import quick_mission

TOL = 1e-8


class Sink:
    def __init__(self) -> None:
        self.sent: list[Telemetry] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(decode(payload, Telemetry))

    def undeclare(self) -> None:
        pass


def turning_plan(req: MissionRequest, t0: float, roll_deg: float) -> Plan:
    """A 6 s horizon from the aircraft's start pose, banked at ``roll_deg``."""
    s = req.start
    nodes = [HorizonState(t_s=t0 + 0.05 * k, x_m=s.x_m, y_m=s.y_m,
                          heading_deg=s.heading_deg + 0.8 * roll_deg * 0.05 * k,
                          roll_deg=roll_deg, roll_cmd_deg=roll_deg)
             for k in range(120)]  # fmt: skip
    return Plan(mission_id=req.mission_id, planner_id="test", sequence=round(t0 * 20),
                valid_from_s=t0, step_s=0.05, horizon=nodes,
                solve=SolveStats(status="test", solve_ms=0.0))  # fmt: skip


def missions() -> list[MissionRequest]:
    base = quick_mission("m0", "uav0")
    out = []
    for i, (wind, turb) in enumerate([((0.0, 0.0), "none"), ((5.0, 30.0), "light"),
                                      ((8.0, 200.0), "moderate"), ((3.0, 90.0), "none")]):
        doc = base.model_dump()  # type: ignore[attr-defined]
        doc["mission_id"], doc["vehicle_id"] = f"m{i}", f"uav{i}"
        doc["wind"] = {"speed_m_s": wind[0], "towards_deg": wind[1], "turbulence": turb,
                       "seed": 10 + i}  # fmt: skip
        out.append(MissionRequest.model_validate(doc))
    return out


def fly(fleet: VehicleFleet) -> dict[str, list[Telemetry]]:
    """Four missions for 12 s: m3 waits for its first plan until 2 s; m1's plans stop at 6 s
    (it loiters); m2 ends at 8 s (its aircraft leaves the fleet)."""
    svc = VehicleService(None, "test", VehicleSettings(model="gtm"),  # type: ignore[arg-type]
                         fleet=fleet)
    sinks = {}
    for req in missions():
        mid = req.mission_id
        aircraft = fleet.add(mid, fleet.build(req))
        sinks[mid] = Sink()
        svc._publishers[mid] = sinks[mid]
        svc.vehicles[mid] = SimVehicle(request=req, aircraft=aircraft, geofence=Geofence(req))
    for k in range(240):
        t = k * 0.05
        for i, (mid, v) in enumerate(list(svc.vehicles.items())):
            if k % 5 == 0 and not (mid == "m3" and t < 2.0) and not (mid == "m1" and t > 6.0):
                v.plan = turning_plan(v.request, v.t_s, (-1) ** i * 10.0 * (1 + i))
            if mid == "m2" and t >= 8.0:
                v.finished = True
        svc._tick()
        svc.counters["ticks"] += 1
    assert set(svc.vehicles) == {"m0", "m1", "m3"}
    return {mid: s.sent for mid, s in sinks.items()}


def test_the_batched_fleet_publishes_what_the_per_aircraft_loop_published() -> None:
    batched = fly(GtmFleet())
    loop = fly(LoopFleet(lambda r: make_aircraft(r, "gtm")))
    assert batched.keys() == loop.keys()
    for mid, tel in loop.items():
        got = batched[mid]
        assert [(t.seq, t.t_s, t.mode, t.plan_sequence) for t in got] == [
            (t.seq, t.t_s, t.mode, t.plan_sequence) for t in tel
        ], mid
        a = np.array([[t.x_m, t.y_m, t.heading_deg, t.roll_deg, t.altitude_m, t.airspeed_m_s,
                       t.pitch_deg or 0.0, t.throttle_pct or 0.0] for t in tel])  # fmt: skip
        b = np.array([[t.x_m, t.y_m, t.heading_deg, t.roll_deg, t.altitude_m, t.airspeed_m_s,
                       t.pitch_deg or 0.0, t.throttle_pct or 0.0] for t in got])  # fmt: skip
        assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))) <= TOL, mid
    modes = {t.mode for t in loop["m1"]}
    assert {"tracking", "loiter"} <= modes  # the scenario exercised the loiter
    assert loop["m3"][0].mode == "waiting" and loop["m2"][-1].mode == "done"
    moved = [math.hypot(t.x_m - tel[0].x_m, t.y_m - tel[0].y_m) for tel in loop.values()
             for t in tel[-1:]]  # fmt: skip
    assert min(moved) > 50.0  # every aircraft flew


def test_make_fleet_builds_the_model_asked_for() -> None:
    assert isinstance(make_fleet("gtm"), GtmFleet)
    assert isinstance(make_fleet("gtm", "lqr"), GtmFleet)
    kin = make_fleet("kinematic")
    assert isinstance(kin, LoopFleet)
    req = missions()[1]
    assert isinstance(kin.add("m1", kin.build(req)), KinematicAircraft)
    with pytest.raises(ValueError, match="model"):
        make_fleet("balloon")
    with pytest.raises(ValueError, match="controller"):
        GtmFleet("pid")
    g = GtmFleet()
    with pytest.raises(TypeError, match="built"):
        g.add("x", object())
    with pytest.raises(ValueError, match="already"):
        kin.add("m1", kin.build(req))
