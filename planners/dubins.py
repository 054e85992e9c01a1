"""The shortest turn-then-straight path to a point with a bounded turn radius (Dubins 1957, free
final heading): a closed form the least-time flight is checked against (tests/test_min_time.py).
Pure numpy."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def dubins_to_point(fwd: Array, left: Array, R: float) -> Array:
    """Shortest length from the origin heading +x to the points (fwd, left) with turn radius R,
    free final heading: turn towards the point's side, then straight (CS); a point inside that
    turning circle is reached around the opposite circle (an upper bound on the CC path)."""
    side = np.abs(left)

    def cs(cy: float) -> Array:
        dc2 = fwd**2 + (side - cy) ** 2
        straight = np.sqrt(np.maximum(dc2 - R * R, 0.0))
        spread = np.arctan2(straight, R)  # acos(R / d_c)
        if cy > 0:  # counter-clockwise around (0, R), towards the point
            arc = np.mod(np.arctan2(side - cy, fwd) - spread + 0.5 * math.pi, 2 * math.pi)
        else:  # clockwise around (0, −R), away from the point
            arc = np.mod(0.5 * math.pi - np.arctan2(side - cy, fwd) - spread, 2 * math.pi)
        arc = np.where(arc > 2 * math.pi - 1e-6, 0.0, arc)  # −0 wraps to 2π: straight ahead
        return np.asarray(R * arc + straight)

    inside = fwd**2 + (side - R) ** 2 < R * R
    return np.where(inside, cs(-R), cs(R))


__all__ = ["dubins_to_point"]
