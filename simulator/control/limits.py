"""Actuator and output limits shared by the LQR and the MPC (paper eq. 20–22)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Limits:
    """u = [δe (rad), δt (0–1)] bounds (eq. 20), rate bounds per second (eq. 21), y = [V, θ]
    bounds (eq. 22). Values and reasons: docs/formulation.md (longitudinal section)."""

    elevator_rad: float = math.radians(30.0)
    elevator_rate_rad_s: float = math.radians(100.0)
    throttle_min: float = 0.0
    throttle_max: float = 1.0
    throttle_rate_s: float = 1.0
    airspeed_min_m_s: float = 30.0
    airspeed_max_m_s: float = 60.0
    pitch_min_rad: float = math.radians(-20.0)
    pitch_max_rad: float = math.radians(25.0)

    @property
    def u_min(self) -> np.ndarray:
        return np.array([-self.elevator_rad, self.throttle_min])

    @property
    def u_max(self) -> np.ndarray:
        return np.array([self.elevator_rad, self.throttle_max])

    def du_max(self, dt_s: float) -> np.ndarray:
        """Largest |Δu| in one control period."""
        return np.array([self.elevator_rate_rad_s, self.throttle_rate_s]) * dt_s

    @property
    def y_min(self) -> np.ndarray:
        return np.array([self.airspeed_min_m_s, self.pitch_min_rad])

    @property
    def y_max(self) -> np.ndarray:
        return np.array([self.airspeed_max_m_s, self.pitch_max_rad])


def clip_command(
    u_raw: np.ndarray, u_prev: np.ndarray, lim: Limits, dt_s: float
) -> tuple[np.ndarray, bool]:
    """A real autopilot's command limiter: rate limit, then amplitude limit.
    Returns the applied input and whether the raw command broke a bound."""
    du = lim.du_max(dt_s)
    u = np.minimum(np.maximum(u_raw, u_prev - du), u_prev + du)
    u = np.minimum(np.maximum(u, lim.u_min), lim.u_max)
    tol = 1e-9
    broke = bool(
        np.any(u_raw > lim.u_max + tol)
        or np.any(u_raw < lim.u_min - tol)
        or np.any(np.abs(u_raw - u_prev) > du + tol)
    )
    return u, broke
