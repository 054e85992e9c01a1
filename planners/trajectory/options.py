"""The settings of each planner preset: frozen, typed, documented, validated in one place.

A ``MissionPlanner`` takes its preset's options object (the defaults are what the service and
every command fly); benchmarks and tests that try another setting pass another object, never a
patched module. The horizon NLP's build cache is keyed by the whole ``NlpOptions`` (plus the
request's vehicle, horizon and wind class), so no setting can serve a stale NLP. The reasons
for each default, with their measurements, are in docs/formulation.md (planner §2–4a).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from planners.guidance import Guidance
    from schemas.mission import MissionRequest, ObjectiveWeights


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name}: must be positive, got {value!r}")


@dataclass(frozen=True)
class NlpOptions:
    """The `skytether` horizon NLP (planners/trajectory/horizon_nlp.py): what its build depends
    on besides the request."""

    node_step_s: float = 0.25
    """Shooting interval Δ (RK4, φ_cmd held): M = N·Ts / Δ intervals over the paper's horizon."""
    horizon_factor: float = 1.0
    """The horizon is this multiple of the request's N·Ts (the paper's 6 s)."""
    zone_slots: int = 8
    """No-fly zones the horizon can reach, nearest first, as hard constraints (eq. 50)."""
    station_slots: int = 16
    """Stations whose coverage comes nearest the aircraft, in the outage term (eq. 31–33)."""
    wind_class_m_s: float = 4.0
    """Built NLPs are shared by wind classes this wide (the horizon's reach sizes the patches)."""
    patch_spacing_m: float = 20.0
    """Knot spacing of the position cost-to-go V patch (cubic B-spline, parameters)."""
    heading_patch_spacing_m: float = 40.0
    """Knot spacing of the heading-excess H patch (a multiple of the lattice spacing)."""
    coverage_softness_m: float = 5.0
    """Softness s of the best-server outage o(p) = Π_i (1 − σ((r_i² − χ_i²)/(2 r_i s)))."""
    discretisation_margin_m: float = 1.0
    """Added to r_area + r_uav at the nodes: covers the chord between nodes (< 0.5 m sagitta)."""
    rate_weight: float = 0.02
    """Weight of the φ_cmd rate penalty (eq. 36's R) relative to W_o1 + 0.05."""
    box_margin_m: float = 1.5
    """The nodes keep this far inside the area (eq. 49, hard until arrival): less than the
    way-out test's margin (planners/escape.py), more than the plan check's."""
    turn_room_margin_m: float = 3.0
    """The last node keeps this beyond the room its turn back towards an edge needs."""
    turn_room_free_turns: float = 2.0
    """Within this many (largest ground) turn radii of the target the last node needs no room to
    turn back: the target is its way out."""
    arrival_margin_m: float = 4.0
    """The arrival indicator A switches off this far inside the arrival radius."""
    arrival_softness_m: float = 2.0
    """Softness of the arrival indicator (a plan passing near the disc keeps a gradient into it)."""
    solver: str = "ipopt"
    """``ipopt``, ``fatrop``, or ``sqpmethod:<qpsol>`` (qpoases, osqp, qrqp); see
    benchmarks/planner.py."""
    max_iter: int = 60
    """IPOPT's iteration cap (an iteration limit is a failure, then a fallback)."""
    realtime: bool = True
    """True (the planner service): IPOPT stops at the request's ``solve_budget_s`` of wall and
    CPU time, and the route candidate is solved only while the warm solve left half of it.
    False (offline flights: ``skytether plan``, the sweep and robustness benchmarks): the
    iteration cap alone, and the route candidate at every due replan, so an offline flight is
    the same on any machine under any load (``OFFLINE_GUARD_S`` stops a runaway solve)."""
    acceptable_iter: int = 1
    """IPOPT stops at the first iterate within its acceptable tolerance (1e-2): every plan is
    rollout-checked before it is flown and the next solve polishes it."""
    sqp_iter: int = 3
    """Iteration cap of ``sqpmethod``."""

    def __post_init__(self) -> None:
        for name in ("node_step_s", "horizon_factor", "wind_class_m_s", "patch_spacing_m",
                     "heading_patch_spacing_m", "coverage_softness_m", "arrival_softness_m"):
            _positive(name, getattr(self, name))
        if self.zone_slots < 1 or self.station_slots < 1 or self.max_iter < 1:
            raise ValueError("zone_slots, station_slots and max_iter: at least 1")
        if self.solver not in ("ipopt", "fatrop") and not self.solver.startswith("sqpmethod:"):
            raise ValueError(f"solver: ipopt, fatrop or sqpmethod:<qpsol>, got {self.solver!r}")

    def key(self) -> str:
        """A stable text of every field (the build cache's key)."""
        return json.dumps(asdict(self), sort_keys=True)


@dataclass(frozen=True)
class RouteOptions:
    """The route candidate: a second solve from a guess along the flyable lattice's route (a
    warm start otherwise stays in the corridor it chose)."""

    enabled: bool = True
    every: int = 4
    """Every this many solves ..."""
    from_turns: float = 4.0
    """... beyond this many turn radii of the target (where V is the flyable lattice's) ..."""
    gain: float = 0.05
    """... kept when its objective is lower by this (s of weighted flight); not when the warm
    solve used half the solve budget."""
    start_phase_s: float = 5.0
    """For this long from the mission's start every solve has a route candidate, along the
    route via the flown entries from the current pose, and the two are judged by their horizon
    flown on into the lattice from its end pose (``SkytetherHorizon._pose_price``), not by the
    NLP's terminal cost: which way to turn round is decided there (0: off) ..."""
    aligned_deg: float = 20.0
    """... until the cheapest entry from the current pose turns less than this: the aircraft
    has turned round (or never had to)."""
    pose_priced: bool = False
    """After the start phase, too, the route candidate follows the route via the entries from
    the current pose and the two solves are judged by their horizons flown on into the lattice
    (``SkytetherHorizon._pose_price``), not by the NLP's terminal cost."""
    pose_gain: float = 0.05
    """... kept when its price is lower by this (s of weighted flight)."""
    start_pursuit: bool = True
    """In the start phase the pursuit of the entry route itself is a third candidate, flown when
    its horizon flown on into the lattice is cheaper (``SkytetherHorizon._start_pursuit``)."""


@dataclass(frozen=True)
class GuidanceOptions:
    """The global guidance the horizon's terminal cost comes from (planners/guidance.py,
    planners/heading_lattice.py)."""

    margin_m: float = 8.0
    """Heading-free lattice: edges keep r_area + r_uav + this + ``margin_per_wind_s`` × W."""
    margin_per_wind_s: float = 0.25
    """Downwind the ground turn radius grows (95 → 190 m at 10 m/s): gaps a point mass can use
    are not flyable."""
    heading_margin_m: float = 2.0
    """Flyable lattice: primitives keep r_area + r_uav + this (turn radii are built in)."""
    bank_fraction: float = 0.95
    """The flyable lattice turns at this fraction of the bank limit (room for the NLP)."""
    excess_smooth_nodes: int = 5
    """The heading excess H the NLP prices is the least of H over this many lattice nodes
    square around a node, per direction (1: none)."""
    flyable_from_turns: float = 3.0
    """Within this many air turn radii of the target V is the heading-free one ..."""
    flyable_blend_turns: float = 1.0
    """... blending linearly into the flyable lattice's min_θ V over this many radii further."""


@dataclass(frozen=True)
class CheckOptions:
    """What a plan must show before it is flown (MissionPlanner._check) and the fallbacks."""

    zone_margin_m: float = 0.3
    """The rollout (0.05 s sub-steps) keeps this beyond r_area + r_uav."""
    area_margin_m: float = 1.0
    """The rollout keeps this inside the area until it arrives."""
    continuation_s: float = 6.0
    """A route-pursuit continuation beyond a horizon must keep out of the zones and inside the
    area this long."""
    pursuit_lookaheads_m: tuple[float, ...] = (50.0, 25.0)
    """Look-aheads tried for the route-pursuit continuation."""


@dataclass(frozen=True)
class CaptureOptions:
    """Target capture (planners/trajectory/capture.py)."""

    every: int = 4
    """The standard candidates are simulated every this many replans near the target (and
    whenever nothing is committed); the committed capture and the NLP's plan every replan."""
    disc_margin_m: float = 2.0
    """A capture must come this much inside the arrival radius."""
    zone_margin_m: float = 0.3
    """... and keep this beyond r_area + r_uav (the plan check's margin)."""
    gain: float = 2.0
    """Pursuit gain K_η (rad of bank per rad of track error): saturates beyond 15°."""
    holds_s: tuple[float, ...] = (2.0, 4.0, 7.0, 10.0)
    """Go-around hold times."""
    max_s: float = 120.0
    """A capture must arrive within this."""
    commit_tol_s: float = 0.25
    """The NLP's plan is flown instead of the best capture when its capture costs at most this
    much more (W_o1·s + W_o2·s)."""


@dataclass(frozen=True)
class ReplanOptions:
    """Event-triggered replanning: at a replan instant the solve is skipped (the plan in force
    stands) while the aircraft is on it and nothing new is known."""

    skip_on_plan: bool = False
    position_tol_m: float = 1.5
    """On the plan: within this of the plan's state at this instant ..."""
    heading_tol_deg: float = 2.0
    roll_tol_deg: float = 3.0
    min_horizon_s: float = 4.0
    """... with at least this much of the plan left ..."""
    max_skips: int = 1
    """... and at most this many skips in a row (the plan's age stays within max_skips + 1
    replan periods)."""


@dataclass(frozen=True)
class SkytetherOptions:
    """The `skytether` preset."""

    nlp: NlpOptions = field(default_factory=NlpOptions)
    route: RouteOptions = field(default_factory=RouteOptions)
    guidance: GuidanceOptions = field(default_factory=GuidanceOptions)
    check: CheckOptions = field(default_factory=CheckOptions)
    capture: CaptureOptions = field(default_factory=CaptureOptions)
    replan: ReplanOptions = field(default_factory=ReplanOptions)


@dataclass(frozen=True)
class PaperOptions:
    """The `paper` preset (planners/trajectory/paper_nlp.py)."""

    max_iter: int = 150
    """IPOPT's iteration cap for the faithful NLP."""


PresetOptions = SkytetherOptions | PaperOptions
PresetName = Literal["skytether", "paper"]


OFFLINE_GUARD_S = 30.0
"""Wall and CPU limit of one solve when ``NlpOptions.realtime`` is False."""


def default_options(preset: PresetName) -> PresetOptions:
    """The planner service's settings of a preset."""
    return SkytetherOptions() if preset == "skytether" else PaperOptions()


def offline_options(preset: PresetName) -> PresetOptions:
    """A preset's settings for an offline flight: the service's, without the real-time budget
    (``NlpOptions.realtime``; the `paper` preset keeps its budget)."""
    if preset == "paper":
        return PaperOptions()
    return SkytetherOptions(nlp=NlpOptions(realtime=False))


def with_overrides(options: SkytetherOptions, settings: list[str]) -> SkytetherOptions:
    """``options`` with ``group.field=value`` settings applied (benchmark flags such as
    ``--set guidance.bank_fraction=0.95``); values are parsed as the field's type (a tuple as
    comma-separated numbers)."""
    import dataclasses

    for item in settings:
        path, sep, text = item.partition("=")
        group, dot, name = path.strip().partition(".")
        if not sep or not dot or group not in {f.name for f in dataclasses.fields(options)}:
            raise ValueError(f"--set: expected GROUP.FIELD=VALUE, got {item!r}")
        sub = getattr(options, group)
        kinds = {f.name: f.type for f in dataclasses.fields(sub)}
        if name not in kinds:
            raise ValueError(f"--set: {group} has no setting {name!r} ({', '.join(kinds)})")
        kind = str(kinds[name])
        value: object
        if kind.startswith("tuple"):
            value = tuple(float(v) for v in text.split(","))
        elif kind == "bool":
            value = text.strip().lower() in ("1", "true", "yes", "on")
        elif kind == "int":
            value = int(text)
        elif kind == "float":
            value = float(text)
        else:
            value = text.strip()
        options = dataclasses.replace(options, **{group: dataclasses.replace(sub, **{name: value})})
    return options


def guidance_for(request: MissionRequest, weights: ObjectiveWeights,
                 options: GuidanceOptions | None = None) -> Guidance:
    """The global guidance (cost-to-go field and route) the ``skytether`` preset steers by, with
    its wind-dependent clearance margin (here, without CasADi, so the console can recompute a
    mission's route with the planner's own rule)."""
    from planners.guidance import Guidance

    g = options or GuidanceOptions()
    return Guidance(request, weights, margin_m=g.margin_m + g.margin_per_wind_s
                    * request.wind.speed_m_s)


__all__ = ["CaptureOptions", "CheckOptions", "GuidanceOptions", "NlpOptions", "PaperOptions",
           "PresetOptions", "ReplanOptions", "RouteOptions", "SkytetherOptions",
           "default_options", "guidance_for", "with_overrides"]
