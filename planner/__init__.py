"""Corridor-constrained sampling planner, obstacle memory and path tracker (no mujoco).

Public API (lazy: importing the package imports neither OMPL nor scipy):
``CurvilinearFrame``, ``ObstacleMemory``, ``CorridorPlanner``, ``PlanResult``, ``PathTracker``,
``Footprint``, ``make_planner``, ``make_tracker``, ``make_obstacle_memory``, ``PlannerConfig``.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CurvilinearFrame": "planner.curvilinear",
    "ObstacleMemory": "planner.obstacles",
    "CorridorPlanner": "planner.corridor_planner",
    "PlanResult": "planner.corridor_planner",
    "PathTracker": "planner.tracker",
    "Footprint": "planner.collision",
    "make_planner": "planner.factory",
    "make_tracker": "planner.factory",
    "make_obstacle_memory": "planner.factory",
    "PlannerConfig": "planner.config",
    "PlannerInputError": "planner.errors",
    "OutsideCorridorError": "planner.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import public names on first use."""
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")
