"""How an autopilot's navigation flies a commanded circle: the radius the fence must hold for.

ArduPlane's L1 controller (libraries/AP_L1_Control, ``loiter_radius``) flies a commanded loiter
radius r_c at r_c·(EAS/TAS)⁻² = r_c·σ⁻¹ when NAVL1_LIM_BANK is 0 (its default): the radius
grows with the square of the true-to-equivalent airspeed ratio, i.e. with altitude
(σ = ρ/ρ₀, the density ratio). On top of that the aircraft settles a little outside the
circle it tracks; ``overshoot_fraction`` is that excess, measured against ArduPlane SITL
(docs/export.md, "Circles the autopilot flies"). PX4's fixed-wing guidance (NPFG) tracks the
commanded radius unless it is below v²/(g tan φ_max); the same overshoot fraction is assumed for it.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from schemas.common import STANDARD_GRAVITY_M_S2

G = STANDARD_GRAVITY_M_S2
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = G / (287.053 * ISA_LAPSE_K_M) - 1.0
"""ρ/ρ₀ = (T/T₀)^(g/(R·L) − 1) in the ISA troposphere (4.2559)."""

Firmware = Literal["px4", "ardupilot"]


def density_ratio(alt_amsl_m: float) -> float:
    """σ = ρ/ρ₀ of the ISA troposphere at ``alt_amsl_m``."""
    t = ISA_T0_K - ISA_LAPSE_K_M * max(0.0, min(alt_amsl_m, 11_000.0))
    return float((t / ISA_T0_K) ** ISA_EXPONENT)


def eas2tas(alt_amsl_m: float) -> float:
    """TAS/EAS = 1/√σ."""
    return 1.0 / math.sqrt(density_ratio(alt_amsl_m))


@dataclass(frozen=True)
class NavModel:
    """The figures the exporter relies on for one firmware's circles."""

    firmware: Firmware
    eas2tas_scaling: bool
    """Radius × (TAS/EAS)² (ArduPlane L1 with NAVL1_LIM_BANK = 0)."""
    overshoot_fraction: float
    """Measured excess of the flown radius over the radius the controller tracks."""
    margin_m: float = 10.0
    """Extra clearance kept around the flown circle (position and wind noise)."""
    bank_limit_deg: float = 45.0
    """Bank the navigation may use in a circle (ArduPlane ROLL_LIMIT_DEG, PX4 FW_R_LIM)."""
    tracking_margin_m: float = 15.0
    """Clearance the legs keep from the inflated zones for the track's lateral error; with the
    5 m simplification tolerance on top (offline plans) it kept ArduPlane SITL's track, which
    strayed 12–30 m from legs shorter than its L1 distance, ≥ 8.9 m from every inflated zone
    (docs/export.md)."""

    def tracked_radius_m(self, commanded_m: float, alt_amsl_m: float,
                         airspeed_m_s: float) -> float:
        """The radius the controller aims for."""
        r = abs(commanded_m)
        if self.eas2tas_scaling:
            r *= eas2tas(alt_amsl_m) ** 2
        tas = airspeed_m_s * eas2tas(alt_amsl_m)
        return max(r, tas**2 / (G * math.tan(math.radians(self.bank_limit_deg))))

    def flown_radius_m(self, commanded_m: float, alt_amsl_m: float,
                       airspeed_m_s: float) -> float:
        """The radius the aircraft settles on: tracked radius × (1 + overshoot)."""
        tracked = self.tracked_radius_m(commanded_m, alt_amsl_m, airspeed_m_s)
        return tracked * (1.0 + self.overshoot_fraction)


ARDUPLANE = NavModel("ardupilot", eas2tas_scaling=True, overshoot_fraction=0.10)
PX4 = NavModel("px4", eas2tas_scaling=False, overshoot_fraction=0.10, bank_limit_deg=50.0)
NAV_MODELS = {"ardupilot": ARDUPLANE, "px4": PX4}
