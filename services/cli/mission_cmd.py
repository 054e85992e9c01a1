"""``skytether mission validate|default``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from planners.ahp import resolve_weights
from planners.scenarios import DEFAULT_SEED, default_mission
from schemas import MissionRequest
from services.cli.common import handles_errors, load_model


@handles_errors
def _validate(args: argparse.Namespace) -> int:
    req = load_model(args.file, MissionRequest)
    w = resolve_weights(req)
    summary: dict[str, Any] = {
        "valid": True,
        "mission_id": req.mission_id,
        "stations": len(req.map.base_stations),
        "no_fly_zones": len(req.map.no_fly_zones),
        "w_target": w.w_target,
        "w_connectivity": w.w_connectivity,
        "warnings": req.warnings(),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        extra = "; " + "; ".join(summary["warnings"]) if summary["warnings"] else ""
        print(
            f"ok: mission {req.mission_id!r}, {summary['stations']} stations, "
            f"{summary['no_fly_zones']} no-fly zones, W_o1={w.w_target:g} W_o2={w.w_connectivity:g}"
            f"{extra}"
        )
    return 0


@handles_errors
def _default(args: argparse.Namespace) -> int:
    text = default_mission(args.seed).model_dump_json(indent=2)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("mission", help="validate a mission request or print the default one")
    msub = p.add_subparsers(dest="mission_command", metavar="ACTION", required=True)
    v = msub.add_parser("validate", help="exit 0 for a valid request, 1 with the bad field")
    v.add_argument("file", help="MissionRequest JSON file")
    v.add_argument("--json", action="store_true", help="print the summary as JSON")
    v.set_defaults(func=_validate)
    d = msub.add_parser("default", help="the built-in default mission")
    d.add_argument("--out", help="write to this file instead of printing")
    d.add_argument("--seed", type=int, default=DEFAULT_SEED, help="map seed")
    d.set_defaults(func=_default)
