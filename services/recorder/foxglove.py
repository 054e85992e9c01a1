"""Foxglove well-known schemas (JSON Schema encoding) and the messages built from ours.

Only the fields Skytether fills are described; the names, types and required fields follow the
Foxglove schemas (https://docs.foxglove.dev/docs/visualization/message-schemas), so the Map and
Log panels read them.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pymap3d
from pydantic_core import to_json

from planners.geo import map_to_geojson
from schemas import GeodeticOrigin, MissionMap

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}

LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number"},
        "longitude": {"type": "number"},
        "altitude": {"type": "number"},
        "position_covariance": {
            "type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
        },
        "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
        "heading": {"type": "number"},
    },
    "required": ["timestamp", "frame_id", "latitude", "longitude", "altitude",
                 "position_covariance", "position_covariance_type"],
}

GEOJSON_SCHEMA: dict[str, Any] = {
    "title": "foxglove.GeoJSON",
    "description": "GeoJSON data for annotating maps",
    "type": "object",
    "properties": {"geojson": {"type": "string"}},
    "required": ["geojson"],
}

LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "enum": sorted(LOG_LEVELS.values())},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

WELL_KNOWN: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (LOCATION_FIX_SCHEMA, GEOJSON_SCHEMA, LOG_SCHEMA)
}

CIRCLE_VERTICES = 32
DISPLAY_DECIMALS = 7
"""Degrees in display GeoJSON are rounded to 1e-7 (about 1 cm): the map message of every
mission file shrinks by a third; positions (LocationFix) keep full precision."""


def stamp(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(max(int(t_ns), 0), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def enu_to_wgs84_many(
    x_m: np.ndarray, y_m: np.ndarray, up_m: np.ndarray, origin: GeodeticOrigin
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`planners.geo.enu_to_wgs84`: the same pymap3d call on arrays.

    One scalar call costs ~135 µs here; one array call converts thousands of points in about the
    same time, which is what lets the recorder keep up with 1,000 aircraft.
    """
    lat, lon, alt = pymap3d.enu2geodetic(
        x_m, y_m, up_m, origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)


def location_fix(
    t_ns: int, vehicle_id: str, lat: float, lon: float, alt: float, heading_deg: float | None
) -> bytes:
    """A ``foxglove.LocationFix``; ``heading`` converted from ψ (CCW from East, deg) to
    Foxglove's yaw (clockwise from North, rad). Formatted directly (one per 4 telemetry
    messages at 1,000 aircraft: ``json.dumps`` was a tenth of the recorder's time); finite
    floats' ``repr`` is valid JSON, and the tests validate every message against the schema."""
    sec, nsec = divmod(max(int(t_ns), 0), 1_000_000_000)
    head = (f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"frame_id":{json.dumps(vehicle_id)},'
            f'"latitude":{lat!r},"longitude":{lon!r},"altitude":{alt!r},'
            f'"position_covariance":[0,0,0,0,0,0,0,0,0],"position_covariance_type":0')
    if heading_deg is not None:
        head += f',"heading":{math.radians((90.0 - heading_deg) % 360.0)!r}'
    return (head + "}").encode()


def log(t_ns: int, level: str, message: str, name: str) -> bytes:
    """A ``foxglove.Log`` line."""
    return json.dumps(
        {"timestamp": stamp(t_ns), "level": LOG_LEVELS[level], "message": message,
         "name": name, "file": "", "line": 0},
        separators=(",", ":"),
    ).encode()


def geojson_message(doc: dict[str, Any]) -> bytes:
    """A ``foxglove.GeoJSON`` wrapping one FeatureCollection (pydantic-core's JSON encoder:
    a plan's path costs a sixth of ``json.dumps``)."""
    return to_json({"geojson": to_json(doc).decode()})


def _ring(coords: np.ndarray, lat: np.ndarray, lon: np.ndarray) -> list[list[float]]:
    d = DISPLAY_DECIMALS
    return [[round(float(lo), d), round(float(la), d)]
            for la, lo in zip(lat[coords], lon[coords], strict=True)]


def map_display(mission_map: MissionMap) -> dict[str, Any]:
    """The map for the Map panel: :func:`planners.geo.map_to_geojson` (stations and zones as
    points) plus each disc as a polygon and the bounds as a ring, styled by kind.

    Every vertex goes through one vectorised ENU → WGS84 conversion.
    """
    doc = map_to_geojson(mission_map)
    origin = mission_map.origin
    assert origin is not None  # map_to_geojson raised otherwise
    discs = [(s.x_m, s.y_m, s.coverage_radius_m, "coverage", s.id, "#2ca02c")
             for s in mission_map.base_stations]
    discs += [(z.x_m, z.y_m, z.radius_m, "no_fly_zone_disc", z.id, "#d62728")
              for z in mission_map.no_fly_zones]
    a = np.linspace(0.0, 2.0 * math.pi, CIRCLE_VERTICES + 1)
    b = mission_map.bounds
    xs = [np.array([b.x_min_m, b.x_max_m, b.x_max_m, b.x_min_m, b.x_min_m])]
    ys = [np.array([b.y_min_m, b.y_min_m, b.y_max_m, b.y_max_m, b.y_min_m])]
    for x, y, r, *_ in discs:
        xs.append(x + r * np.cos(a))
        ys.append(y + r * np.sin(a))
    X, Y = np.concatenate(xs), np.concatenate(ys)
    lat, lon, _ = enu_to_wgs84_many(X, Y, np.zeros_like(X), origin)
    doc["features"].append({
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": _ring(np.arange(5), lat, lon)},
        "properties": {"kind": "bounds", "style": {"color": "#555555"}},
    })
    n = CIRCLE_VERTICES + 1
    for i, (_, _, _, kind, fid, color) in enumerate(discs):
        idx = np.arange(5 + i * n, 5 + (i + 1) * n)
        doc["features"].append({
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [_ring(idx, lat, lon)]},
            "properties": {"kind": kind, "id": fid, "style": {"color": color}},
        })
    return doc


def path_geojson(
    points: list[tuple[float, float]], origin: GeodeticOrigin, properties: dict[str, Any]
) -> dict[str, Any]:
    """A plan's horizon (or waypoints) as a LineString FeatureCollection in WGS84."""
    xs = np.array([p[0] for p in points], float)
    ys = np.array([p[1] for p in points], float)
    lat, lon, _ = enu_to_wgs84_many(xs, ys, np.zeros_like(xs), origin)
    return wgs84_path_geojson(lat, lon, properties)


def wgs84_path_geojson(lat: np.ndarray, lon: np.ndarray, properties: dict[str, Any]
                       ) -> dict[str, Any]:
    """:func:`path_geojson` of points already in WGS84 (degrees rounded in one array call)."""
    coords = np.round(np.column_stack((lon, lat)), DISPLAY_DECIMALS).tolist()
    geometry: dict[str, Any] = (
        {"type": "LineString", "coordinates": coords} if len(coords) >= 2
        else {"type": "Point", "coordinates": coords[0]}
    )
    return {"type": "FeatureCollection",
            "features": [{"type": "Feature", "geometry": geometry, "properties": properties}]}
