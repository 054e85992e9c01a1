"""Connectivity-aware trajectory planning with receding-horizon replanning (paper §3–5).

``MissionPlanner`` builds one request's NLP once (preset ``skytether`` or ``paper``);
``fly_offline`` flies it against the kinematic vehicle of simulator/lateral.py in-process.
"""

from planners.trajectory import horizon_nlp
from planners.trajectory.offline import OfflineRun, fly_offline
from planners.trajectory.planner import MissionPlanner, PlanOutcome

__all__ = ["MissionPlanner", "OfflineRun", "PlanOutcome", "fly_offline", "horizon_nlp"]
