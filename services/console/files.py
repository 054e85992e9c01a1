"""Files in and out of the console: uploaded maps and missions, and exports of a flown mission.

Uploads are read with the bus codec (size, UTF-8, JSON, schema), so a bad file gets the
ErrorReply the bus gives for the same bytes. Exports reuse the exporter (planners.mission_items
and services.export): the flown path is simplified to waypoints exactly as `skytether export`
does for a plan.
"""

from __future__ import annotations

import json
import re
from typing import Any, Literal

from pydantic import RootModel, ValidationError

from planners.geo import map_from_geojson
from planners.mission_items import ExportError, ExportSettings, build_export
from planners.scenarios import DEFAULT_START, DEFAULT_TARGET, generate_map
from schemas import ErrorReply, MissionMap, MissionRequest, first_error
from services.bus.codec import BadMessage, decode
from services.export.qgc import plan_document
from services.export.source import Source
from services.export.wpl import wpl_text

ExportFormat = Literal["plan", "wpl"]
FLOWN_FROM_START_S = 1.0
"""A flown path is exported only when the console saw it from take-off (first sample within
this of mission time 0): a path joined mid-flight would start in the air, away from home."""


class _JsonObject(RootModel[dict[str, Any]]):
    """Any JSON object (the first pass over an upload)."""


def seed_map(seed: int) -> dict[str, Any]:
    """A built-in scenario map with the default start and target it keeps clear."""
    return {
        "kind": f"built-in map, seed {seed}",
        "map": generate_map(seed).model_dump(mode="json"),
        "request": None,
        "start": DEFAULT_START.model_dump(),
        "target": DEFAULT_TARGET.model_dump(),
    }


_FIELD_FIRST = re.compile(r"^([A-Za-z_][\w.]*): (.+)$", re.S)


def parse_upload(raw: bytes) -> dict[str, Any]:
    """A MissionRequest, a MissionMap or a GeoJSON map (``skytether map export``) as
    ``{kind, map, request, start, target}``; raises BadMessage with the structured error."""
    doc = decode(raw, _JsonObject).root
    if "map" in doc:
        req = decode(raw, MissionRequest)
        return {"kind": "mission request", "map": req.map.model_dump(mode="json"),
                "request": req.model_dump(mode="json"), "start": req.start.model_dump(),
                "target": req.target.model_dump()}
    if doc.get("type") == "FeatureCollection":
        try:
            mission_map = map_from_geojson(doc)
        except ValidationError as exc:
            field, reason = first_error(exc)
            raise BadMessage(ErrorReply(code="invalid_request", field=field, message=reason)
                             ) from None
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            text = str(exc)
            m = _FIELD_FIRST.match(text)
            raise BadMessage(ErrorReply(code="invalid_request", field=m.group(1) if m else None,
                                        message=m.group(2) if m else text)) from None
        kind = "GeoJSON map"
    else:
        mission_map = decode(raw, MissionMap)
        kind = "mission map"
    return {"kind": kind, "map": mission_map.model_dump(mode="json"), "request": None,
            "start": None, "target": None}


def export_flown(request: MissionRequest, t_s: list[float], xy: list[tuple[float, float]],
                 fmt: ExportFormat, firmware: Literal["px4", "ardupilot"] = "px4"
                 ) -> tuple[str, list[str]]:
    """The flown path as a QGroundControl ``.plan`` or QGC WPL 110 text, and the export's
    warnings. Raises ExportError when there is nothing sound to export."""
    if len(xy) < 2:
        raise ExportError("trajectory", "the console has no flown path of this mission")
    if t_s[0] > FLOWN_FROM_START_S:
        raise ExportError("trajectory", f"the console saw this flight from t = {t_s[0]:.1f} s "
                          "only; export it from its MCAP log or mission record")
    source = Source(request, xy, "flown path")
    export = build_export(source.request, source.trajectory, ExportSettings())
    if fmt == "plan":
        return json.dumps(plan_document(export, firmware), indent=2) + "\n", list(export.warnings)
    return wpl_text(export), list(export.warnings)
