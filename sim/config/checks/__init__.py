"""Whole-scenario checks run after the fields validate: memory budgets, then semantics.

A check is a function ``(scenario, context) -> iterator of (field path, reason)``, registered
with :func:`budget_check` or :func:`semantic_check`. Budget checks are analytic (no arrays are
built) and run first, so a file asking for a terabyte heightfield is refused before the route
is even resampled; semantic checks may use the smoothed route (:attr:`Context.route`).
New settings add their checks in a module of this package (budgets, placements,
pedestrians, robot, criteria; shared geometry in shapes), with the field path as written in TOML.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from sim.config import Scenario
from sim.config.checks.shapes import _solids

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from sim.config.checks.shapes import _Solid
    from sim.world.route import Route

Problem = tuple[str, str]


Check = Callable[[Scenario, "Context"], Iterator[Problem]]


#: Budgets on allocation-heavy settings: name -> (limit, what it counts). Printed by
#: ``lasersam check --explain``.
BUDGETS: dict[str, tuple[int, str]] = {
    "heightfield_cells": (1_000_000, "rolling terrain cells, (x / resolution_m + 1) * "
                                     "(y / resolution_m + 1) over world.extent_m"),
    "scatter_objects": (20_000, "trees (density_per_100m2 * area / 100) + rocks.count + "
                                "poles.count"),
    "route_samples": (20_000, "route samples, waypoint polyline length / route.spacing_m"),
    "scatter_pairs": (5_000_000, "scatter objects * (route samples + explicit objects + "
                                 "changes), the keep-out distance tables"),
    "lidar_rays": (524_288, "LiDAR rays per scan, lidar.beams * lidar.columns"),
    "camera_pixels": (1_048_576, "virtual camera pixels, perception.camera width * height"),
    "teach_keyframes": (5_000, "teach keyframes, route length / teach.keyframe_spacing_m"),
    "teach_points": (100_000_000, "teach scan points kept, keyframes * LiDAR rays"),
    "planner_cells": (4_000_000, "planner grid nodes, (window_m / grid_resolution_m) * "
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
        from sim.world.route import Route  # lazily: sim.world.route imports sim.config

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


def problems(sc: Scenario) -> Iterator[Problem]:
    """Every budget problem; then, if there is none, every semantic problem, in order."""
    ctx = Context(sc)
    found = False
    for check in BUDGET_CHECKS:
        for p in check(sc, ctx):
            found = True
            yield p
    if found:
        return
    for check in SEMANTIC_CHECKS:
        yield from check(sc, ctx)


def first_problem(sc: Scenario) -> Problem | None:
    """The first problem of :func:`problems`, or None when the scenario is sound."""
    return next(problems(sc), None)


# The checks register themselves on import (below the registry they use). The first problem
# found is the one a file is told, so the semantic checks run in this fixed order.
from sim.config.checks import budgets, criteria, pedestrians, placements, robot  # noqa: E402, F401

_SEMANTIC_ORDER = ("_world_bounds", "_placements", "_route_corridor", "_pedestrians", "_vehicle",
                   "_rates", "_criteria", "_removals", "_sizes", "_triggers", "_criteria_v2",
                   "_derived_speed", "_jitter")
SEMANTIC_CHECKS.sort(key=lambda fn: _SEMANTIC_ORDER.index(fn.__name__))
