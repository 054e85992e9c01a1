"""International Standard Atmosphere, troposphere (h < 11 km): the paper's 800 ft flight level.

Works on floats and on CasADi symbols alike (only +, -, *, / and ** are used).
"""

from __future__ import annotations

from typing import Any

from schemas.common import STANDARD_GRAVITY_M_S2

FT_M = 0.3048
"""One international foot in metres."""
KT_M_S = 1852.0 / 3600.0
"""One knot in m/s."""

T0_K = 288.15
P0_PA = 101_325.0
LAPSE_K_M = 0.0065
R_AIR = 287.05287
G0 = STANDARD_GRAVITY_M_S2
EXPONENT = G0 / (LAPSE_K_M * R_AIR)  # ≈ 5.2559


def temperature_k(h_m: Any) -> Any:
    """ISA temperature at geopotential altitude h (m)."""
    return T0_K - LAPSE_K_M * h_m


def pressure_pa(h_m: Any) -> Any:
    """ISA static pressure at h (m)."""
    return P0_PA * (temperature_k(h_m) / T0_K) ** EXPONENT


def density_kg_m3(h_m: Any) -> Any:
    """ISA density ρ(h) = p / (R T); 1.225 kg/m³ at sea level, ≈ 1.196 kg/m³ at 800 ft."""
    return pressure_pa(h_m) / (R_AIR * temperature_k(h_m))
