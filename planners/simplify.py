"""Dense trajectory → short waypoint list for an autopilot.

A Ramer–Douglas–Peucker split with one more reason to split: a leg is accepted only when

1. every dense point it replaces lies within ``tolerance_m`` of it (distance to the segment), and
2. the straight leg keeps the inflated no-fly clearance of paper eq. (50):
   dist(leg, zone centre) − (r_area + r_UAV) ≥ 0 for every zone, and, with ``margin_m`` > 0,
   ≥ min(margin_m, the smallest clearance of the dense points it replaces) for each zone: the
   legs keep an autopilot's tracking margin wherever the trajectory does, and never come closer
   to a zone than the trajectory itself.

Distance to a segment is convex along a straight line, so bounding the deviation at the dense
vertices bounds it along the whole dense polyline. A leg failing (2) is split at the dense point
nearest the offending zone. A leg between two consecutive dense points cannot be split: if it
violates (2), the trajectory itself enters the inflated zone, and the result says so through a
negative ``min_clearance_m``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.mission import NoFlyZone

DEFAULT_TOLERANCE_M = 5.0
CLEARANCE_SLACK_M = 1e-9
"""Round-off allowed on the clearance test."""

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Simplified:
    """A simplified path: ``indices`` into the dense trajectory, first and last always kept."""

    indices: tuple[int, ...]
    points: tuple[tuple[float, float], ...]
    tolerance_m: float
    max_deviation_m: float
    """Worst distance from a dense point to the leg that replaces it."""
    min_clearance_m: float | None
    """Smallest dist(leg, zone) − (r_area + r_UAV) over legs and zones; None without zones."""
    dense_count: int

    @property
    def count(self) -> int:
        return len(self.points)


def point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distances of the points ``p`` (n×2) to the segment a–b."""
    ab = b - a
    denom = float(ab @ ab)
    if denom == 0.0:
        return np.asarray(np.hypot(*(p - a).T), dtype=np.float64)
    t = np.clip(((p - a) @ ab) / denom, 0.0, 1.0)
    foot = a + t[:, None] * ab
    return np.asarray(np.hypot(*(p - foot).T), dtype=np.float64)


def leg_clearance(a: Array, b: Array, centres: Array, radii: Array) -> Array:
    """dist(segment a–b, zone centre) − inflated radius, per zone (eq. 50 on the whole leg)."""
    if len(radii) == 0:
        return np.zeros(0)
    return point_segment_distance(centres, a, b) - radii


def simplify_path(
    xy: Sequence[tuple[float, float]] | Array,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    zones: Sequence[NoFlyZone] = (),
    inflate_m: float = 0.0,
    margin_m: float = 0.0,
) -> Simplified:
    """Simplify the dense path ``xy`` (n×2, metres, n ≥ 1); see the module docstring."""
    if not tolerance_m >= 0.0:
        raise ValueError(f"tolerance_m: must be ≥ 0, got {tolerance_m}")
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    if n == 0:
        raise ValueError("trajectory: no points")
    centres = np.array([[z.x_m, z.y_m] for z in zones], dtype=np.float64).reshape(-1, 2)
    radii = np.array([z.radius_m + inflate_m for z in zones], dtype=np.float64)
    if n == 1:
        return Simplified((0,), ((float(pts[0, 0]), float(pts[0, 1])),), tolerance_m, 0.0,
                          None if len(radii) == 0 else float(np.min(
                              np.hypot(*(centres - pts[0]).T) - radii)), 1)
    keep = {0, n - 1}
    worst_dev = 0.0
    worst_clear = np.inf
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        a, b = pts[i], pts[j]
        split: int | None = None
        dev = 0.0
        if j - i >= 2:
            d = point_segment_distance(pts[i + 1:j], a, b)
            k = int(np.argmax(d))
            dev = float(d[k])
            if dev > tolerance_m:
                split = i + 1 + k
        clear = leg_clearance(a, b, centres, radii)
        need = np.zeros(len(radii))
        if margin_m > 0.0 and len(radii):
            dense = np.hypot(pts[i:j + 1, None, 0] - centres[None, :, 0],
                             pts[i:j + 1, None, 1] - centres[None, :, 1]) - radii[None, :]
            need = np.maximum(0.0, np.minimum(margin_m, dense.min(axis=0)))
        short = clear - need
        inside = len(clear) > 0 and float(np.min(short)) < -CLEARANCE_SLACK_M
        if split is None and inside and j - i >= 2:
            zone = int(np.argmin(short))
            split = i + 1 + int(np.argmin(np.hypot(*(pts[i + 1:j] - centres[zone]).T)))
        if split is not None:
            keep.add(split)
            stack += [(i, split), (split, j)]
            continue
        worst_dev = max(worst_dev, dev)
        if len(clear):
            worst_clear = min(worst_clear, float(np.min(clear)))
    idx = tuple(sorted(keep))
    return Simplified(
        indices=idx,
        points=tuple((float(pts[k, 0]), float(pts[k, 1])) for k in idx),
        tolerance_m=tolerance_m,
        max_deviation_m=worst_dev,
        min_clearance_m=None if len(radii) == 0 else float(worst_clear),
        dense_count=n,
    )
