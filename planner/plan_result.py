"""The outcome of one corridor-planner replan (:class:`PlanResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Status = Literal["free", "avoid", "blocked"]


@dataclass
class PlanResult:
    """Outcome of one replan.

    Attributes:
        status: ``"free"`` (teach path, or the rejoin onto it), ``"avoid"`` (detour) or
            ``"blocked"`` (no passage inside the corridor: stop).
        path_xy: ``(L, 2)`` float64, map frame [m]: the path to track, starting at the robot.
            free/avoid: window path spliced into the rest of the teach path; blocked: a
            straight path that ends at the stop point.
        stop_p: arc length [m] on the teach path to stop at when blocked, else None.
        solve_ms: wall time of this replan [ms].
        cost: lateral cost ``integral (1 + alpha q^2) ds`` [m] of the window part of the path.
        path_pq: ``(W, 2)`` (p, q) [m] of the window part.
        reused: the previous avoidance path was kept.
        planner_called: OMPL ran for this result.
        fallback: OMPL found no path within its iterations although the grid has a passage;
            the path is the grid's Dijkstra path, shortcut.
        sides: side (+1 left, -1 right) the window path passes each obstacle cluster it spans,
            keyed by the cluster's ``(p, q)`` [m] (rounded to 0.1 m).
        kept_side: the committed sides were kept against a cheaper plan on another side.
        field_seeded: the detour is the field pass's path (shortcut, smoothed), OMPL not run.
    """

    status: Status
    path_xy: np.ndarray
    stop_p: float | None
    solve_ms: float
    cost: float
    path_pq: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    reused: bool = False
    planner_called: bool = False
    fallback: bool = False
    sides: dict[tuple[float, float], int] = field(default_factory=dict)
    kept_side: bool = False
    field_seeded: bool = False
