"""From the ground to the planned path: takeoff, the climb circle, and where the path is joined.

A fixed-wing mission that starts on the ground needs NAV_TAKEOFF (pitch and altitude), then a
climb to the planned altitude before the first connectivity-planned leg is flown. The climb is
a NAV_LOITER_TO_ALT circle placed *tangent to the planned path*: the aircraft circles while it
climbs, and once at altitude leaves the circle when its heading points at the next waypoint
(ArduPlane ``ModeLoiter::isHeadingLinedUp``, PX4 the same tangent exit), which by construction
is the tangent point Q on the planned leg, flying along that leg. Q is the earliest point along
the planned path (5 m steps) whose circle fits:

- the disc of the *flown* radius (planners/autopilot_nav.py) plus the margin lies inside the
  map bounds (the inclusion fence, eq. 49), and the ring the aircraft flies,
  [min(commanded, flown) − margin, flown + margin], is clear of every inflated zone (eq. 50);
- the climb-out (launch → takeoff point, straight on the launch heading) keeps eq. (50) with the
  margin, and so does the way onto the circle: the segment from the takeoff point, along the
  line through the centre, to the ring's inner edge (outside the circle the aircraft flies
  towards it, inside it spirals out).

The planned path before Q is not flown (``skipped_m``): the start of a plan is 50 m from two
edges of the default map, where no circle of ~100 m fits; the summary says how much is skipped.
Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planners.simplify import leg_clearance
from schemas.mission import Bounds, NoFlyZone

SEARCH_STEP_M = 5.0


@dataclass(frozen=True)
class TakeoffModel:
    """The climb-out the exporter assumes for NAV_TAKEOFF (measured in SITL: docs/export.md)."""

    ground_roll_m: float = 60.0
    climb_gradient: float = 0.15
    """Height gained per metre flown over the ground while taking off."""

    def climb_out_m(self, altitude_m: float) -> float:
        return self.ground_roll_m + altitude_m / self.climb_gradient


@dataclass(frozen=True)
class Climb:
    launch_xy: tuple[float, float]
    heading_deg: float
    """Launch heading, degrees counter-clockwise from East (the StartPose convention)."""
    takeoff_xy: tuple[float, float]
    """Where the takeoff altitude is expected, straight ahead of the launch point."""
    centre_xy: tuple[float, float]
    clockwise: bool
    flown_radius_m: float
    join_xy: tuple[float, float]
    """Q: the tangent point where the aircraft leaves the circle along the planned leg."""
    join_leg: int
    """Q lies on the leg from waypoint ``join_leg`` to ``join_leg + 1``."""
    skipped_m: float
    """Length of the planned path before Q."""


def _inside(p: np.ndarray, b: Bounds, margin: float) -> bool:
    return bool(b.x_min_m + margin <= p[0] <= b.x_max_m - margin
                and b.y_min_m + margin <= p[1] <= b.y_max_m - margin)


def plan_climb(points: Sequence[tuple[float, float]], launch_xy: tuple[float, float],
               heading_deg: float, bounds: Bounds, zones: Sequence[NoFlyZone],
               inflate_m: float, flown_radius_m: float, margin_m: float,
               climb_out_m: float, commanded_radius_m: float | None = None) -> Climb | str:
    """The earliest feasible climb circle tangent to the path ``points``, or the reason none
    fits."""
    pts = np.asarray(points, dtype=np.float64)
    centres = np.array([[z.x_m, z.y_m] for z in zones], dtype=np.float64).reshape(-1, 2)
    radii = np.array([z.radius_m + inflate_m for z in zones], dtype=np.float64)
    launch = np.asarray(launch_xy, dtype=np.float64)
    h = math.radians(heading_deg)
    takeoff = launch + climb_out_m * np.array([math.cos(h), math.sin(h)])
    if not (_inside(launch, bounds, 0.0) and _inside(takeoff, bounds, margin_m)):
        return (f"the climb-out ({climb_out_m:.0f} m on heading {heading_deg:g}° from the "
                "launch point) leaves the map bounds")
    climb_out_clear = leg_clearance(launch, takeoff, centres, radii)
    if len(climb_out_clear) and float(np.min(climb_out_clear)) < margin_m:
        zone = zones[int(np.argmin(climb_out_clear))].id
        return f"the climb-out from the launch point passes within {margin_m:g} m of zone {zone!r}"
    disc = flown_radius_m + margin_m
    inner = max(0.0, min(commanded_radius_m or flown_radius_m, flown_radius_m) - margin_m)
    travelled = 0.0
    for k in range(len(pts) - 1):
        a, b = pts[k], pts[k + 1]
        length = float(np.linalg.norm(b - a))
        if length == 0.0:
            continue
        u = (b - a) / length
        for s in np.arange(0.0, length, SEARCH_STEP_M):
            q = a + s * u
            for clockwise in (True, False):
                normal = np.array([u[1], -u[0]]) if clockwise else np.array([-u[1], u[0]])
                c = q + flown_radius_m * normal
                if not _inside(c, bounds, disc):
                    continue
                if len(radii):
                    d = np.hypot(*(centres - c).T)
                    if np.any((d + radii >= inner) & (d - radii <= disc)):
                        continue  # a zone meets the ring
                    to_c = takeoff - c
                    dist = float(np.linalg.norm(to_c))
                    edge = c + (to_c / dist * inner if dist > 0 else 0.0)
                    approach = leg_clearance(takeoff, edge, centres, radii)
                    if float(np.min(approach)) < margin_m:
                        continue
                return Climb(launch_xy=(float(launch[0]), float(launch[1])),
                             heading_deg=heading_deg,
                             takeoff_xy=(float(takeoff[0]), float(takeoff[1])),
                             centre_xy=(float(c[0]), float(c[1])), clockwise=clockwise,
                             flown_radius_m=flown_radius_m,
                             join_xy=(float(q[0]), float(q[1])), join_leg=k,
                             skipped_m=travelled + float(s))
        travelled += length
    return (f"no climb circle of flown radius {flown_radius_m:.1f} m (+{margin_m:g} m) tangent "
            "to the planned path fits inside the bounds and clear of the zones")
