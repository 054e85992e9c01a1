"""PNG of an export: dense trajectory, waypoint legs, acceptance circles, geofence, loiter."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Rectangle

from planners.mission_items import MissionExport
from schemas import MissionRequest
from services.plots import map_axes


def plot_export(request: MissionRequest, trajectory: Sequence[tuple[float, float]],
                export: MissionExport, path: str | Path,
                track: tuple[Sequence[float], Sequence[float]] | None = None,
                title: str | None = None) -> Path:
    """The map (paper Figure 1 style), the inflated zones as fence circles, the trajectory, the
    waypoint legs with their acceptance radii, the takeoff and climb circle, the loiter as
    commanded and as flown, and optionally a flown ``track`` (x, y)."""
    fig, ax = plt.subplots(figsize=(8, 8), dpi=120)
    map_axes(request.map, ax, start=request.start, target=request.target)
    b = request.map.bounds
    ax.add_patch(Rectangle((b.x_min_m, b.y_min_m), b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m,
                           fill=False, ls="--", color="0.3", lw=1.0, label="inclusion fence"))
    inflate = request.vehicle.safety_radius_m
    for k, z in enumerate(request.map.no_fly_zones):
        label = "exclusion fence (r + r_UAV)" if k == 0 else None
        ax.add_patch(Circle((z.x_m, z.y_m), z.radius_m + inflate, fill=False, color="#8b0000",
                            ls=":", lw=1.0, label=label))
    xs, ys = zip(*trajectory, strict=True)
    ax.plot(xs, ys, color="#1f77b4", lw=1.0, alpha=0.7, label=f"trajectory ({len(xs)} points)")
    wx = [w.x_m for w in export.waypoints]
    wy = [w.y_m for w in export.waypoints]
    simp = export.simplification
    ax.plot(wx, wy, "o-", color="#ff7f0e", lw=1.5, ms=4,
            label=f"{len(wx)} waypoints (deviation ≤ {simp.max_deviation_m:.2f} m)")
    for w in export.waypoints:
        ax.add_patch(Circle((w.x_m, w.y_m), w.acceptance_m, fill=False, color="#ff7f0e",
                            lw=0.5, alpha=0.6))
    if export.loiter is not None:
        lo = export.loiter
        ax.add_patch(Circle((lo.x_m, lo.y_m), lo.radius_m, fill=False, color="k", lw=0.8,
                            ls=":", label=f"loiter commanded, r = {lo.radius_m:g} m"))
        ax.add_patch(Circle((lo.x_m, lo.y_m), lo.flown_radius_m, fill=False, color="k", lw=1.0,
                            ls="-.", label=f"loiter flown ({export.nav.firmware}), "
                                           f"r = {lo.flown_radius_m:.1f} m"))
    if export.takeoff is not None:
        to = export.takeoff
        (lx, ly), (tx, ty) = to.climb.launch_xy, to.climb.takeoff_xy
        ax.plot([lx, tx], [ly, ty], color="#2ca02c", lw=2.0,
                label=f"takeoff to {to.altitude_m:g} m")
        ax.add_patch(Circle(to.climb.centre_xy, to.climb.flown_radius_m, fill=False,
                            color="#2ca02c", lw=1.0, ls="-.",
                            label=f"climb circle flown, r = {to.climb.flown_radius_m:.1f} m"))
        ax.plot(*to.climb.join_xy, "^", color="#2ca02c", ms=7, label="joins the plan")
    if track is not None:
        ax.plot(track[0], track[1], color="#9467bd", lw=1.0, label="flown track")
    ax.set_aspect("equal")
    ax.set_xlim(b.x_min_m - 20, b.x_max_m + 20)
    ax.set_ylim(b.y_min_m - 20, b.y_max_m + 20)
    ax.set_xlabel("x (East) [m]")
    ax.set_ylabel("y (North) [m]")
    ax.set_title(title or f"{export.mission_id}: export at {export.altitude_m:g} m above home")
    ax.legend(loc="lower right", fontsize=8)
    out = Path(path)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
