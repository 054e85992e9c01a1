"""Mission maps and mission requests (the paper's §3.3.2 and §4 scenario)."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from schemas.common import (
    MAX_MAP_ITEMS,
    MAX_REPLAN_PERIOD_S,
    STANDARD_GRAVITY_M_S2,
    BusMessage,
    FieldError,
    Identifier,
    NonNegative,
    PositiveLength,
    StrictModel,
)

# The flyable envelope of the simulated airframe (simulator/aircraft.py: the GTM T-2 within its
# aerodynamic fits, Froude-scaled outside them), mirrored here because the contract imports
# nothing of ours; tests/test_schemas.py checks every figure against the GTM model's trim.
GTM_FIT_AIRSPEED_M_S = (30.0, 60.0)
"""Airspeeds at which the T-2's polynomial fits hold at its own scale; the simulator flies any
other cruise airspeed with the T-2 Froude-scaled to cruise at ``GTM_TRIM_AIRSPEED_M_S``."""
GTM_TRIM_AIRSPEED_M_S = 80.0 * 1852.0 / 3600.0
"""The GTM's trim airspeed, 80 kt."""
PAPER_AIRSPEED_M_S = 23.15
"""The paper's cruise airspeed: the T-2 Froude-scaled by λ = (23.15 / 41.156)² = 0.316, the
smallest airframe of the family the project flies."""
AIRSPEED_MIN_M_S = GTM_FIT_AIRSPEED_M_S[0] * PAPER_AIRSPEED_M_S / GTM_TRIM_AIRSPEED_M_S
"""16.9 m/s: the fits' lower airspeed at the paper airframe's scale (speeds scale by √λ)."""
AIRSPEED_MAX_M_S = GTM_FIT_AIRSPEED_M_S[1]
"""60 m/s: the fits' upper airspeed at the T-2's own scale."""
GTM_FIT_ALPHA_MAX_DEG = 15.0
"""The fits hold up to this angle of attack."""
GTM_ALPHA_MAX_AIRSPEED_M_S = 25.58
"""The T-2's level-flight airspeed at α = 15° at ``ENVELOPE_ALTITUDE_M`` (its trim, to 0.01 m/s):
a level turn at bank φ, altitude h and airspeed V stays within the fits when
V² cos φ ρ(h) ≥ 25.58² ρ(243.84 m) (the lift coefficient grows as n / (ρ V²), n = 1/cos φ)."""
ENVELOPE_ALTITUDE_M = 243.84


def _isa_density_ratio(altitude_m: float) -> float:
    """ρ(h) / ρ(0) of the International Standard Atmosphere (troposphere)."""
    return float((1.0 - 0.0065 * altitude_m / 288.15) ** (9.80665 / (0.0065 * 287.05287) - 1.0))


def gtm_airspeed_m_s(airspeed_m_s: float) -> float:
    """The airspeed the simulated GTM flies in its own units: the cruise airspeed within the
    fits, else the trim airspeed of the Froude-scaled T-2."""
    lo, hi = GTM_FIT_AIRSPEED_M_S
    return airspeed_m_s if lo <= airspeed_m_s <= hi else GTM_TRIM_AIRSPEED_M_S


def level_turn_airspeed_min_m_s(bank_deg: float, altitude_m: float) -> float:
    """The least GTM airspeed (its own units) that holds a level turn at ``bank_deg`` at
    ``altitude_m`` within the fits' angle of attack (see ``GTM_ALPHA_MAX_AIRSPEED_M_S``)."""
    ratio = _isa_density_ratio(ENVELOPE_ALTITUDE_M) / (
        _isa_density_ratio(altitude_m) * math.cos(math.radians(bank_deg)))
    return GTM_ALPHA_MAX_AIRSPEED_M_S * math.sqrt(ratio)


class Bounds(StrictModel):
    """Rectangular operating area in the local ENU frame (paper eq. 49)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if not self.x_min_m < self.x_max_m:
            raise FieldError("x_max_m", "x_min_m must be less than x_max_m")
        if not self.y_min_m < self.y_max_m:
            raise FieldError("y_max_m", "y_min_m must be less than y_max_m")
        return self

    def contains(self, x_m: float, y_m: float, margin_m: float = 0.0) -> bool:
        return (
            self.x_min_m + margin_m <= x_m <= self.x_max_m - margin_m
            and self.y_min_m + margin_m <= y_m <= self.y_max_m - margin_m
        )


class GeodeticOrigin(StrictModel):
    """WGS84 point at the origin of the local East-North-Up frame."""

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_m: float = Field(default=0.0, ge=-500.0, le=10_000.0)


class BaseStation(StrictModel):
    """A cellular base station with a circular coverage area (paper eq. 31–33, r_BS)."""

    id: Identifier
    x_m: float
    y_m: float
    coverage_radius_m: PositiveLength
    height_m: NonNegative | None = None
    tx_power_dbm: float | None = Field(default=None, ge=-50.0, le=80.0)


class NoFlyZone(StrictModel):
    """A circular no-fly zone (paper eq. 50, r_area)."""

    id: Identifier
    x_m: float
    y_m: float
    radius_m: PositiveLength


class MissionMap(StrictModel):
    """Operating area, base stations and no-fly zones of one mission."""

    bounds: Bounds
    origin: GeodeticOrigin | None = None
    base_stations: list[BaseStation] = Field(default_factory=list, max_length=MAX_MAP_ITEMS)
    no_fly_zones: list[NoFlyZone] = Field(default_factory=list, max_length=MAX_MAP_ITEMS)

    @field_validator("base_stations", "no_fly_zones")
    @classmethod
    def _unique_ids(cls, items: list[Any]) -> list[Any]:
        seen: set[str] = set()
        for item in items:
            if item.id in seen:
                raise ValueError(f"duplicate id {item.id!r}")
            seen.add(item.id)
        return items

    def zone_violation(self, x_m: float, y_m: float, inflate_m: float) -> NoFlyZone | None:
        """The first zone whose disc, inflated by ``inflate_m``, contains the point."""
        for zone in self.no_fly_zones:
            if math.hypot(x_m - zone.x_m, y_m - zone.y_m) <= zone.radius_m + inflate_m:
                return zone
        return None


class StartPose(StrictModel):
    """Initial position and heading ψ (degrees counter-clockwise from +x, East; paper eq. 23)."""

    x_m: float
    y_m: float
    heading_deg: float = Field(default=0.0, ge=-360.0, le=360.0)


class Point2(StrictModel):
    x_m: float
    y_m: float


class ObjectiveWeights(StrictModel):
    """W_o1 (reach the target) and W_o2 (stay connected), W_o1 + W_o2 = 1 (paper eq. 37)."""

    w_target: float = Field(ge=0.0, le=1.0)
    w_connectivity: float = Field(ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _sum_to_one(self) -> ObjectiveWeights:
        total = self.w_target + self.w_connectivity
        if abs(total - 1.0) > 1e-9:
            raise FieldError(
                "w_connectivity", f"w_target + w_connectivity must be 1 (eq. 37), got {total:.12g}"
            )
        return self


class AhpJudgment(StrictModel):
    """Pairwise AHP judgment of DH (reach directly) over BSH (stay connected), paper Table 1.

    ``dh_over_bsh`` is Saaty's 1–9 scale or its reciprocal: 9 means DH is 9 times as important.
    """

    dh_over_bsh: float = Field(ge=1.0 / 9.0 - 1e-12, le=9.0)


class WindSpec(StrictModel):
    """Steady, uniform wind (paper eq. 27–28) plus optional Dryden turbulence.

    ``towards_deg`` is the direction the air moves *towards*, counter-clockwise from +x (East),
    the paper's ω in ẋ = W cos ω: "10 m/s at 60°" is ``{speed_m_s: 10, towards_deg: 60}``.
    """

    speed_m_s: float = Field(default=0.0, ge=0.0, le=60.0)
    towards_deg: float = Field(default=0.0, ge=-360.0, le=360.0)
    turbulence: Literal["none", "light", "moderate"] = "none"
    seed: int = Field(default=0, ge=0)

    @property
    def components_m_s(self) -> tuple[float, float]:
        w = math.radians(self.towards_deg)
        return self.speed_m_s * math.cos(w), self.speed_m_s * math.sin(w)


class VehicleSpec(StrictModel):
    """Lateral model of the aircraft (paper eq. 24–26, 47–48)."""

    airspeed_m_s: PositiveLength = PAPER_AIRSPEED_M_S
    bank_limit_deg: float = Field(default=30.0, gt=0.0, le=60.0)
    roll_time_constant_s: PositiveLength = 0.76
    heading_gain: PositiveLength = 1.0
    safety_radius_m: NonNegative = 5.0

    @field_validator("airspeed_m_s")
    @classmethod
    def _flyable_airspeed(cls, v: float) -> float:
        if not AIRSPEED_MIN_M_S <= v <= AIRSPEED_MAX_M_S:
            raise ValueError(
                f"{v:g} m/s is outside the flyable envelope of the simulated airframe, "
                f"{AIRSPEED_MIN_M_S:.1f}–{AIRSPEED_MAX_M_S:g} m/s (the GTM T-2's aerodynamic "
                f"fits hold for {GTM_FIT_AIRSPEED_M_S[0]:g}–{GTM_FIT_AIRSPEED_M_S[1]:g} m/s at "
                f"its own scale, down to {AIRSPEED_MIN_M_S:.1f} m/s at the paper airframe's)")
        return v

    @property
    def turn_radius_m(self) -> float:
        """Still-air turn radius at the bank limit, v² / (g tan φ_max)."""
        return self.airspeed_m_s**2 / (STANDARD_GRAVITY_M_S2
                                       * math.tan(math.radians(self.bank_limit_deg)))


class PlannerSettings(StrictModel):
    """Receding-horizon settings (paper §4: N = 120, Ts = 0.05 s)."""

    preset: Literal["skytether", "paper"] = "skytether"
    horizon_steps: int = Field(default=120, ge=5, le=400)
    step_s: float = Field(default=0.05, gt=0.0, le=1.0)
    replan_period_s: float = Field(default=0.25, gt=0.0, le=10.0)
    arrival_radius_m: PositiveLength = 15.0
    time_limit_s: float = Field(default=300.0, gt=0.0, le=36_000.0)
    solve_budget_s: float = Field(default=0.2, gt=0.0, le=10.0)
    max_outage_s: float | None = Field(default=None, gt=0.0)

    @property
    def horizon_s(self) -> float:
        """N · Ts, the horizon's length in mission time."""
        return self.horizon_steps * self.step_s

    @model_validator(mode="after")
    def _periods(self) -> PlannerSettings:
        period = self.replan_period_s
        if period > MAX_REPLAN_PERIOD_S + 1e-12:
            raise FieldError(
                "replan_period_s",
                f"{period:g} s is longer than {MAX_REPLAN_PERIOD_S:g} s: a vehicle loiters on "
                f"a plan older than {2 * MAX_REPLAN_PERIOD_S:g} s, so a plan one period late "
                f"must still be fresh")
        if period < self.step_s - 1e-12:
            raise FieldError(
                "replan_period_s",
                f"{period:g} s is shorter than the horizon's node step step_s = "
                f"{self.step_s:g} s: a replan would not move the horizon by a node")
        if period > self.horizon_s + 1e-12:
            raise FieldError(
                "replan_period_s",
                f"{period:g} s is longer than the horizon N·Ts = {self.horizon_s:g} s: the "
                f"vehicle would run out of plan between replans")
        if self.solve_budget_s > period + 1e-12:
            raise FieldError(
                "solve_budget_s",
                f"{self.solve_budget_s:g} s is longer than the replan period {period:g} s: a "
                f"solve that uses its budget would always be late")
        return self


class MissionRequest(BusMessage):
    """A mission submitted by a client (``skytether/v1/missions/submit``)."""

    mission_id: Identifier
    vehicle_id: Identifier
    start: StartPose
    target: Point2
    weights: ObjectiveWeights | None = None
    ahp: AhpJudgment | None = None
    wind: WindSpec = Field(default_factory=WindSpec)
    map: MissionMap
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec)
    planner: PlannerSettings = Field(default_factory=PlannerSettings)
    altitude_m: float = Field(default=243.84, gt=0.0, le=10_000.0)
    """Flight altitude above home, for export (800 ft, the paper's trim altitude)."""

    @model_validator(mode="after")
    def _consistent(self) -> MissionRequest:
        if self.weights is not None and self.ahp is not None:
            raise FieldError("ahp", "give either weights or ahp, not both")
        b = self.map.bounds
        inflate = self.vehicle.safety_radius_m
        for name, p in (("start", self.start), ("target", self.target)):
            if not b.contains(p.x_m, p.y_m):
                raise FieldError(name, f"({p.x_m:g}, {p.y_m:g}) is outside the map bounds")
            zone = self.map.zone_violation(p.x_m, p.y_m, inflate)
            if zone is not None:
                raise FieldError(
                    name, f"inside no-fly zone {zone.id!r} (inflated by r_uav = {inflate:g} m)"
                )
        gap = math.hypot(self.target.x_m - self.start.x_m, self.target.y_m - self.start.y_m)
        if gap <= self.planner.arrival_radius_m:
            raise FieldError(
                "target",
                f"start and target are {gap:g} m apart, within the arrival radius "
                f"{self.planner.arrival_radius_m:g} m"
            )
        veh = self.vehicle
        gtm_v = gtm_airspeed_m_s(veh.airspeed_m_s)
        need = level_turn_airspeed_min_m_s(veh.bank_limit_deg, self.altitude_m)
        if gtm_v < need:
            scaled = gtm_v != veh.airspeed_m_s
            raise FieldError(
                "altitude_m" if scaled else "vehicle.airspeed_m_s",
                f"the simulated GTM T-2 ({'Froude-scaled, flying ' if scaled else 'flying '}"
                f"{gtm_v:.1f} m/s in its own units) cannot hold a level turn at the bank limit "
                f"{veh.bank_limit_deg:g}° at {self.altitude_m:g} m within its aerodynamic model "
                f"(α ≤ {GTM_FIT_ALPHA_MAX_DEG:g}°): that needs {need:.1f} m/s; "
                + ("fly lower or lower the bank limit" if scaled
                   else "fly faster or lower the bank limit"))
        if self.wind.speed_m_s >= self.vehicle.airspeed_m_s:
            raise FieldError(
                "wind.speed_m_s",
                f"wind speed {self.wind.speed_m_s:g} m/s is not below the airspeed "
                f"{self.vehicle.airspeed_m_s:g} m/s: the aircraft could not make way"
            )
        return self

    def warnings(self) -> list[str]:
        """Non-fatal remarks a status should carry."""
        out = []
        if not self.map.base_stations:
            out.append("map has no base stations: connectivity cannot be scored")
        return out
