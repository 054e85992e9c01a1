"""Many aircraft stepped together: the physics and onboard control of ``simulator.aircraft``'s
``Aircraft`` (GTM T-2 plant with Froude scaling, longitudinal MPC on DAQP or LQR, PI altitude
loop, lateral kinematics eq. 24/28–29, seeded Dryden turbulence), held as struct-of-arrays and
advanced for all aircraft by one numpy pass per Runge–Kutta stage.

* **State.** Column ``i`` of every per-aircraft array is one aircraft; the aircraft that a
  ``step`` advances are moved to the first columns (slots 0..k−1), so every batched operation
  works on views. Aircraft join (``add``) and leave (``remove``) at any time.
* **Schedule.** Each aircraft keeps its own control clock in GTM time (the autopilot runs every
  ``dt_s`` of GTM time, a vehicle step lasts ``dt/√λ`` GTM seconds): a step is split into
  segments at every aircraft's own control instants, exactly as ``Aircraft.step`` splits it; in
  one pass all aircraft advance by their own segment length h_i (h_i = 0 once an aircraft's step
  is done, which leaves its state bit for bit unchanged).
* **Plant and lateral model.** One RK4 step of ``PlantFloat.rhs`` and
  ``simulator.lateral.derivative`` on (10, k) arrays [V, α, q, θ, T, h, x, y, ψ, φ]; the
  horizontal airspeed V cos γ·√λ is held over a segment, as in ``Aircraft``. The aero
  polynomials are one (3 × 10) matrix product over the monomial basis ``gtm.BASIS``.
* **Autopilot.** At an aircraft's control instant: its Dryden gust sample, the altitude loop
  (θ_ref = α_trim(φ) + γ_cmd), then the MPC (offset-free observer, steady-state target and the
  condensed QP's data, eq. 18–22) or the LQR (eq. 14–17) — batched over aircraft that share a
  design point (airspeed and altitude of the linearisation). The QP is strictly convex (H ≻ 0),
  so when its unconstrained minimiser ΔU = −H⁻¹f meets every bound (eq. 20–22) it *is* the QP's
  solution: that minimiser is computed for all aircraft in one matrix product and DAQP is
  called (per aircraft, with its own warm-started workspace) only for the aircraft whose
  minimiser breaks a bound.

Equivalence with ``Aircraft`` (``tests/test_fleet.py``): the same operations in the same order
except the matrix products (the aero sums, the controllers' gains, the unconstrained QP step),
whose summation order differs — rounding-level differences that the stable closed loop keeps
at that level. Deterministic for given seeds; no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, TypeVar

import daqp
import numpy as np

from simulator.aircraft import (
    ALT_INTEGRATE_M,
    ALT_KD,
    ALT_KI,
    ALT_KP,
    BANK_TABLE_RAD,
    GAMMA_MAX_RAD,
    ControllerChoice,
    LongitudinalState,
    _design,
    froude_scale,
)
from simulator.atmosphere import EXPONENT, LAPSE_K_M, P0_PA, R_AIR, T0_K
from simulator.control.limits import Limits
from simulator.control.lqr import LqrController
from simulator.control.model import CONTROL_PERIOD_S, TRIM_ALTITUDE_M
from simulator.control.mpc import MpcController
from simulator.gtm import GtmParams, _coefficients
from simulator.lateral import G, LateralParams, LateralState
from simulator.turbulence import DrydenTurbulence, Intensity

NOISE_BLOCK = 256
"""Dryden samples drawn from an aircraft's generator at a time (3 normals each: the u filter's
one, then the w filter's two — the order ``DrydenTurbulence.sample`` draws them in)."""
EPS_S = 1e-12
"""A step's remainder, or the time to the next control instant, below which it is zero (as in
``Aircraft.step``)."""
MPC, LQR = 0, 1
_Key = TypeVar("_Key", bound=Hashable)
TELEMETRY_FIELDS = (
    "x_m", "y_m", "heading_deg", "roll_deg", "airspeed_m_s", "alpha_deg", "pitch_deg",
    "pitch_rate_deg_s", "thrust_n", "elevator_deg", "throttle_pct", "altitude_m", "wind_x_m_s",
    "wind_y_m_s", "airspeed_ref_m_s", "pitch_ref_deg",
)  # fmt: skip
"""``Aircraft.telemetry_fields``'s names, in its order."""

_ROWS: dict[str, tuple[tuple[int, ...], type]] = {
    # dynamic state
    "x": ((10,), float),  # V, α, q, θ, T, h (GTM units), x, y, ψ, φ (vehicle units)
    "u": ((2,), float),  # δe, δt: the applied input, also the controllers' u_{k−1}
    "gust": ((2,), float),  # u_g, w_g held since the last control instant (GTM units)
    "clock": ((), float),  # GTM time to the next control instant
    "h_int": ((), float),  # altitude loop integrator
    "refs": ((2,), float),  # [V, θ] references of the last control instant
    "steps": ((), np.int64),  # control instants so far
    "d_hat": ((2,), float),  # MPC input-disturbance estimate
    "pv": ((9,), float),  # MPC: [x, u, d̂] of the last prediction (deviations)
    "has_prev": ((), bool),
    "failures": ((), np.int64),  # DAQP solves that failed (the last input kept)
    "violated": ((), bool),  # the last raw command broke a bound (then clipped)
    "xu": ((), float),  # Dryden u filter state
    "xw": ((2,), float),  # Dryden w filter state
    "noise": ((3 * NOISE_BLOCK,), float),
    "cursor": ((), np.int64),
    "alt_ref": ((), float),  # altitude reference (vehicle metres), settable
    # constants of each aircraft
    "sq": ((), float),  # √λ
    "scale": ((), float),  # λ
    "gtm_v": ((), float),  # the GTM's airspeed reference
    "h0": ((), float),  # GTM altitude of the design point
    "alt0": ((), float),  # the vehicle's initial altitude
    "wind": ((2,), float),
    "tau": ((), float),  # roll time constant (vehicle seconds)
    "bank": ((), float),  # bank limit
    "design": ((), np.int64),
    "kind": ((), np.int64),  # MPC or LQR
    "x_trim": ((5,), float),
    "u_trim": ((2,), float),
    "y_trim": ((2,), float),
    "alpha_tab": ((len(BANK_TABLE_RAD),), float),
    "alpha_slope": ((len(BANK_TABLE_RAD) - 1,), float),
    "turbulent": ((), bool),
    "fu": ((3,), float),  # u filter: Φ, chol(Q_d), C
    "fw": ((10,), float),  # w filter: Φ (4, row-major), chol(Q_d) (4), C (2)
}


@dataclass(frozen=True)
class FleetSettings:
    """What every aircraft of a fleet shares: the airframe, the control period (GTM time), the
    MPC horizon and the actuator/output limits."""

    params: GtmParams = field(default_factory=GtmParams)
    dt_s: float = CONTROL_PERIOD_S
    horizon: int = 10
    limits: Limits = field(default_factory=Limits)
    unconstrained_first: bool = True
    """Take the batched unconstrained QP step where it meets every bound (the same optimum)
    and call DAQP only for the others; False calls DAQP for every aircraft, as ``Aircraft``."""


@dataclass(frozen=True)
class AircraftSpec:
    """One aircraft's own request: the arguments of ``Aircraft`` that may differ per aircraft."""

    controller: ControllerChoice = "mpc"
    wind: tuple[float, float] = (0.0, 0.0)
    turbulence: Intensity | None = None
    seed: int = 0
    start: LateralState = field(default_factory=lambda: LateralState(0.0, 0.0, 0.0, 0.0))
    lateral: LateralParams = field(default_factory=LateralParams)
    altitude_m: float = TRIM_ALTITUDE_M


@dataclass(frozen=True)
class _PlantConstants:
    """``plant_rhs``'s constants folded for the batched derivative."""

    qbar: np.ndarray
    """½ S ρ(h)/t(h)^(g/(L R) − 1): q̄S = qbar · t^(g/(L R) − 1) · V_a², t = T0 − L h."""
    rho_exp: np.ndarray
    half_chord: np.ndarray
    kx: np.ndarray
    kz: np.ndarray
    km: np.ndarray
    """Thrust moment per newton of thrust: r_z k_x − r_x k_z."""
    m: np.ndarray
    g: np.ndarray
    iyy: np.ndarray
    tau_e: np.ndarray
    t0: np.ndarray
    lapse: np.ndarray
    gravity: np.ndarray
    """Standard gravity of the lateral kinematics (``simulator.lateral.G``)."""
    angles: np.ndarray
    """Rows of [α, θ, ψ, φ] in the state."""

    @classmethod
    def of(cls, p: GtmParams) -> _PlantConstants:
        ce3 = math.cos(p.eps3_rad)
        kx, kz = math.cos(p.eps2_rad) * ce3, math.sin(p.eps2_rad) * ce3
        return cls(
            qbar=_c(0.5 * p.wing_area_m2 * P0_PA / (R_AIR * T0_K**EXPONENT)),
            rho_exp=_c(EXPONENT - 1.0),
            half_chord=_c(p.chord_m / 2.0),
            kx=_c(kx),
            kz=_c(kz),
            km=_c(p.r_z_m * kx - p.r_x_m * kz),
            m=_c(p.mass_kg),
            g=_c(p.g_m_s2),
            iyy=_c(p.iyy_kg_m2),
            tau_e=_c(p.engine_time_constant_s),
            t0=_c(T0_K),
            lapse=_c(LAPSE_K_M),
            gravity=_c(G),
            angles=np.array([1, 3, 8, 9]),
        )


def _c(v: float) -> np.ndarray:
    """A constant as a 0-d array: numpy multiplies arrays by it faster than by a float."""
    return np.array(float(v))


@dataclass(frozen=True)
class _ControlConstants:
    """The autopilot's constants, shaped to broadcast over (…, aircraft) arrays."""

    dt: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    integrate: np.ndarray
    int_lo: np.ndarray
    int_hi: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray
    last_cell: int
    last_bank: np.ndarray
    du: np.ndarray
    """Largest |Δu| per control period, (2, 1)."""
    umin: np.ndarray
    umax: np.ndarray
    ymin: np.ndarray
    ymax: np.ndarray
    lqr_tol: np.ndarray
    e_hi: np.ndarray
    t_lo: np.ndarray
    t_hi: np.ndarray
    de_hi: np.ndarray
    dt_hi: np.ndarray

    @classmethod
    def of(cls, s: FleetSettings) -> _ControlConstants:
        lim = s.limits
        du = lim.du_max(s.dt_s)
        tol = 1e-7  # MpcController's test of the applied input against its bounds
        return cls(
            dt=_c(s.dt_s), kp=_c(ALT_KP), ki=_c(ALT_KI), kd=_c(ALT_KD),
            integrate=_c(ALT_INTEGRATE_M), int_lo=_c(-0.05 / ALT_KI), int_hi=_c(0.05 / ALT_KI),
            g_lo=_c(-GAMMA_MAX_RAD), g_hi=_c(GAMMA_MAX_RAD),
            last_cell=len(BANK_TABLE_RAD) - 2, last_bank=_c(BANK_TABLE_RAD[-1]),
            du=du[:, None], umin=lim.u_min[:, None], umax=lim.u_max[:, None],
            ymin=lim.y_min[:, None], ymax=lim.y_max[:, None], lqr_tol=_c(1e-9),
            e_hi=_c(lim.u_max[0] + tol), t_lo=_c(lim.u_min[1] - tol),
            t_hi=_c(lim.u_max[1] + tol), de_hi=_c(du[0] + tol), dt_hi=_c(du[1] + tol),
        )  # fmt: skip


@dataclass(frozen=True)
class _Design:
    """A design point's controller matrices, shared by every aircraft flying at it."""

    mpc: MpcController | None
    """The template MPC: its QP (H, A, bounds, senses) seeds each aircraft's DAQP workspace."""
    matrices: dict[str, np.ndarray]
    """MPC: ``W`` = [G_f; G_y; Δ; S Δ; G_y' Δ] with Δ = −H⁻¹G_f, the QP's linear term, output
    shift and unconstrained step (with its input and output rows) as maps of
    z_v = [x − x_trim; u_prev − u_trim; d̂; r − y_trim]; the observer's ``Kd`` and ``ABd``.
    LQR: the gain ``K`` and the steady-state map ``ss``."""


@dataclass(eq=False)
class PreparedAircraft:
    """An aircraft built by ``Fleet.prepare`` and not yet in the fleet."""

    fleet: Fleet
    columns: dict[str, np.ndarray]
    qp: Any
    rng: np.random.Generator | None
    used: bool = False


@lru_cache(maxsize=32)
def _controller_design(s: FleetSettings, kind: int, gtm_v: float, h0: float) -> _Design:
    """The controller matrices at a design point (shared by fleets with the same settings;
    read only)."""
    lin, _ = _design(s.params, s.dt_s, gtm_v, h0)
    if kind == LQR:
        lqr = LqrController(lin, s.limits)
        return _Design(None, {"K": lqr.K, "ss": lqr._ss})
    mpc = MpcController(lin, s.limits, horizon=s.horizon)
    nm = mpc._nm
    Gf, Gy = mpc._G[:nm], mpc._G[nm:]
    step = -np.linalg.solve(mpc._H, Gf)  # ΔU of the unconstrained minimiser
    W = np.vstack([Gf, Gy, step, mpc._A[:nm] @ step, mpc._A[nm:] @ step])
    return _Design(mpc, {"W": W, "Kd": mpc._Kd, "ABd": mpc._ABd})


class Fleet:
    """N aircraft with ``Aircraft``'s physics and onboard control, stepped in one call."""

    def __init__(self, settings: FleetSettings | None = None, capacity: int = 8) -> None:
        self.settings = s = settings or FleetSettings()
        if s.dt_s <= 0.0:
            raise ValueError("dt_s: the control period must be positive")
        if s.horizon < 1:
            raise ValueError("horizon: the MPC needs at least one step")
        p = s.params
        self._coef = np.array([_coefficients(p.cl_terms), _coefficients(p.cd_terms),
                               [p.chord_m * c for c in _coefficients(p.cm_terms)]])  # fmt: skip
        self._c = _PlantConstants.of(p)
        self._k = _ControlConstants.of(s)
        self._three = np.arange(3)[:, None]
        self._thrust = tuple(p.n_engines * c * 100.0**i for i, c in enumerate(p.thrust_poly_n))
        self._n = 0
        self._cap = 0
        self._keys: list[Hashable] = []
        self._slot: dict[Hashable, int] = {}
        self._qp: list[Any] = []
        self._rng: list[np.random.Generator | None] = []
        self._designs: list[_Design] = []
        self._design_index: dict[tuple[int, float, float], int] = {}
        self._a: dict[str, np.ndarray] = {}
        self._version = 0
        """Counts changes of the fleet's state: a read-out snapshot is valid for one version."""
        self._snap: tuple[int, list[list[float]]] | None = None
        self._grow(max(1, capacity))

    # ------------------------------------------------------------------ membership

    def __len__(self) -> int:
        return self._n

    def __contains__(self, key: object) -> bool:
        return key in self._slot

    def keys(self) -> list[Hashable]:
        return list(self._keys[: self._n])

    def _grow(self, cap: int) -> None:
        for name, (shape, dtype) in _ROWS.items():
            new: np.ndarray = np.zeros((*shape, cap), dtype=dtype)
            old = self._a.get(name)
            if old is not None:
                new[..., : self._cap] = old
            self._a[name] = new
        extra = cap - self._cap
        self._keys += [None] * extra
        self._qp += [None] * extra
        self._rng += [None] * extra
        self._cap = cap

    def _swap(self, i: int, j: int) -> None:
        if i == j:
            return
        self._version += 1
        for a in self._a.values():
            a[..., [i, j]] = a[..., [j, i]]
        for lst in (self._keys, self._qp, self._rng):
            lst[i], lst[j] = lst[j], lst[i]  # type: ignore[assignment]
        self._slot[self._keys[i]] = i
        self._slot[self._keys[j]] = j

    def _design_for(self, kind: int, gtm_v: float, h0: float) -> int:
        key = (kind, gtm_v, h0)
        idx = self._design_index.get(key)
        if idx is not None:
            return idx
        self._designs.append(_controller_design(self.settings, kind, gtm_v, h0))
        self._design_index[key] = len(self._designs) - 1
        return len(self._designs) - 1

    def prepare(self, spec: AircraftSpec | None = None) -> PreparedAircraft:
        """Everything slow about a new aircraft (its design point's trim, linearisation and
        controller, its DAQP workspace, its Dryden filters), without touching the fleet's
        arrays: a caller may prepare in one thread while another steps the fleet."""
        spec = spec or AircraftSpec()
        if spec.controller not in ("mpc", "lqr"):
            raise ValueError(f"controller: {spec.controller!r} is not mpc or lqr")
        s = self.settings
        lat = spec.lateral
        scale, gtm_v = froude_scale(lat.airspeed_m_s)
        sq = math.sqrt(scale)
        h0 = max(0.0, spec.altitude_m)
        lin, alphas = _design(s.params, s.dt_s, gtm_v, h0)
        kind = MPC if spec.controller == "mpc" else LQR
        di = self._design_for(kind, gtm_v, h0)
        col: dict[str, np.ndarray] = {
            name: np.zeros(shape, dtype=dtype) for name, (shape, dtype) in _ROWS.items()
        }
        tp, st = lin.trim, spec.start
        col["x"][:6] = tp.x
        col["x"][6:] = (st.x_m, st.y_m, st.psi_rad, st.phi_rad)
        col["u"][:] = tp.u
        col["refs"][:] = (gtm_v, float(tp.x[3]))
        col["alt_ref"][...] = col["alt0"][...] = spec.altitude_m
        col["sq"][...], col["scale"][...], col["gtm_v"][...] = sq, scale, gtm_v
        col["h0"][...] = h0
        col["wind"][:] = (float(spec.wind[0]), float(spec.wind[1]))
        col["tau"][...], col["bank"][...] = lat.roll_time_constant_s, lat.bank_limit_rad
        col["design"][...], col["kind"][...] = di, kind
        col["x_trim"][:] = lin.x_trim
        col["u_trim"][:] = lin.u_trim
        col["y_trim"][:] = lin.C @ lin.x_trim
        col["alpha_tab"][:] = alphas
        col["alpha_slope"][:] = np.diff(alphas) / np.diff(BANK_TABLE_RAD)
        qp = None
        if kind == MPC:  # a workspace of its own, set up as MpcController.reset(trim input)
            tmpl = self._designs[di].mpc
            assert tmpl is not None
            qp = daqp.Model()
            qp.setup(tmpl._H.copy(), np.zeros(tmpl._nm), tmpl._A.copy(), tmpl._up.copy(),
                     tmpl._lo.copy(), tmpl._sense.copy())  # fmt: skip
        rng = None
        if spec.turbulence is not None:
            turb = DrydenTurbulence(
                spec.turbulence, max(spec.altitude_m, 3.0), lat.airspeed_m_s, s.dt_s * sq,
                spec.seed,
            )  # fmt: skip
            fu, fw = turb._u, turb._w  # the filters with their stationary start drawn
            col["turbulent"][...] = True
            col["xu"][...] = fu.x[0]
            col["xw"][:] = fw.x
            col["fu"][:] = (fu.phi[0, 0], fu.chol[0, 0], fu.c[0])
            col["fw"][:] = np.concatenate([fw.phi.ravel(), fw.chol.ravel(), fw.c])
            rng = turb._rng
            col["noise"][:] = rng.standard_normal(3 * NOISE_BLOCK)
        return PreparedAircraft(self, col, qp, rng)

    def insert(self, key: Hashable, prepared: PreparedAircraft) -> None:
        """Put a prepared aircraft into the fleet under ``key`` (cheap; once per preparation)."""
        if prepared.fleet is not self or prepared.used:
            raise ValueError("prepared: made by another fleet, or inserted already")
        if key in self._slot:
            raise ValueError(f"aircraft {key!r} is already in the fleet")
        if self._n == self._cap:
            self._grow(2 * self._cap)
        self._version += 1
        i = self._n
        for name, arr in self._a.items():
            arr[..., i] = prepared.columns[name]
        self._qp[i], self._rng[i] = prepared.qp, prepared.rng
        self._keys[i] = key
        self._slot[key] = i
        self._n += 1
        self._version += 1
        prepared.used = True

    def add(self, key: Hashable, spec: AircraftSpec | None = None) -> None:
        """A new aircraft at ``spec.start``, trimmed straight and level (as ``Aircraft``)."""
        if key in self._slot:
            raise ValueError(f"aircraft {key!r} is already in the fleet")
        self.insert(key, self.prepare(spec))

    def remove(self, key: Hashable) -> None:
        """The aircraft leaves the fleet (its mission ended); unknown keys raise KeyError."""
        i = self._slot[key]
        last = self._n - 1
        self._version += 1
        self._swap(i, last)
        del self._slot[key]
        self._keys[last] = None
        self._qp[last] = None
        self._rng[last] = None
        self._n -= 1
        self._version += 1

    # ------------------------------------------------------------------ the loop

    def _bring_forward(self, keys: Iterable[Hashable]) -> list[int]:
        """Move the aircraft to step into slots 0..k−1; their slots in the given order."""
        slots = [self._slot[k] for k in keys]
        k = len(slots)
        outside = [s for s in slots if s >= k]
        if outside:
            wanted = set(slots)
            spare = [s for s in range(k) if s not in wanted]
            for s, t in zip(outside, spare, strict=True):
                self._swap(s, t)
            slots = [self._slot[key] for key in keys]
        return slots

    def step(self, commands: Mapping[_Key, float], dt_s: float) -> None:
        """Advance the aircraft in ``commands`` (key → roll command φ_cmd, rad, held) by dt_s
        vehicle seconds, as ``Aircraft.step`` does each; the others stay where they are."""
        if dt_s <= 0.0:
            raise ValueError("dt_s: a step must be positive")
        if len(set(commands)) != len(commands):  # a Mapping has unique keys; guard anyway
            raise ValueError("commands: one command per aircraft")
        slots = self._bring_forward(commands)
        k = len(slots)
        if k == 0:
            return
        self._version += 1
        a = self._a
        cmd = np.empty(k)
        cmd[slots] = [float(c) for c in commands.values()]
        bank = a["bank"][:k]
        phic = np.minimum(bank, np.maximum(-bank, cmd))  # eq. 48, as lateral.derivative
        rem = dt_s / a["sq"][:k]
        clock = a["clock"][:k]
        dt = self.settings.dt_s
        while True:
            act = rem > EPS_S
            if not act.any():
                break
            need = act & (clock <= EPS_S)
            if need.any():
                self._control(np.flatnonzero(need))
                clock[need] = dt
            h = np.where(act, np.minimum(rem, clock), 0.0)
            self._advance(k, h, phic)
            rem -= h
            clock -= h
        self._version += 1  # a read-out taken during the step is not kept

    def _advance(self, k: int, h: np.ndarray, phic: np.ndarray) -> None:
        """One RK4 step of h_i GTM seconds for slots 0..k−1 (h_i = 0: unchanged): the plant
        (``PlantFloat.rhs``) with the lateral kinematics sped up by 1/√λ to GTM time (eq. 24/29
        with v = V cos γ·√λ held at the segment start), as ``Aircraft._advance``."""
        a = self._a
        X0 = a["x"][:, :k]
        de, thr = a["u"][0, :k], a["u"][1, :k]
        ug, wg = a["gust"][0, :k], a["gust"][1, :k]
        sq = a["sq"][:k]
        vh = X0[0] * np.cos(X0[3] - X0[1]) * sq  # held over the segment
        sv, swx, swy = sq * vh, sq * a["wind"][0, :k], sq * a["wind"][1, :k]
        gsv = sq * self._c.gravity / vh
        sqt = sq / a["tau"][:k]
        sphic = phic * sqt
        t_ss = np.zeros(k)
        for coef_i in reversed(self._thrust):  # engine thrust fit, Horner in the throttle
            t_ss = t_ss * thr + coef_i
        B = np.empty((10, k))  # the monomials of gtm.BASIS; rows 3, 5, 6 fixed over the step
        B[3] = 1.0
        B[5] = de * de
        B[6] = de
        c = self._c

        def deriv(X: np.ndarray) -> np.ndarray:
            V, q, T = X[0], X[2], X[4]
            K = np.empty((10, k))
            va = X[0] - ug
            aa = np.subtract(X[1], wg / V, out=B[2])
            t_k = c.t0 - c.lapse * X[5]  # ρ(h) ∝ t^(g/(L R) − 1), ISA troposphere
            qbar_s = (c.qbar * t_k**c.rho_exp) * (va * va)
            qh = np.divide(c.half_chord * q, va, out=B[9])
            a2 = np.multiply(aa, aa, out=B[1])
            np.multiply(a2, aa, out=B[0])
            np.multiply(aa, de, out=B[4])
            np.multiply(aa, qh, out=B[7])
            np.multiply(qh, qh, out=B[8])
            lift, drag, moment = np.multiply(self._coef @ B, qbar_s)  # moment row × c̄
            ang = X[c.angles]  # α, θ → γ, ψ, φ
            ang[1] -= ang[0]
            cos, sin = np.cos(ang), np.sin(ang)
            tx, tz = T * c.kx, T * c.kz
            np.subtract((tx * cos[0] + tz * sin[0] - drag) / c.m, c.g * sin[1], out=K[0])
            np.add(((tz * cos[0] - tx * sin[0] - lift) / c.m + c.g * cos[1] / cos[3]) / V, q,
                   out=K[1])  # fmt: skip
            np.divide(moment + T * c.km, c.iyy, out=K[2])
            K[3] = q
            np.divide(t_ss - T, c.tau_e, out=K[4])
            np.multiply(V, sin[1], out=K[5])
            np.add(sv * cos[2], swx, out=K[6])
            np.add(sv * sin[2], swy, out=K[7])
            np.multiply(gsv, sin[3] / cos[3], out=K[8])
            np.subtract(sphic, X[9] * sqt, out=K[9])
            return K

        half = h / 2
        k1 = deriv(X0)
        k2 = deriv(X0 + half * k1)
        k3 = deriv(X0 + half * k2)
        k4 = deriv(X0 + h * k3)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= h / 6.0
        X0 += k2

    def _gusts(self, ti: np.ndarray) -> None:
        """The Dryden gust of aircraft ``ti`` now, then advance their filters one step
        (``DrydenTurbulence.sample``: y = C x, x⁺ = Φ x + chol(Q_d) e)."""
        a = self._a
        cur = a["cursor"][ti]
        for j in np.flatnonzero(cur > 3 * NOISE_BLOCK - 3):  # a new block from its generator
            i = int(ti[j])
            rng = self._rng[i]
            assert rng is not None
            a["noise"][:, i] = rng.standard_normal(3 * NOISE_BLOCK)
            cur[j] = 0
        e = a["noise"][cur + self._three, ti]
        a["cursor"][ti] = cur + 3
        fu, fw = a["fu"][:, ti], a["fw"][:, ti]
        xu, xw = a["xu"][ti], a["xw"][:, ti]
        sq = a["sq"][ti]
        gust = np.empty((2, len(ti)))
        np.divide(fu[2] * xu, sq, out=gust[0])
        np.divide(fw[8] * xw[0] + fw[9] * xw[1], sq, out=gust[1])
        a["gust"][:, ti] = gust
        a["xu"][ti] = fu[0] * xu + fu[1] * e[0]
        xn = np.empty((2, len(ti)))
        np.add(fw[0] * xw[0] + fw[1] * xw[1], fw[4] * e[1] + fw[5] * e[2], out=xn[0])
        np.add(fw[2] * xw[0] + fw[3] * xw[1], fw[6] * e[1] + fw[7] * e[2], out=xn[1])
        a["xw"][:, ti] = xn

    def _control(self, ci: np.ndarray) -> None:
        """One autopilot cycle of the aircraft in slots ``ci`` (``Aircraft._control``): gust
        sample, altitude loop θ_ref = α_trim(φ) + γ_cmd, then the MPC or the LQR."""
        a, c = self._a, self._k
        turb = a["turbulent"][ci]
        if turb.any():
            self._gusts(ci[turb])
        n = len(ci)
        X = a["x"][:, ci]
        V, alpha, theta = X[0], X[1], X[3]
        e_h = (a["h0"][ci] + (a["alt_ref"][ci] - a["alt0"][ci]) / a["scale"][ci]) - X[5]
        h_dot = V * np.sin(theta - alpha)
        h_int = a["h_int"][ci]
        run = np.abs(e_h) < c.integrate  # conditional integration: no wind-up in climbs
        if run.any():
            h_int = np.where(run, np.minimum(np.maximum(h_int + e_h * c.dt, c.int_lo), c.int_hi),
                             h_int)  # fmt: skip
            a["h_int"][ci] = h_int
        g_cmd = np.minimum(np.maximum(c.kp * e_h + c.ki * h_int - c.kd * h_dot, c.g_lo), c.g_hi)
        # α_trim(|φ|): np.interp over the common bank grid, each aircraft's own table
        bank = np.abs(X[9])
        j = np.minimum(np.searchsorted(BANK_TABLE_RAD, bank, side="right") - 1, c.last_cell)
        cols = np.arange(n)
        tab = a["alpha_tab"][:, ci]
        a_ff = a["alpha_slope"][j, ci] * (bank - BANK_TABLE_RAD[j]) + tab[j, cols]
        if (bank >= c.last_bank).any():
            a_ff = np.where(bank >= c.last_bank, tab[-1], a_ff)
        refs = np.empty((2, n))
        refs[0] = a["gtm_v"][ci]
        np.add(a_ff, g_cmd, out=refs[1])
        a["refs"][:, ci] = refs
        meas = X[:5]  # sensed: V_a = V − u_g, α_a = α − w_g/V
        meas[1] -= a["gust"][1, ci] / V
        meas[0] -= a["gust"][0, ci]
        mpc = a["kind"][ci] == MPC
        if mpc.all():
            self._mpc(ci, meas, refs)
        elif not mpc.any():
            self._lqr(ci, meas, refs)
        else:
            self._mpc(ci[mpc], meas[:, mpc], refs[:, mpc])
            lqr = ~mpc
            self._lqr(ci[lqr], meas[:, lqr], refs[:, lqr])
        a["steps"][ci] += 1

    def _by_design(self, ci: np.ndarray, pick: str, v: np.ndarray) -> np.ndarray:
        """M_d @ v[:, i] for each aircraft i with M_d its design's matrix ``pick``."""
        des = self._a["design"][ci]
        first = des[0]
        if (des == first).all():
            return np.asarray(self._designs[first].matrices[pick] @ v)
        out: np.ndarray | None = None
        for d in np.unique(des):
            sel = des == d
            part = self._designs[int(d)].matrices[pick] @ v[:, sel]
            if out is None:
                out = np.empty((part.shape[0], v.shape[1]))
            out[:, sel] = part
        assert out is not None
        return out

    def _lqr(self, ci: np.ndarray, meas: np.ndarray, refs: np.ndarray) -> None:
        """``LqrController.step`` for aircraft ``ci`` (no integral action, as ``Aircraft``):
        u = u_s(r) − K (x − x_s(r)) through ``clip_command``."""
        a, c = self._a, self._k
        s = self._by_design(ci, "ss", refs - a["y_trim"][:, ci])
        dx = meas - a["x_trim"][:, ci] - s[:5]
        u_raw = a["u_trim"][:, ci] + s[5:] - self._by_design(ci, "K", dx)
        u_prev = a["u"][:, ci]
        u = np.minimum(np.maximum(u_raw, u_prev - c.du), u_prev + c.du)
        a["u"][:, ci] = np.minimum(np.maximum(u, c.umin), c.umax)
        a["violated"][ci] = (
            (u_raw > c.umax + c.lqr_tol) | (u_raw < c.umin - c.lqr_tol)
            | (np.abs(u_raw - u_prev) > c.du + c.lqr_tol)
        ).any(axis=0)  # fmt: skip

    def _mpc(self, ci: np.ndarray, meas: np.ndarray, refs: np.ndarray) -> None:
        """``MpcController.step`` for aircraft ``ci``: the input-disturbance observer, the QP's
        data as one product with z_v, the unconstrained step where it meets every bound and
        DAQP elsewhere, then the limiter."""
        a, c, N = self._a, self._k, self.settings.horizon
        n = len(ci)
        u_prev = a["u"][:, ci]
        y_trim = a["y_trim"][:, ci]
        zv = np.empty((11, n))
        z5 = np.subtract(meas, a["x_trim"][:, ci], out=zv[:5])
        np.subtract(u_prev, a["u_trim"][:, ci], out=zv[5:7])
        d_hat = a["d_hat"][:, ci]
        has_prev = a["has_prev"][ci]
        if has_prev.any():  # d̂ from the last one-step prediction error
            upd = d_hat + self._by_design(ci, "Kd", z5 - self._by_design(ci, "ABd", a["pv"][:, ci]))
            d_hat = upd if has_prev.all() else np.where(has_prev, upd, d_hat)
        zv[7:9] = d_hat
        np.subtract(refs, y_trim, out=zv[9:])
        out = self._by_design(ci, "W", zv).reshape(5, N, 2, n)
        f, shift, dU, rows_u, rows_y = out
        u_hi, u_lo = c.umax - u_prev, c.umin - u_prev
        y_hi = (c.ymax - y_trim) - shift
        y_lo = (c.ymin - y_trim) - shift
        if self.settings.unconstrained_first:
            slack = np.minimum(np.minimum(c.du - np.abs(dU), u_hi - rows_u),
                               np.minimum(rows_u - u_lo, np.minimum(y_hi - rows_y, rows_y - y_lo)))
            solve = np.flatnonzero(slack.min(axis=(0, 1)) < 0.0)  # fmt: skip
        else:
            solve = np.arange(n)
        step = dU[0]
        ok: np.ndarray | bool = True
        if solve.size:
            step = step.copy()
            ok = np.ones(n, dtype=bool)
            m = solve.size
            fT = np.ascontiguousarray(f[:, :, solve].transpose(2, 0, 1).reshape(m, 2 * N))
            up = np.empty((m, 3, N, 2))
            lo = np.empty((m, 3, N, 2))
            up[:, 0] = c.du[:, 0]
            lo[:, 0] = -c.du[:, 0]
            up[:, 1] = u_hi[:, solve].T[:, None, :]
            lo[:, 1] = u_lo[:, solve].T[:, None, :]
            up[:, 2] = y_hi[:, :, solve].transpose(2, 0, 1)
            lo[:, 2] = y_lo[:, :, solve].transpose(2, 0, 1)
            ups, los = up.reshape(m, 6 * N), lo.reshape(m, 6 * N)
            qps = self._qp
            for r, j in enumerate(solve.tolist()):
                qp = qps[ci[j]]
                qp.update(f=fT[r], bupper=ups[r], blower=los[r])
                x, _, flag, _ = qp.solve()
                if flag < 1:  # keep the last input: it satisfies every bound
                    ok[j] = False
                    step[:, j] = 0.0
                else:
                    step[:, j] = x[:2]
            a["failures"][ci] += ~ok
        u = u_prev + step
        du_e, du_t = np.abs(u[0] - u_prev[0]), np.abs(u[1] - u_prev[1])
        a["violated"][ci] = (
            (np.abs(u[0]) > c.e_hi) | (u[1] < c.t_lo) | (u[1] > c.t_hi)
            | (du_e > c.de_hi) | (du_t > c.dt_hi)
        )  # fmt: skip
        # the QP meets its bounds to its tolerance; the applied input meets them exactly
        u = np.minimum(np.maximum(np.minimum(np.maximum(u, u_prev - c.du), u_prev + c.du),
                                  c.umin), c.umax)  # fmt: skip
        pv = np.empty((9, n))
        pv[:5] = z5
        np.subtract(u, a["u_trim"][:, ci], out=pv[5:7])
        pv[7:] = d_hat
        a["pv"][:, ci] = pv
        a["d_hat"][:, ci] = d_hat
        a["has_prev"][ci] = True
        a["u"][:, ci] = u

    # ------------------------------------------------------------------ read-outs

    def _snapshot(self) -> list[list[float]]:
        """Every aircraft's telemetry fields (``TELEMETRY_FIELDS``) then ψ, φ in radians, one
        row per slot, computed for all aircraft at once and kept until the fleet changes."""
        version = self._version
        snap = self._snap
        if snap is not None and snap[0] == version:
            return snap[1]
        a, n = self._a, self._n
        x, u, refs = a["x"][:, :n], a["u"][:, :n], a["refs"][:, :n]
        sq, lam = a["sq"][:n], a["scale"][:n]
        deg = 180.0 / math.pi
        rows = np.empty((len(TELEMETRY_FIELDS) + 2, n))
        rows[0], rows[1] = x[6], x[7]
        rows[2], rows[3] = x[8] * deg, x[9] * deg
        rows[4] = (x[0] - a["gust"][0, :n]) * sq
        rows[5] = (x[1] - a["gust"][1, :n] / x[0]) * deg
        rows[6] = x[3] * deg
        rows[7] = x[2] / sq * deg
        rows[8] = x[4] * lam**3
        rows[9] = u[0] * deg
        rows[10] = 100.0 * u[1]
        rows[11] = a["alt0"][:n] + (x[5] - a["h0"][:n]) * lam
        rows[12:14] = a["wind"][:, :n]
        rows[14] = refs[0] * sq
        rows[15] = refs[1] * deg
        rows[16:] = x[8:10]
        table: list[list[float]] = rows.T.tolist()
        self._snap = (version, table)
        return table

    def lateral(self, key: Hashable) -> LateralState:
        """The paper's kinematic state [x, y, ψ, φ] (eq. 29) of one aircraft."""
        row = self._snapshot()[self._slot[key]]
        return LateralState(row[0], row[1], row[16], row[17])

    def longitudinal(self, key: Hashable) -> LongitudinalState:
        """``Aircraft.longitudinal``: the longitudinal figures in vehicle units."""
        i, a = self._slot[key], self._a
        x = [float(v) for v in a["x"][:6, i]]
        ug, wg = float(a["gust"][0, i]), float(a["gust"][1, i])
        sq, lam = float(a["sq"][i]), float(a["scale"][i])
        return LongitudinalState(
            airspeed_m_s=(x[0] - ug) * sq,
            alpha_rad=x[1] - wg / x[0],
            pitch_rate_rad_s=x[2] / sq,
            pitch_rad=x[3],
            thrust_n=x[4] * lam**3,
            altitude_m=float(a["alt0"][i]) + (x[5] - float(a["h0"][i])) * lam,
            elevator_rad=float(a["u"][0, i]),
            throttle=float(a["u"][1, i]),
            airspeed_ref_m_s=float(a["refs"][0, i]) * sq,
            pitch_ref_rad=float(a["refs"][1, i]),
            flight_path_rad=x[3] - x[1],
        )

    def telemetry_fields(self, key: Hashable) -> dict[str, Any]:
        """``Aircraft.telemetry_fields``: field names of ``schemas.Telemetry`` (degrees)."""
        return dict(zip(TELEMETRY_FIELDS, self._snapshot()[self._slot[key]], strict=False))

    def set_altitude_ref(self, key: Hashable, altitude_m: float) -> None:
        """The altitude the autopilot holds from now on (``Aircraft.altitude_ref_m``)."""
        self._a["alt_ref"][self._slot[key]] = float(altitude_m)
        self._version += 1

    def failures(self, key: Hashable) -> int:
        """QP solves of this aircraft's MPC that failed (the last input was kept)."""
        return int(self._a["failures"][self._slot[key]])

    def control_steps(self, key: Hashable) -> int:
        return int(self._a["steps"][self._slot[key]])

    def violated(self, key: Hashable) -> bool:
        """Whether the last raw command broke a bound (and was clipped)."""
        return bool(self._a["violated"][self._slot[key]])
