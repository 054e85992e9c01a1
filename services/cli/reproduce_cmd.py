"""``skytether reproduce figure4|tables``: the paper's figures and tables, ours beside theirs."""

from __future__ import annotations

import argparse
import importlib
from typing import Any


def _dispatch(module: str, func: str) -> Any:
    def run(args: argparse.Namespace) -> int:
        return int(getattr(importlib.import_module(module), func)(args) or 0)

    return run


def register(sub: Any) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's Figure 4 or Tables 3-4")
    rsub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    f4 = rsub.add_parser("figure4", help="LQR vs MPC step responses (paper Figure 4)")
    f4.add_argument("--out", default="out/figure4", help="output folder (default out/figure4)")
    f4.add_argument("--json", action="store_true", help="print the figures as JSON")
    f4.set_defaults(func=_dispatch("services.cli.longitudinal_cmd", "reproduce_figure4"))
    tb = rsub.add_parser("tables", help="the trajectory Steps 1-3 (paper Tables 3-4, Figures 2-3)")
    tb.add_argument("--out", default="out/tables", help="output folder (default out/tables)")
    tb.add_argument("--maps", type=int, default=20, help="seeded maps besides the default map")
    tb.add_argument("--presets", default="skytether,paper",
                    help="comma-separated presets (default skytether,paper; paper is slow, "
                         "~1 min a case, on the default map and one seeded map)")
    tb.add_argument("--json", action="store_true", help="print the figures as JSON")
    tb.set_defaults(func=_dispatch("services.cli.plan_cmd", "reproduce_tables"))
