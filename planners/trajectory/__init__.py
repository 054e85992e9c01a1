"""Connectivity-aware trajectory planning with receding-horizon replanning (paper §3–5).

``MissionPlanner`` builds one request's NLP once (preset ``skytether`` or ``paper``);
``fly_offline`` flies it against the kinematic vehicle of simulator/lateral.py in-process.

The names below load their modules (and CasADi) on first use, so the light submodules
(``options``: the presets' settings and the guidance they steer by) import without CasADi.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planners.trajectory import horizon_nlp
    from planners.trajectory.offline import OfflineRun, fly_offline
    from planners.trajectory.planner import MissionPlanner, PlanOutcome

_HOME = {"MissionPlanner": "planner", "PlanOutcome": "planner", "OfflineRun": "offline",
         "fly_offline": "offline"}

__all__ = ["MissionPlanner", "OfflineRun", "PlanOutcome", "fly_offline", "horizon_nlp"]


def __getattr__(name: str) -> Any:
    if name == "horizon_nlp":
        return importlib.import_module("planners.trajectory.horizon_nlp")
    if name in _HOME:
        return getattr(importlib.import_module(f"planners.trajectory.{_HOME[name]}"), name)
    raise AttributeError(f"module 'planners.trajectory' has no attribute {name!r}")
