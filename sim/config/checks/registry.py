"""The checks' registry and shared context: budgets, margins, :class:`Context`.

A check is a function ``(scenario, context) -> iterator of (field path, reason)``, registered
with :func:`budget_check` or :func:`semantic_check` (see :mod:`sim.config.checks`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from sim.config.changes import ChangeConfig
from sim.config.checks.shapes import _Solid, _solids
from sim.config.scenario import Scenario
from sim.config.world import PlacedObject
from sim.geometry.route import Route

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

Problem = tuple[str, str]


Check = Callable[[Scenario, "Context"], Iterator[Problem]]


#: Budgets on allocation-heavy settings: name -> (limit, what it counts). Printed by
#: ``lasersam check --explain``.
BUDGETS: dict[str, tuple[int, str]] = {
    "heightfield_cells": (3_000_000, "rolling terrain cells, (x / resolution_m + 1) * "
                                     "(y / resolution_m + 1) over world.extent_m"),
    "scatter_objects": (20_000, "trees (density_per_100m2 * area / 100) + rocks.count + "
                                "poles.count"),
    "route_samples": (50_000, "route samples, waypoint polyline length / route.spacing_m"),
    "scatter_pairs": (800_000_000, "scatter objects * route samples, the keep-out distances "
                                   "to the route (computed in chunks)"),
    "scatter_object_pairs": (8_000_000, "scatter objects * (explicit objects + changes), the "
                                        "keep-out distance table to the objects"),
    "lidar_rays": (524_288, "LiDAR rays per scan, lidar.beams * lidar.columns"),
    "camera_pixels": (1_048_576, "virtual camera pixels, perception.camera width * height"),
    "teach_keyframes": (12_000, "teach keyframes, route length / teach.keyframe_spacing_m"),
    "teach_points": (1_500_000_000, "teach scan points taken, keyframes * LiDAR rays (each "
                                  "keyframe voxel-filtered and compressed at once)"),
    "planner_cells": (4_000_000, "planner grid nodes, (max(window_m, lookahead_m) / "
                                 "grid_resolution_m) * "
                                 "(2 q_max_m / grid_resolution_m)"),
}


#: Static geometry must keep this far beyond the vehicle's half-width from the route [m].
ROUTE_MARGIN_M = 0.3


#: The |q| beyond which the vehicle counts as evading [m] (sim.loop.metrics.EpisodeMetrics).
EVASION_Q_M = 0.5


BUDGET_CHECKS: list[Check] = []


SEMANTIC_CHECKS: list[Check] = []


def budget_check(fn: Check) -> Check:
    """Register an analytic budget check (runs before anything is built)."""
    BUDGET_CHECKS.append(fn)
    return fn


def semantic_check(fn: Check) -> Check:
    """Register a semantic check (runs after every budget check passed)."""
    SEMANTIC_CHECKS.append(fn)
    return fn


def _limit(name: str) -> int:
    return BUDGETS[name][0]


@dataclass
class Context:
    """What several checks need, computed once: extent, polyline length, smoothed route."""

    sc: Scenario

    @property
    def half(self) -> np.ndarray:
        """Half the world extent (x, y) [m]."""
        return np.asarray(self.sc.world.extent_m, dtype=np.float64) / 2

    @cached_property
    def polyline_m(self) -> float:
        """Length of the route's waypoint polyline [m] (an upper bound of the smoothed one)."""
        wp = self.sc.route.waypoints
        return float(sum(math.dist(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True)))

    @cached_property
    def route(self) -> Route:
        """The smoothed, resampled route the world builder uses."""
        return Route.from_config(self.sc.route)

    @cached_property
    def solids(self) -> list[_Solid]:
        """Building and wall footprints."""
        return _solids(self.sc)

    @cached_property
    def _segment_index(self) -> tuple[cKDTree, float]:
        from scipy.spatial import cKDTree

        xy = self.route.xy
        half_len = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).max()) / 2
        return cKDTree((xy[:-1] + xy[1:]) / 2), half_len

    def route_segments_near(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the route segments that may lie within ``radius`` [m] of ``xy`` (2,).

        A superset (by segment midpoint), so exact tests run on a few segments, not all.
        """
        tree, half_len = self._segment_index
        return np.asarray(tree.query_ball_point(xy, radius + half_len), dtype=np.int64)

    def inside(self, xy: np.ndarray) -> bool:
        """Whether world ``xy`` (2,) lies inside the world extent."""
        return bool(np.all(np.abs(xy) <= self.half + 1e-9))


def _placed(ctx: Context, item: ChangeConfig | PlacedObject, where: str
            ) -> tuple[str, np.ndarray | None, Problem | None]:
    """(field of the placement, world xy or None, problem or None)."""
    if item.position is not None:
        return f"{where}.position", np.asarray(item.position, dtype=np.float64), None
    along = item.start_along if isinstance(item, ChangeConfig) else item.along
    assert along is not None
    s, q = along
    field = f"{where}.along" if along is item.along else f"{where}.route_waypoints[0]"
    if not 0.0 <= s <= ctx.route.length + 1e-9:
        return field, None, (field, f"s = {s:g} m is outside the route [0, "
                                    f"{ctx.route.length:.1f}] m")
    return field, np.asarray(ctx.route.point_at(s, q), dtype=np.float64), None
