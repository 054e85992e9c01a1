"""Closed-loop experiments on the plant model (docs/formulation.md longitudinal §3, the paper's
Figure 4) and their metrics.

Scenarios (references and disturbances are functions of time; everything is seeded):
* ``step``: +2 m/s on V and +2° on θ at t = 1 s, 20 s (the paper's Figure 4 test);
* ``sine``: V_ref = V0 + 1 m/s·sin(2π·0.1 t), θ_ref = θ0 + 1°·sin(2π·0.2 t), 30 s;
* ``wind``: a 5 m/s headwind step at 1 s, calm at 11 s, a 5 m/s tailwind step at 21 s, 31 s;
* ``gust``: Dryden MIL-F-8785C turbulence at 800 ft (moderate unless told), 30 s.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from simulator.control.limits import Limits
from simulator.control.lqr import LqrController
from simulator.control.model import (
    CONTROL_PERIOD_S,
    LinearModel,
    TrimPoint,
    linear_model,
    trim,
)
from simulator.control.mpc import MpcController
from simulator.gtm import ITHETA, IV, GtmParams, ModelName, PlantFloat, sensed_state
from simulator.turbulence import DrydenTurbulence, Intensity

ScenarioName = Literal["step", "sine", "wind", "gust"]
SCENARIOS: tuple[ScenarioName, ...] = ("step", "sine", "wind", "gust")
ControllerName = Literal["lqr", "mpc"]
STEP_V_M_S = 2.0
STEP_THETA_RAD = math.radians(2.0)
STEP_TIME_S = 1.0
WIND_STEP_M_S = 5.0
SINE_V = (1.0, 0.1)  # amplitude m/s, frequency Hz
SINE_THETA = (math.radians(1.0), 0.2)
SETTLING_BAND = 0.02


class Controller(Protocol):
    name: str
    violated: bool

    def reset(self, u0: np.ndarray | None = None) -> None: ...

    def step(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Scenario:
    name: ScenarioName
    duration_s: float
    events_s: tuple[float, ...]
    """Times at which a reference or disturbance step happens."""
    intensity: Intensity = "moderate"
    seed: int = 0


def scenario(name: ScenarioName, intensity: Intensity = "moderate", seed: int = 0) -> Scenario:
    if name == "step":
        return Scenario(name, 20.0, (STEP_TIME_S,))
    if name == "sine":
        return Scenario(name, 30.0, ())
    if name == "wind":
        return Scenario(name, 31.0, (1.0, 11.0, 21.0))
    return Scenario(name, 30.0, (), intensity, seed)


def reference(sc: Scenario, t: np.ndarray, y0: np.ndarray) -> np.ndarray:
    """r(t) = [V_ref, θ_ref] for every time in t."""
    r = np.tile(y0, (len(t), 1))
    if sc.name == "step":
        on = t >= STEP_TIME_S
        r[on, 0] += STEP_V_M_S
        r[on, 1] += STEP_THETA_RAD
    elif sc.name == "sine":
        r[:, 0] += SINE_V[0] * np.sin(2 * math.pi * SINE_V[1] * t)
        r[:, 1] += SINE_THETA[0] * np.sin(2 * math.pi * SINE_THETA[1] * t)
    return r


def gusts(sc: Scenario, t: np.ndarray, airspeed_m_s: float, dt_s: float) -> np.ndarray:
    """[u_g, w_g] for every time in t; a headwind is u_g < 0 (airspeed rises)."""
    g = np.zeros((len(t), 2))
    if sc.name == "wind":
        g[(t >= 1.0) & (t < 11.0), 0] = -WIND_STEP_M_S
        g[t >= 21.0, 0] = WIND_STEP_M_S
    elif sc.name == "gust":
        turb = DrydenTurbulence(sc.intensity, airspeed_m_s=airspeed_m_s, dt_s=dt_s, seed=sc.seed)
        g[:] = [turb.sample() for _ in t]
    return g


@dataclass
class Trace:
    """One closed-loop run sampled at the control period."""

    controller: str
    scenario: Scenario
    t: np.ndarray
    y: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    x: np.ndarray
    input_violations: int
    output_violations: int
    step_s: list[float] = field(default_factory=list)


def make_controller(
    name: ControllerName,
    lin: LinearModel,
    limits: Limits | None = None,
    horizon: int = 10,
    disturbance_model: Literal["input", "state"] = "input",
) -> Controller:
    lim = limits or Limits()
    if name == "lqr":
        return LqrController(lin, lim)
    return MpcController(lin, lim, horizon=horizon, disturbance_model=disturbance_model)


def run(
    ctrl: Controller,
    sc: Scenario,
    p: GtmParams,
    tp: TrimPoint,
    dt_s: float = CONTROL_PERIOD_S,
    limits: Limits | None = None,
    clock: Callable[[], float] | None = None,
) -> Trace:
    """Fly the plant model from trim through the scenario; ``clock`` (e.g. time.perf_counter,
    injected by the caller) times each controller step."""
    lim = limits or Limits()
    plant = PlantFloat(p)
    t = np.arange(0.0, sc.duration_s + 1e-9, dt_s)
    y0 = np.array([tp.x[IV], tp.x[ITHETA]])
    ref = reference(sc, t, y0)
    g = gusts(sc, t, float(tp.x[IV]), dt_s)
    x = tp.x.copy()
    ctrl.reset(tp.u)
    n = len(t)
    Y, U, X = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, len(x)))
    steps: list[float] = []
    n_in = n_out = 0
    w = np.zeros(3)
    for k in range(n):
        meas = sensed_state(x, g[k, 0], g[k, 1])
        if clock is not None:
            t0 = clock()
            u = ctrl.step(meas, ref[k])
            steps.append(clock() - t0)
        else:
            u = ctrl.step(meas, ref[k])
        n_in += int(ctrl.violated)
        Y[k] = meas[IV], meas[ITHETA]
        n_out += int(np.any(Y[k] < lim.y_min) or np.any(Y[k] > lim.y_max))
        U[k], X[k] = u, x
        w[0], w[1] = g[k]
        x = plant.rk4(x, u, w, dt_s)
    return Trace(ctrl.name, sc, t, Y, ref, U, X, n_in, n_out, steps)


# ---------------------------------------------------------------- metrics


def _settling(t: np.ndarray, e: np.ndarray, t0: float, t1: float, band: float) -> float | None:
    """Time after t0 from which |e| stays within band up to t1 (None: never settles)."""
    sel = (t >= t0) & (t < t1)
    ts, es = t[sel], np.abs(e[sel])
    if len(ts) == 0 or es[-1] > band:
        return None
    out = np.nonzero(es > band)[0]
    return 0.0 if len(out) == 0 else float(ts[out[-1] + 1] - t0)


def channel_metrics(tr: Trace, ch: int, step_size: float) -> dict[str, float | None]:
    """rise_s, settling_s, overshoot_pct, reverse_peak_pct, steady_state_error, rms_error,
    phase_lag_deg of one output channel (None where a figure does not apply); errors of θ are
    in degrees, of V in m/s."""
    scale = 1.0 if ch == 0 else math.degrees(1.0)
    t, y, r = tr.t, tr.y[:, ch] * scale, tr.ref[:, ch] * scale
    step_size *= scale
    e = y - r
    dt = float(t[1] - t[0])
    out: dict[str, float | None] = dict.fromkeys(
        ("rise_s", "settling_s", "overshoot_pct", "reverse_peak_pct", "steady_state_error",
         "rms_error", "phase_lag_deg"))  # fmt: skip
    name = tr.scenario.name
    if name == "step":
        ts = STEP_TIME_S
        y0, y1 = r[0], r[-1]
        after = t >= ts
        frac = (y[after] - y0) / (y1 - y0)
        ta = t[after]
        i10 = np.nonzero(frac >= 0.1)[0]
        i90 = np.nonzero(frac >= 0.9)[0]
        if len(i10) and len(i90):
            out["rise_s"] = float(ta[i90[0]] - ta[i10[0]])
        out["settling_s"] = _settling(t, e, ts, t[-1] + dt, SETTLING_BAND * abs(y1 - y0))
        out["overshoot_pct"] = float(max(0.0, np.max(frac) - 1.0) * 100.0)
        out["reverse_peak_pct"] = float(max(0.0, -np.min(frac)) * 100.0)
        out["steady_state_error"] = float(np.mean(e[t >= t[-1] - 1.0]))
        out["rms_error"] = float(np.sqrt(np.mean(e[after] ** 2)))
    elif name == "sine":
        freq = (SINE_V if ch == 0 else SINE_THETA)[1]
        sel = t >= 10.0  # past the transient
        wt = 2 * math.pi * freq * t[sel]
        basis = np.c_[np.sin(wt), np.cos(wt), np.ones_like(wt)]
        a, b, _ = np.linalg.lstsq(basis, y[sel], rcond=None)[0]
        out["phase_lag_deg"] = float(-math.degrees(math.atan2(b, a)))
        out["rms_error"] = float(np.sqrt(np.mean(e[sel] ** 2)))
    elif name == "wind":
        ev = (*tr.scenario.events_s, t[-1] + dt)
        settle: list[float] = []
        sse: list[float] = []
        for t0, t1 in itertools.pairwise(ev):
            s = _settling(t, e, t0, t1, SETTLING_BAND * step_size)
            settle.append(math.inf if s is None else s)
            sse.append(float(np.mean(np.abs(e[(t >= t1 - 1.0) & (t < t1)]))))
        worst = max(settle)
        out["settling_s"] = None if math.isinf(worst) else worst
        out["steady_state_error"] = max(sse)
        out["rms_error"] = float(np.sqrt(np.mean(e**2)))
    else:
        out["rms_error"] = float(np.sqrt(np.mean(e**2)))
    return out


def metrics(tr: Trace) -> dict[str, Any]:
    """The metrics M: {"V": C, "theta": C, "constraint_violations", "step_us_median", ...}."""
    med = float(np.median(tr.step_s) * 1e6) if tr.step_s else None
    return {
        "V": channel_metrics(tr, 0, STEP_V_M_S if tr.scenario.name == "step" else WIND_STEP_M_S),
        "theta": channel_metrics(tr, 1, STEP_THETA_RAD),
        "constraint_violations": tr.input_violations + tr.output_violations,
        "input_violations": tr.input_violations,
        "output_violations": tr.output_violations,
        "step_us_median": med,
        "peak_elevator_deg": float(math.degrees(np.max(np.abs(tr.u[:, 0])))),
        "peak_throttle_pct": float(100.0 * np.max(tr.u[:, 1])),
    }


def experiment(
    name: ScenarioName,
    controllers: tuple[ControllerName, ...] = ("mpc", "lqr"),
    p: GtmParams | None = None,
    design_model: ModelName = "plant",
    horizon: int = 10,
    intensity: Intensity = "moderate",
    seed: int = 0,
    clock: Callable[[], float] | None = None,
    disturbance_model: Literal["input", "state"] = "input",
) -> dict[str, Trace]:
    """Run one scenario for each controller (same trim, same disturbances)."""
    params = p or GtmParams()
    lin = linear_model(params, design_model)
    tp = trim(params, "plant")
    sc = scenario(name, intensity, seed)
    return {
        c: run(make_controller(c, lin, horizon=horizon, disturbance_model=disturbance_model),
               sc, params, tp, lin.dt_s, clock=clock)
        for c in controllers
    }
