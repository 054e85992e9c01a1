"""What the vehicle service flies: the GTM T-2 plant model under its longitudinal autopilot (MPC
by default, LQR selectable) with the paper's lateral kinematics (eq. 24, 28–29).

* Lateral: ``simulator.lateral`` — roll lag φ̇ = (φ_cmd − φ)/τ (eq. 24), ψ̇ = g tan φ / v and
  ground velocity v·(cos ψ, sin ψ) + wind with v = V cos γ (the horizontal airspeed).
* Longitudinal: the plant model (x = [V, α, q, θ, T, h]) with the bank φ as load factor
  n = 1/cos φ; the autopilot holds the airspeed and, through an outer PI altitude loop, the
  altitude: θ_ref = α_trim(φ) + γ_cmd, α_trim(φ) the trim angle of attack of a level turn at
  bank φ (the lift grows by 1/cos φ), γ_cmd = k_p e_h + k_i ∫e_h − k_d ḣ, clipped.
* Airspeed: the GTM fits hold for 30–60 m/s. A cruise airspeed in that range is flown as is;
  any other (the paper's 23.15 m/s needs α ≈ 24°, past the fits and near stall) is flown by a
  Froude-scaled GTM: λ = (v / 41.156 m/s)², lengths × λ, speeds and times × √λ, masses and
  forces × λ³, angles and load factors unchanged. The GTM runs at 80 kt in its own units and
  every reported figure is scaled back (at 23.15 m/s: λ = 0.316, a 0.66 m span, 0.71 kg
  dynamically similar GTM).

Deterministic for a given seed; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from simulator.control.limits import Limits
from simulator.control.lqr import LqrController
from simulator.control.model import (
    CONTROL_PERIOD_S,
    TRIM_AIRSPEED_M_S,
    TRIM_ALTITUDE_M,
    LinearModel,
    linear_model,
    trim,
)
from simulator.control.mpc import MpcController
from simulator.gtm import IALPHA, IH, IQ, ITHETA, ITHRUST, IV, GtmParams, PlantFloat, sensed_state
from simulator.lateral import LateralParams, LateralState
from simulator.lateral import derivative as lateral_derivative
from simulator.turbulence import DrydenTurbulence, Intensity

GTM_AIRSPEED_RANGE_M_S = (30.0, 60.0)
"""Validity of the polynomial fits (Chakraborty, Seiler & Balas 2011)."""
BANK_TABLE_RAD = np.radians(np.arange(0.0, 61.0, 5.0))
"""Banks at which the level-turn trim α_trim(φ) is tabulated."""
ALT_KP = 0.01
"""Altitude loop: γ_cmd per metre of altitude error (GTM units), rad/m."""
ALT_KI = 0.001
"""Altitude loop integral gain, rad/(m·s)."""
ALT_KD = 0.02
"""Altitude loop damping on ḣ, rad/(m/s)."""
ALT_INTEGRATE_M = 2.0
"""The integrator only runs within this altitude error (GTM metres)."""
GAMMA_MAX_RAD = math.radians(8.0)
"""Largest commanded flight-path angle of the altitude loop."""

ControllerChoice = Literal["mpc", "lqr"]


@dataclass(frozen=True)
class LongitudinalState:
    """The longitudinal figures of the flown aircraft, in the vehicle's own (scaled) units."""

    airspeed_m_s: float
    alpha_rad: float
    pitch_rate_rad_s: float
    pitch_rad: float
    thrust_n: float
    altitude_m: float
    elevator_rad: float
    throttle: float
    airspeed_ref_m_s: float
    pitch_ref_rad: float
    flight_path_rad: float


@lru_cache(maxsize=16)
def _design(p: GtmParams, dt_s: float, v_m_s: float, h_m: float) -> tuple[LinearModel, np.ndarray]:
    """The controllers' model at (V, h) and the level-turn trim α over BANK_TABLE_RAD."""
    lin = linear_model(p, "plant", dt_s, v_m_s, h_m)
    alphas = np.array(
        [trim(p, "plant", v_m_s, h_m, phi_rad=float(phi)).x[IALPHA] for phi in BANK_TABLE_RAD]
    )
    return lin, alphas


def froude_scale(airspeed_m_s: float) -> tuple[float, float]:
    """(λ, GTM airspeed): λ = 1 inside the fits' range, else the 80 kt GTM scaled to v."""
    lo, hi = GTM_AIRSPEED_RANGE_M_S
    if lo <= airspeed_m_s <= hi:
        return 1.0, airspeed_m_s
    return (airspeed_m_s / TRIM_AIRSPEED_M_S) ** 2, TRIM_AIRSPEED_M_S


class Aircraft:
    """GTM T-2 + longitudinal autopilot + lateral kinematics; ``step`` advances it."""

    def __init__(
        self,
        params: GtmParams | None = None,
        controller: ControllerChoice = "mpc",
        dt_s: float = CONTROL_PERIOD_S,
        wind: tuple[float, float] = (0.0, 0.0),
        turbulence: Intensity | None = None,
        seed: int = 0,
        start: LateralState | None = None,
        lateral: LateralParams | None = None,
        altitude_m: float = TRIM_ALTITUDE_M,
        horizon: int = 10,
        limits: Limits | None = None,
    ) -> None:
        if controller not in ("mpc", "lqr"):
            raise ValueError(f"controller: {controller!r} is not mpc or lqr")
        if dt_s <= 0.0:
            raise ValueError("dt_s: the control period must be positive")
        self.params = p = params or GtmParams()
        self.lateral_params = lateral or LateralParams()
        self.wind = (float(wind[0]), float(wind[1]))
        self.scale, self.gtm_airspeed_m_s = froude_scale(self.lateral_params.airspeed_m_s)
        self._sqrt = math.sqrt(self.scale)
        self.dt_s = dt_s
        self.altitude0_m = altitude_m
        self._h0 = max(0.0, altitude_m)  # the GTM flies in ρ of the vehicle's altitude
        lin, self._alpha_table = _design(p, dt_s, self.gtm_airspeed_m_s, self._h0)
        lim = limits or Limits()
        self.controller: MpcController | LqrController = (
            MpcController(lin, lim, horizon=horizon) if controller == "mpc"
            else LqrController(lin, lim)
        )  # fmt: skip
        tp = lin.trim
        self.x = tp.x.copy()
        self.u = tp.u.copy()
        self.controller.reset(tp.u)
        self._plant = PlantFloat(p)
        self.lateral = start or LateralState(0.0, 0.0, 0.0, 0.0)
        self._turb = (
            None if turbulence is None
            else DrydenTurbulence(turbulence, max(altitude_m, 3.0),
                                  self.lateral_params.airspeed_m_s, dt_s * self._sqrt, seed)
        )  # fmt: skip
        self._gust = (0.0, 0.0)
        self._until_control = 0.0
        self._h_int = 0.0
        self.altitude_ref_m = altitude_m
        self.refs = (self.gtm_airspeed_m_s, float(tp.x[ITHETA]))
        self.control_steps = 0

    # ------------------------------------------------------------------ the loop

    def _control(self) -> None:
        """One autopilot cycle at the control period (GTM time)."""
        x, sq = self.x, self._sqrt
        if self._turb is not None:
            ug, wg = self._turb.sample()
            self._gust = (ug / sq, wg / sq)
        phi = self.lateral.phi_rad
        h_ref = self._h0 + (self.altitude_ref_m - self.altitude0_m) / self.scale
        e_h = h_ref - float(x[IH])
        gamma = float(x[ITHETA] - x[IALPHA])
        h_dot = float(x[IV]) * math.sin(gamma)
        if abs(e_h) < ALT_INTEGRATE_M:  # conditional integration: no wind-up in climbs
            self._h_int = min(max(self._h_int + e_h * self.dt_s, -0.05 / ALT_KI), 0.05 / ALT_KI)
        g_cmd = ALT_KP * e_h + ALT_KI * self._h_int - ALT_KD * h_dot
        g_cmd = min(max(g_cmd, -GAMMA_MAX_RAD), GAMMA_MAX_RAD)
        a_ff = float(np.interp(abs(phi), BANK_TABLE_RAD, self._alpha_table))
        self.refs = (self.gtm_airspeed_m_s, a_ff + g_cmd)
        meas = sensed_state(x, *self._gust)
        self.u = self.controller.step(meas, np.array(self.refs))
        self.control_steps += 1

    def _advance(self, h_s: float, phi_cmd_rad: float) -> None:
        """One RK4 step of h_s GTM seconds of the plant (``PlantFloat``) together with the
        lateral kinematics (``simulator.lateral.derivative``, eq. 24/29, sped up by 1/√λ to GTM
        time); the horizontal airspeed V cos γ·√λ is held at its value at the segment start."""
        f, sq, wind = self._plant.rhs, self._sqrt, self.wind
        ug, wg = self._gust
        u = (float(self.u[0]), float(self.u[1]))
        x0 = [float(v) for v in self.x]
        s0 = self.lateral
        l0 = (s0.x_m, s0.y_m, s0.psi_rad, s0.phi_rad)
        v_h = x0[IV] * math.cos(x0[ITHETA] - x0[IALPHA]) * sq
        lp = replace(self.lateral_params, airspeed_m_s=v_h)

        def deriv(x: list[float], lat: tuple[float, ...]) -> tuple[list[float], list[float]]:
            st = LateralState(lat[0], lat[1], lat[2], lat[3])
            dl = lateral_derivative(st, phi_cmd_rad, lp, wind[0], wind[1])
            return f(x, u, (ug, wg, lat[3])), [sq * d for d in dl]

        def shift(
            x: list[float], lat: tuple[float, ...], kx: list[float], kl: list[float], a: float
        ) -> tuple[list[float], tuple[float, ...]]:
            return (
                [x[0] + a * kx[0], x[1] + a * kx[1], x[2] + a * kx[2], x[3] + a * kx[3],
                 x[4] + a * kx[4], x[5] + a * kx[5]],
                (lat[0] + a * kl[0], lat[1] + a * kl[1], lat[2] + a * kl[2], lat[3] + a * kl[3]),
            )  # fmt: skip

        k1x, k1l = deriv(x0, l0)
        k2x, k2l = deriv(*shift(x0, l0, k1x, k1l, h_s / 2))
        k3x, k3l = deriv(*shift(x0, l0, k2x, k2l, h_s / 2))
        k4x, k4l = deriv(*shift(x0, l0, k3x, k3l, h_s))
        c = h_s / 6.0
        self.x = np.array([x0[i] + c * (k1x[i] + 2 * k2x[i] + 2 * k3x[i] + k4x[i])
                           for i in range(6)])  # fmt: skip
        lat = [l0[i] + c * (k1l[i] + 2 * k2l[i] + 2 * k3l[i] + k4l[i]) for i in range(4)]
        self.lateral = LateralState(lat[0], lat[1], lat[2], lat[3])

    def step(self, phi_cmd_rad: float, dt_s: float) -> None:
        """Advance dt_s vehicle seconds with the roll command held; the autopilot runs every
        control period of GTM time (zero-order hold in between, exact segment boundaries)."""
        remaining = dt_s / self._sqrt
        while remaining > 1e-12:
            if self._until_control <= 1e-12:
                self._control()
                self._until_control = self.dt_s
            h = min(remaining, self._until_control)
            self._advance(h, phi_cmd_rad)
            remaining -= h
            self._until_control -= h

    # ------------------------------------------------------------------ read-outs

    @property
    def longitudinal(self) -> LongitudinalState:
        x, sq, lam = self.x, self._sqrt, self.scale
        va = float(x[IV]) - self._gust[0]
        return LongitudinalState(
            airspeed_m_s=va * sq,
            alpha_rad=float(x[IALPHA]) - self._gust[1] / float(x[IV]),
            pitch_rate_rad_s=float(x[IQ]) / sq,
            pitch_rad=float(x[ITHETA]),
            thrust_n=float(x[ITHRUST]) * lam**3,
            altitude_m=self.altitude0_m + (float(x[IH]) - self._h0) * lam,
            elevator_rad=float(self.u[0]),
            throttle=float(self.u[1]),
            airspeed_ref_m_s=self.refs[0] * sq,
            pitch_ref_rad=self.refs[1],
            flight_path_rad=float(x[ITHETA] - x[IALPHA]),
        )

    def telemetry_fields(self) -> dict[str, Any]:
        """Field names of ``schemas.Telemetry`` (angles in degrees)."""
        lo, s = self.longitudinal, self.lateral
        return {
            "x_m": s.x_m,
            "y_m": s.y_m,
            "heading_deg": math.degrees(s.psi_rad),
            "roll_deg": math.degrees(s.phi_rad),
            "airspeed_m_s": lo.airspeed_m_s,
            "alpha_deg": math.degrees(lo.alpha_rad),
            "pitch_deg": math.degrees(lo.pitch_rad),
            "pitch_rate_deg_s": math.degrees(lo.pitch_rate_rad_s),
            "thrust_n": lo.thrust_n,
            "elevator_deg": math.degrees(lo.elevator_rad),
            "throttle_pct": 100.0 * lo.throttle,
            "altitude_m": lo.altitude_m,
            "wind_x_m_s": self.wind[0],
            "wind_y_m_s": self.wind[1],
            "airspeed_ref_m_s": lo.airspeed_ref_m_s,
            "pitch_ref_deg": math.degrees(lo.pitch_ref_rad),
        }
