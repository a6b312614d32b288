"""Memory budgets, analytic (nothing is built): heightfield, scatter, route, sensors."""

from __future__ import annotations

import math
from collections.abc import Iterator

from sim.config import Scenario
from sim.config.checks.registry import (
    Context,
    Problem,
    _limit,
    budget_check,
)


@budget_check
def _heightfield(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    t = sc.world.terrain
    if t.kind == "rolling":
        ex, ey = sc.world.extent_m
        cells = (math.ceil(ex / t.resolution_m) + 1) * (math.ceil(ey / t.resolution_m) + 1)
        if cells > _limit("heightfield_cells"):
            yield ("world.terrain.resolution_m",
                   f"a {ex:g} x {ey:g} m rolling world at {t.resolution_m:g} m needs "
                   f"{cells:,} heightfield cells; the budget is "
                   f"{_limit('heightfield_cells'):,} (raise resolution_m or shrink "
                   f"world.extent_m)")


def _scatter_counts(sc: Scenario) -> dict[str, float]:
    w = sc.world
    area = w.extent_m[0] * w.extent_m[1]
    return {"world.forest.density_per_100m2": w.forest.density_per_100m2 * area / 100.0,
            "world.rocks.count": float(w.rocks.count), "world.poles.count": float(w.poles.count)}


@budget_check
def _scatter(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    counts = _scatter_counts(sc)
    total = sum(counts.values())
    field = max(counts, key=lambda k: counts[k])
    if total > _limit("scatter_objects"):
        yield field, (f"would scatter about {total:,.0f} objects over the world; the budget is "
                      f"{_limit('scatter_objects'):,}")
        return
    samples = ctx.polyline_m / sc.route.spacing_m
    others = len(sc.world.objects) + len(sc.changes)
    pairs = total * (samples + others)
    # the route's distances are computed in chunks (time only); the objects' table at once
    over = ("scatter_pairs" if total * samples > _limit("scatter_pairs") else
            "scatter_object_pairs" if total * others > _limit("scatter_object_pairs") else None)
    if samples <= _limit("route_samples") and over is not None:
        yield field, (f"{total:,.0f} scattered objects x ({samples:,.0f} route samples + "
                      f"{others} objects and changes) is {pairs:,.0f} keep-out distances; the "
                      f"budget is {_limit(over):,} (fewer objects or a larger "
                      f"route.spacing_m)")


@budget_check
def _route_samples(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    n = ctx.polyline_m / sc.route.spacing_m
    if n > _limit("route_samples"):
        yield "route.spacing_m", (f"a {ctx.polyline_m:,.0f} m route at {sc.route.spacing_m:g} m "
                                  f"needs {n:,.0f} samples; the budget is "
                                  f"{_limit('route_samples'):,}")


@budget_check
def _sensors(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    rays = sc.lidar.beams * sc.lidar.columns
    if rays > _limit("lidar_rays"):
        yield "lidar.columns", (f"{sc.lidar.beams} beams x {sc.lidar.columns} columns is "
                                f"{rays:,} rays per scan; the budget is {_limit('lidar_rays'):,}")
    cam = sc.perception.camera
    if cam.width * cam.height > _limit("camera_pixels"):
        yield "perception.camera.width", (f"{cam.width} x {cam.height} is "
                                          f"{cam.width * cam.height:,} pixels; the budget is "
                                          f"{_limit('camera_pixels'):,}")
    keyframes = ctx.polyline_m / sc.teach.keyframe_spacing_m
    if keyframes > _limit("teach_keyframes"):
        yield "teach.keyframe_spacing_m", (f"{keyframes:,.0f} keyframes over the "
                                           f"{ctx.polyline_m:,.0f} m route; the budget is "
                                           f"{_limit('teach_keyframes'):,}")
    elif keyframes * rays > _limit("teach_points"):
        yield "teach.keyframe_spacing_m", (f"{keyframes:,.0f} keyframes x {rays:,} rays is "
                                           f"{keyframes * rays:,.0f} teach points; the budget "
                                           f"is {_limit('teach_points'):,}")
    p = sc.planner
    length = max(p.window_m, p.lookahead_m)  # the grid covers the field pass's look-ahead
    cells = (length / p.grid_resolution_m) * (2 * p.q_max_m / p.grid_resolution_m)
    if cells > _limit("planner_cells"):
        yield "planner.grid_resolution_m", (f"the {length:g} x {2 * p.q_max_m:g} m planning "
                                            f"window at {p.grid_resolution_m:g} m is "
                                            f"{cells:,.0f} nodes; the budget is "
                                            f"{_limit('planner_cells'):,}")
