"""Figures of one flown mission (docs/formulation.md, planner §5), from a sampled trajectory at
any sampling rate.

Integration rule (the same for 100 Hz simulation and 20 Hz telemetry): the samples are joined
by straight segments, linear in time. Each segment is cut into sub-steps of at most
``SUBSTEP_S`` (10 ms); a sub-step counts as disconnected when its midpoint lies outside every
station's coverage disc (χ > r_BS, eq. 33), so disconnection time is the midpoint-rule integral
of the outage indicator. Clearance to a no-fly zone is measured exactly on each segment (closest
point of the segment to the zone centre) against r_area + r_uav (eq. 50); an incursion is one
maximal run of consecutive segments with negative clearance. The mission is reached at the first
point of the polyline within the arrival radius (closest point of a segment, so it cannot be
overflown between samples); every figure is integrated up to that instant.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from schemas.messages import MissionMetrics
from schemas.mission import MissionRequest

SUBSTEP_S = 0.01
BANK_LIMIT_TOLERANCE_DEG = 0.5
"""|φ| within this of the bank limit counts as time at the bank limit."""

Array = NDArray[np.float64]


def _segment_distance(ax: Array, ay: Array, bx: Array, by: Array, px: float, py: float
                      ) -> tuple[Array, Array]:
    """Distance from point p to each segment a→b, and the segment parameter of the closest point."""
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(L2 > 0.0, ((px - ax) * dx + (py - ay) * dy) / np.where(L2 > 0, L2, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    cx, cy = ax + u * dx, ay + u * dy
    return np.hypot(cx - px, cy - py), u


def resample(t_s: Array, *cols: Array, max_step_s: float = SUBSTEP_S) -> tuple[Array, ...]:
    """Linear resampling so that no step exceeds ``max_step_s`` (original samples kept)."""
    if t_s.size < 2:
        return (t_s, *cols)
    dt = np.diff(t_s)
    n = np.maximum(1, np.ceil(dt / max_step_s - 1e-9).astype(int))
    seg = np.repeat(np.arange(dt.size), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    out_t = np.append(t_s[seg] + frac * dt[seg], t_s[-1])
    out = [out_t]
    for c in cols:
        out.append(np.append(c[seg] + frac * (c[seg + 1] - c[seg]), c[-1]))
    return tuple(out)


def covered(x_m: Array, y_m: Array, request: MissionRequest) -> NDArray[np.bool_]:
    """True where some station's coverage disc contains the point (χ ≤ r_BS)."""
    ok = np.zeros(np.shape(x_m), dtype=bool)
    for s in request.map.base_stations:
        ok |= (x_m - s.x_m) ** 2 + (y_m - s.y_m) ** 2 <= s.coverage_radius_m**2
    return ok


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the maximal True runs."""
    if mask.size == 0:
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def percentiles(values: Sequence[float] | ArrayLike) -> dict[str, float]:
    """p50, p90, p99 and max of solve times (empty dict without solves)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {}
    return {
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def arrival_index(t_s: Array, x_m: Array, y_m: Array, request: MissionRequest
                  ) -> tuple[bool, float, int]:
    """(reached, time of arrival or of the last sample, index of the segment's end sample)."""
    tx, ty = request.target.x_m, request.target.y_m
    r = request.planner.arrival_radius_m
    if t_s.size == 1:
        hit = bool(np.hypot(x_m[0] - tx, y_m[0] - ty) <= r)
        return hit, float(t_s[0]), 0
    d, u = _segment_distance(x_m[:-1], y_m[:-1], x_m[1:], y_m[1:], tx, ty)
    idx = np.flatnonzero(d <= r)
    if idx.size == 0:
        return False, float(t_s[-1]), int(t_s.size - 1)
    i = int(idx[0])
    # first point of the segment inside the arrival disc: solve |a + s(b-a) - T| = r for s
    ax, ay, bx, by = x_m[i], y_m[i], x_m[i + 1], y_m[i + 1]
    dx, dy, fx, fy = bx - ax, by - ay, ax - tx, ay - ty
    A, B, C = dx * dx + dy * dy, 2 * (fx * dx + fy * dy), fx * fx + fy * fy - r * r
    if C <= 0 or A == 0:
        s = 0.0
    else:
        disc = max(B * B - 4 * A * C, 0.0)
        s = float(np.clip((-B - np.sqrt(disc)) / (2 * A), 0.0, u[i]))
    return True, float(t_s[i] + s * (t_s[i + 1] - t_s[i])), i + 1


def mission_metrics(
    t_s: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
    phi_rad: ArrayLike,
    request: MissionRequest,
    *,
    solve_ms: Sequence[float] = (),
    fallbacks: int = 0,
) -> MissionMetrics:
    """Metrics of a trajectory sampled at any rate (see the module docstring for the rule)."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    phi = np.asarray(phi_rad, dtype=float)
    if not (t.ndim == x.ndim == y.ndim == phi.ndim == 1 and t.size == x.size == y.size == phi.size):
        raise ValueError("t_s, x_m, y_m, phi_rad must be 1-D arrays of one length")
    if t.size == 0:
        raise ValueError("t_s: empty trajectory")
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise ValueError("t_s: times must not decrease")
    reached, t_end, _i_end = arrival_index(t, x, y, request)
    # cut the trajectory at the arrival instant
    keep = t < t_end
    tc = np.append(t[keep], t_end)
    xc = np.append(x[keep], np.interp(t_end, t, x))
    yc = np.append(y[keep], np.interp(t_end, t, y))
    pc = np.append(phi[keep], np.interp(t_end, t, phi))
    tr, xr, yr, pr = resample(tc, xc, yc, pc)
    dt = np.diff(tr)
    xm, ym = 0.5 * (xr[:-1] + xr[1:]), 0.5 * (yr[:-1] + yr[1:])
    out = ~covered(xm, ym, request) if request.map.base_stations else np.ones(dt.size, dtype=bool)
    disconnection = float(np.sum(dt[out]))
    longest = max((float(np.sum(dt[a:b])) for a, b in _runs(out)), default=0.0)
    path = float(np.sum(np.hypot(np.diff(xr), np.diff(yr))))
    limit = np.radians(request.vehicle.bank_limit_deg - BANK_LIMIT_TOLERANCE_DEG)
    at_limit = 0.5 * (np.abs(pr[:-1]) + np.abs(pr[1:])) >= limit
    time_at_limit = float(np.sum(dt[at_limit]))
    b = request.map.bounds
    outside = (xm < b.x_min_m) | (xm > b.x_max_m) | (ym < b.y_min_m) | (ym > b.y_max_m)
    outside_area = float(np.sum(dt[outside]))

    r_uav = request.vehicle.safety_radius_m
    min_clear: float | None = None
    incursions = 0
    if request.map.no_fly_zones:
        if tr.size == 1:
            seg_clear = np.array([
                min(np.hypot(xr[0] - z.x_m, yr[0] - z.y_m) - z.radius_m - r_uav
                    for z in request.map.no_fly_zones)
            ])
        else:
            seg_clear = np.full(tr.size - 1, np.inf)
            for z in request.map.no_fly_zones:
                d, _ = _segment_distance(xr[:-1], yr[:-1], xr[1:], yr[1:], z.x_m, z.y_m)
                seg_clear = np.minimum(seg_clear, d - z.radius_m - r_uav)
        min_clear = float(seg_clear.min())
        incursions = len(_runs(seg_clear < 0.0))
    return MissionMetrics(
        reached=reached,
        flight_time_s=max(0.0, t_end - float(t[0])),
        disconnection_time_s=disconnection,
        longest_outage_s=longest,
        path_length_m=path,
        min_nfz_clearance_m=min_clear,
        nfz_incursions=incursions,
        time_at_bank_limit_s=time_at_limit,
        outside_area_s=outside_area,
        solves=len(solve_ms),
        solve_ms=percentiles(solve_ms),
        fallbacks=fallbacks,
    )


__all__ = ["SUBSTEP_S", "arrival_index", "covered", "mission_metrics", "percentiles", "resample"]
