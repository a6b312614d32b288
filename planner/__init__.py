"""Corridor-constrained sampling planner, obstacle memory and path tracker (no mujoco).

All positions are map-frame ``(x, y)`` [m] float64 arrays; (p, q) are the teach path's
curvilinear coordinates (arc length [m], lateral offset [m], left positive).

Public API (lazy: importing the package imports neither OMPL nor scipy):

* ``CurvilinearFrame(path_xy (N, 2))``: ``.length``, ``.to_pq(xy, p_hint=None)``,
  ``.to_xy(pq)``, ``.heading_at(p)``, ``.curvature_at(p)``.
* ``ObstacleMemory(...)``: ``.add(points_xy (M, 2), t, robot_xy)``, ``.points(t, robot_xy)``.
* ``CorridorPlanner(frame, ...)``: ``.plan((x, y, yaw), obstacles_xy (K, 2), t) -> PlanResult``
  (``status`` in free/avoid/blocked, ``path_xy``, ``stop_p``, ``solve_ms``, ``cost``, ``sides``);
  detours keep their side of each obstacle cluster between replans (``planner.homotopy``).
* ``PathTracker(path_xy, target_speed, max_speed, max_omega, ...)``: ``.set_path``,
  ``.command(x, y, yaw, v_measured, t=None) -> (v, omega)``, ``.progress_s``, ``.at_goal``.
* ``SafetyMonitor(...)``: ``.check(pose, v, omega, v_measured, obstacles_xy, yaw_rate_ratio)
  -> SafetyDecision`` (``v``, ``omega``, ``action`` in ok/slow/stop, ``replan``).
* ``make_planner(config, teach_path_xy)``, ``make_tracker(config, path_xy, control_dt=None)``,
  ``make_obstacle_memory(config)``, ``make_safety_monitor(config)``; ``PlannerConfig`` is the
  ``[planner]`` section.
* ``planner.unicycle``: the kinematic test harness; ``planner.bench``: ``lasersam bench planner``.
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
    "SafetyMonitor": "planner.safety",
    "SafetyDecision": "planner.safety",
    "make_safety_monitor": "planner.factory",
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
