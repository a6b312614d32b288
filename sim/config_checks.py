"""Whole-scenario checks run after the fields validate: memory budgets, then semantics.

A check is a function ``(scenario, context) -> iterator of (field path, reason)``, registered
with :func:`budget_check` or :func:`semantic_check`. Budget checks are analytic (no arrays are
built) and run first, so a file asking for a terabyte heightfield is refused before the route
is even resampled; semantic checks may use the smoothed route (:attr:`Context.route`).
New settings add their checks here, with the field path as written in TOML.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from sim.config import SIZE_MAX_M, SIZE_MIN_M, ChangeConfig, PlacedObject, Scenario
from sim.world import constants as C

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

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


# --------------------------------------------------------------------------- geometry
def _box_distance(p: np.ndarray, center: np.ndarray, half: np.ndarray, yaw: float) -> np.ndarray:
    """Distance [m] from points ``p`` (n,2) to a yawed rectangle (0 inside): (n,)."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.atleast_2d(p) - center
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
    out = np.maximum(np.abs(local) - half, 0.0)
    return np.hypot(out[:, 0], out[:, 1])


def _segments_box_distance(a: np.ndarray, b: np.ndarray, center: np.ndarray, half: np.ndarray,
                           yaw: float) -> float:
    """Smallest distance [m] from segments ``a[i]-b[i]`` (n,2) to a yawed rectangle."""
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, s], [-s, c]])
    la, lb = (np.atleast_2d(a) - center) @ rot.T, (np.atleast_2d(b) - center) @ rot.T
    d = lb - la
    t0, t1 = np.zeros(len(la)), np.ones(len(la))
    for k in (0, 1):  # slab clipping: does the segment enter the box?
        flat = np.abs(d[:, k]) < 1e-12
        dk = np.where(flat, 1.0, d[:, k])
        ta, tb = (-half[k] - la[:, k]) / dk, (half[k] - la[:, k]) / dk
        lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
        inside = np.abs(la[:, k]) <= half[k]
        lo = np.where(flat, np.where(inside, -np.inf, np.inf), lo)
        hi = np.where(flat, np.where(inside, np.inf, -np.inf), hi)
        t0, t1 = np.maximum(t0, lo), np.minimum(t1, hi)
    if np.any(t0 <= t1):
        return 0.0
    ends = np.maximum(np.abs(np.vstack([la, lb])) - half, 0.0)
    best = float(np.hypot(ends[:, 0], ends[:, 1]).min())
    seg2 = np.maximum((d**2).sum(1), 1e-18)
    for corner in np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * half:
        t = np.clip(((corner - la) * d).sum(1) / seg2, 0.0, 1.0)
        best = min(best, float(np.linalg.norm(la + t[:, None] * d - corner, axis=1).min()))
    return best


def _point_segments_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance [m] from point ``p`` (2,) to segments ``a[i]-b[i]`` (n,2)."""
    d = b - a
    t = np.clip(((p - a) * d).sum(1) / np.maximum((d**2).sum(1), 1e-18), 0.0, 1.0)
    return float(np.linalg.norm(a + t[:, None] * d - p, axis=1).min())


@dataclass(frozen=True)
class _Solid:
    """A building or wall footprint: a yawed rectangle in world xy."""

    where: str
    kind: str
    center: np.ndarray
    half: np.ndarray
    yaw: float


def _solids(sc: Scenario) -> list[_Solid]:
    out = []
    for i, bl in enumerate(sc.world.buildings):
        out.append(_Solid(f"world.buildings[{i}]", "building", np.asarray(bl.center),
                          np.asarray(bl.size_m[:2]) / 2, math.radians(bl.yaw_deg)))
    for i, w in enumerate(sc.world.walls):
        a, e = np.asarray(w.start), np.asarray(w.end)
        out.append(_Solid(f"world.walls[{i}]", "wall", (a + e) / 2,
                          np.array([np.linalg.norm(e - a) / 2, w.thickness_m / 2]),
                          math.atan2(e[1] - a[1], e[0] - a[0])))
    return out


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


def _radius(kind: str, scale: float | tuple[float, float, float],
            size_m: tuple[float, float, float] | None = None) -> float:
    """Footprint radius [m]: the type's radius times its largest horizontal scale."""
    if size_m is not None:
        return max(size_m[0], size_m[1]) / 2
    s = scale if isinstance(scale, (int, float)) else max(scale[0], scale[1])
    return C.OBJECT_RADIUS_M.get(kind, 0.5) * s


def _item_radius(item: ChangeConfig | PlacedObject) -> float:
    """Footprint radius [m] of an object or change as the world builder will shape it."""
    if item.roll_deg == 0 and item.pitch_deg == 0:
        return _radius(item.type, item.scale, item.size_m)
    from sim.world.mjcf import WorldBuildError  # lazily: sim.world imports sim.config
    from sim.world.objects import object_shape

    try:  # a tilted object's footprint is its tilted bounding box
        return object_shape(item.type, item.scale, item.size_m, item.roll_deg,
                            item.pitch_deg).radius_m
    except WorldBuildError:  # reported by _sizes
        return _radius(item.type, item.scale, item.size_m)


# --------------------------------------------------------------------------- budgets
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
    if samples <= _limit("route_samples") and pairs > _limit("scatter_pairs"):
        yield field, (f"{total:,.0f} scattered objects x ({samples:,.0f} route samples + "
                      f"{others} objects and changes) is {pairs:,.0f} keep-out distances; the "
                      f"budget is {_limit('scatter_pairs'):,} (fewer objects or a larger "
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
    cells = (p.window_m / p.grid_resolution_m) * (2 * p.q_max_m / p.grid_resolution_m)
    if cells > _limit("planner_cells"):
        yield "planner.grid_resolution_m", (f"the {p.window_m:g} x {2 * p.q_max_m:g} m planning "
                                            f"window at {p.grid_resolution_m:g} m is "
                                            f"{cells:,.0f} nodes; the budget is "
                                            f"{_limit('planner_cells'):,}")


# --------------------------------------------------------------------------- semantics
@semantic_check
def _world_bounds(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """Route waypoints, building centres and wall ends lie inside world.extent_m."""
    ext = list(sc.world.extent_m)
    for i, xy in enumerate(sc.route.waypoints):
        if not ctx.inside(np.asarray(xy)):
            yield f"route.waypoints[{i}]", f"{list(xy)} is outside the world extent {ext}"
    for i, bl in enumerate(sc.world.buildings):
        if not ctx.inside(np.asarray(bl.center)):
            yield f"world.buildings[{i}].center", f"{list(bl.center)} is outside the world {ext}"
    for i, w in enumerate(sc.world.walls):
        for end in ("start", "end"):
            xy = getattr(w, end)
            if not ctx.inside(np.asarray(xy)):
                yield f"world.walls[{i}].{end}", f"{list(xy)} is outside the world {ext}"


def _all_placed(sc: Scenario) -> list[tuple[str, ChangeConfig | PlacedObject]]:
    return ([(f"world.objects[{i}]", o) for i, o in enumerate(sc.world.objects)]
            + [(f"changes[{i}]", c) for i, c in enumerate(sc.changes)])


@semantic_check
def _placements(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """Objects and changes are placed inside the world and not inside a building or wall.

    An ``along`` placement needs 0 <= s <= the smoothed route's length.
    """
    ext = list(sc.world.extent_m)
    placed = []
    for where, item in _all_placed(sc):
        field, xy, problem = _placed(ctx, item, where)
        if problem is None and xy is not None and not ctx.inside(xy):
            problem = field, f"places it at {np.round(xy, 2).tolist()}, outside the world {ext}"
        placed.append((field, item, xy, problem))
    ok = [k for k, (_, _, _, problem) in enumerate(placed) if problem is None]
    overlaps: dict[int, _Solid] = {}
    if ok and ctx.solids:  # one vectorised test per solid, over every placement
        pts = np.array([placed[k][2] for k in ok])
        radii = np.array([_item_radius(placed[k][1]) for k in ok])
        for solid in ctx.solids:
            for j in np.flatnonzero(_box_distance(pts, solid.center, solid.half, solid.yaw)
                                    < radii):
                overlaps.setdefault(ok[j], solid)
    for k, (field, item, xy, problem) in enumerate(placed):
        if problem is not None:
            yield problem
        elif k in overlaps:
            yield field, (f"the {item.type} at {np.round(xy, 2).tolist()} overlaps "
                          f"{overlaps[k].where} (it cannot stand inside a solid object)")


@semantic_check
def _route_corridor(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """No building, wall or explicit object on the taught route (the teach would hit it).

    "On" means within the vehicle's half-width + :data:`ROUTE_MARGIN_M` of the smoothed route.
    """
    clear = sc.vehicle.width_m / 2 + ROUTE_MARGIN_M
    a, b = ctx.route.xy[:-1], ctx.route.xy[1:]
    why = (f"is within {clear:.2f} m (vehicle half-width + {ROUTE_MARGIN_M} m) of the taught "
           f"route: the teach would drive into it")
    for solid in ctx.solids:
        near = ctx.route_segments_near(solid.center, float(np.hypot(*solid.half)) + clear)
        if len(near) and _segments_box_distance(a[near], b[near], solid.center, solid.half,
                                                solid.yaw) < clear:
            yield solid.where, f"the {solid.kind} {why}"
    for i, o in enumerate(sc.world.objects):
        _, xy, problem = _placed(ctx, o, f"world.objects[{i}]")
        if problem is not None or xy is None:
            continue  # reported by _placements
        r = _item_radius(o)
        near = ctx.route_segments_near(xy, r + clear)
        if len(near) and _point_segments_distance(xy, a[near], b[near]) - r < clear:
            yield f"world.objects[{i}]", f"the {o.type} {why}"


@semantic_check
def _pedestrians(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """A pedestrian's walk has a length > 0, stays in the world, passes through no solid."""
    ext = list(sc.world.extent_m)
    solids = ctx.solids
    centers = np.array([s.center for s in solids]).reshape(-1, 2)
    reach = np.array([float(np.hypot(*s.half)) for s in solids])
    for i, c in enumerate(sc.changes):
        if c.type != "pedestrian":
            continue
        _, start, problem = _placed(ctx, c, f"changes[{i}]")
        if start is None or problem is not None or not ctx.inside(start):
            continue  # reported by _placements
        key = "route_waypoints" if c.route_waypoints else "waypoints"
        if c.route_waypoints:
            sq = np.asarray(c.route_waypoints, dtype=np.float64)
            beyond = np.flatnonzero((sq[:, 0] < 0) | (sq[:, 0] > ctx.route.length + 1e-9))
            if len(beyond):
                k = int(beyond[0])
                yield (f"changes[{i}].route_waypoints[{k}]", f"s = {sq[k, 0]:g} m is outside "
                       f"the route [0, {ctx.route.length:.1f}] m")
                continue
            pts = np.asarray(ctx.route.point_at(sq[:, 0], sq[:, 1]), dtype=np.float64)
            first = 1
        else:
            pts = np.vstack([start, start + np.asarray(c.waypoints, dtype=np.float64)])
            first = 1
        outside = [k for k, p in enumerate(pts[first:]) if not ctx.inside(p)]
        if outside:
            k = outside[0] + (first if c.route_waypoints else 0)
            yield (f"changes[{i}].{key}[{k}]", f"the walk reaches "
                   f"{np.round(pts[outside[0] + first], 2).tolist()}, outside the world {ext}")
            continue
        legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if float(legs.sum()) < 1e-6:
            yield f"changes[{i}].{key}", "the walk has zero length"
            continue
        if (c.leg_speeds_mps or c.waypoint_dwell_s) and np.any(legs < 1e-6):
            k = int(np.flatnonzero(legs < 1e-6)[0])
            yield (f"changes[{i}].{key}[{k + (0 if c.route_waypoints else 0)}]",
                   "a leg of zero length (its speed or pause would be ambiguous)")
            continue
        if c.trigger_s_m is not None and c.trigger_s_m > ctx.route.length:
            yield (f"changes[{i}].trigger_s_m", f"{c.trigger_s_m:g} m is beyond the route's end "
                   f"({ctx.route.length:.1f} m): the walk would never start")
            continue
        r = _radius("pedestrian", c.scale, c.size_m)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = (reach + r)[:, None]
        near = np.flatnonzero(np.all((centers >= lo - pad) & (centers <= hi + pad), axis=1))
        for j in near:
            s = solids[j]
            if _segments_box_distance(pts[:-1], pts[1:], s.center, s.half, s.yaw) < r:
                yield f"changes[{i}].waypoints", f"the walk passes through {s.where}"
                break


@semantic_check
def _vehicle(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """The vehicle can be built and the planner footprint covers it.

    Track > wheel width + 0.05 m, width >= track + wheel width, wheelbase >= 2 wheel radii,
    LiDAR above the chassis top, planner footprint >= vehicle length and width.
    """
    v, p = sc.vehicle, sc.planner
    wheel = C.WHEEL_WIDTH_M
    if v.track_width_m <= wheel + 0.05:
        yield "vehicle.track_width_m", (f"{v.track_width_m:g} m leaves no room for the chassis "
                                        f"between the {wheel:g} m wide wheels (needs > "
                                        f"{wheel + 0.05:g} m)")
    if v.track_width_m + wheel > v.width_m + 1e-9:
        yield "vehicle.width_m", (f"{v.width_m:g} m is narrower than the wheels span "
                                  f"(track_width_m {v.track_width_m:g} + wheel {wheel:g} m)")
    if v.wheelbase_m < 2 * v.wheel_radius_m:
        yield "vehicle.wheelbase_m", (f"{v.wheelbase_m:g} m is below two wheel radii "
                                      f"({2 * v.wheel_radius_m:g} m): the wheels would overlap")
    top = v.height_m - 0.15
    if v.lidar_mount_z_m < top:
        yield "vehicle.lidar_mount_z_m", (f"{v.lidar_mount_z_m:g} m is inside the chassis (its "
                                          f"top is at height_m - 0.15 = {top:g} m)")
    if p.footprint_length_m < v.length_m:
        yield "planner.footprint_length_m", (f"{p.footprint_length_m:g} m is shorter than "
                                             f"vehicle.length_m {v.length_m:g} m")
    if p.footprint_width_m < v.width_m:
        yield "planner.footprint_width_m", (f"{p.footprint_width_m:g} m is narrower than "
                                            f"vehicle.width_m {v.width_m:g} m")


@semantic_check
def _rates(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """Perception, planner and tracker rates do not exceed repeat.physics_hz."""
    r = sc.repeat
    for name in ("perception_hz", "planner_hz", "tracker_hz"):
        if getattr(r, name) > r.physics_hz:
            yield f"repeat.{name}", (f"{getattr(r, name):g} Hz is above physics_hz "
                                     f"{r.physics_hz:g} Hz")


@semantic_check
def _criteria(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """The criteria can pass.

    success agrees with reached_goal and end_reason; min_changes_avoided <= the number of
    changes; a "collision" end needs max_collisions >= 1.
    """
    c = sc.criteria
    if c.success and c.reached_goal is False:
        yield "criteria.reached_goal", "false contradicts success = true (success means the " \
                                       "goal was reached with zero collisions)"
    if c.success and c.end_reason not in (None, "goal"):
        yield "criteria.end_reason", (f'"{c.end_reason}" contradicts success = true (a '
                                      f'successful run ends with "goal")')
    if c.reached_goal and c.end_reason not in (None, "goal"):
        yield "criteria.end_reason", (f'"{c.end_reason}" contradicts reached_goal = true (reaching '
                                      f'the goal ends the run with "goal")')
    if c.end_reason == "collision" and c.max_collisions == 0:
        yield "criteria.end_reason", '"collision" can never pass with max_collisions = 0'
    n = len(sc.changes) + len(sc.moves)  # a move inserts its object as a change
    if isinstance(c.min_changes_avoided, int) and c.min_changes_avoided > n:
        yield "criteria.min_changes_avoided", (f"{c.min_changes_avoided} can never pass: the "
                                               f"scenario has {n} change{'s' * (n != 1)}")


def _ids(sc: Scenario) -> dict[str, int]:
    return {o.id: i for i, o in enumerate(sc.world.objects) if o.id is not None}


@semantic_check
def _removals(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """Object ids are unique; removals and moves name a [[world.objects]] id, each at most once.

    A move's new pose lies inside the world, within the route, and not in a building or wall.
    """
    seen: dict[str, int] = {}
    for i, o in enumerate(sc.world.objects):
        if o.id is not None:
            if o.id in seen:
                yield f"world.objects[{i}].id", (f'"{o.id}" is also the id of '
                                                 f"world.objects[{seen[o.id]}]")
            seen.setdefault(o.id, i)
    ids = _ids(sc)
    named: dict[str, str] = {}
    entries = [(f"removals[{i}]", r.id) for i, r in enumerate(sc.removals)] + \
        [(f"moves[{i}]", m.id) for i, m in enumerate(sc.moves)]
    for where, oid in entries:
        if oid not in ids:
            known = ", ".join(sorted(ids)) or "none"
            yield f"{where}.id", f'no [[world.objects]] has id "{oid}" (ids: {known})'
        elif oid in named:
            yield f"{where}.id", f'"{oid}" is already removed or moved by {named[oid]}'
        else:
            named[oid] = where
    ext = list(sc.world.extent_m)
    for where, c in sc.moved_changes():
        field, xy, problem = _placed(ctx, c, where)
        if problem is not None:
            yield problem
            continue
        assert xy is not None
        if not ctx.inside(xy):
            yield field, f"moves it to {np.round(xy, 2).tolist()}, outside the world {ext}"
            continue
        r = _item_radius(c)
        for solid in ctx.solids:
            if _box_distance(xy[None], solid.center, solid.half, solid.yaw)[0] < r:
                yield field, (f"moves the {c.type} into {solid.where} (it cannot stand inside "
                              f"a solid object)")
                break


def _size_problem(item: ChangeConfig | PlacedObject, where: str) -> Problem | None:
    """The object's bounding box must lie within the size bounds; round types need sx = sy."""
    from sim.world.objects import base_size, object_parts  # lazily: sim.world imports us not

    if item.type == "pedestrian" and item.size_m is None and isinstance(item.scale, float):
        return None  # checked by the field bounds as before
    base = base_size(object_parts(item.type))
    if item.size_m is not None:
        dims = np.asarray(item.size_m, dtype=np.float64)
        field = f"{where}.size_m"
    else:
        s = np.full(3, item.scale) if isinstance(item.scale, float) else np.asarray(item.scale)
        dims = base * s
        field = f"{where}.scale"
    if item.type in C.ROUND_TYPES:
        sx, sy = dims[:2] / base[:2]
        if abs(sx - sy) > 1e-9 * max(sx, sy):
            return field, (f"a {item.type} is round: its x and y sizes must be stretched "
                           f"alike (got {np.round(dims[:2], 3).tolist()} m for a base of "
                           f"{np.round(base[:2], 3).tolist()} m)")
    bad = np.flatnonzero((dims < SIZE_MIN_M - 1e-12) | (dims > SIZE_MAX_M + 1e-12))
    if len(bad):
        axis = "xyz"[int(bad[0])]
        return field, (f"makes the {item.type} {dims[bad[0]]:.3g} m along {axis}; every "
                       f"dimension must be {SIZE_MIN_M:g}-{SIZE_MAX_M:g} m")
    return None


@semantic_check
def _sizes(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """Objects and changes are 0.05-20 m along every axis; round types are stretched alike in x, y.

    Types with per-instance sizes (tree, pole, rock) are sized at their explicit defaults.
    """
    for where, item in _all_placed(sc):
        if item.scale == 1.0 and item.size_m is None:
            continue
        problem = _size_problem(item, where)
        if problem is not None:
            yield problem


@semantic_check
def _triggers(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """A distance trigger reaches the route: the robot can come within it of the walk's start."""
    for i, c in enumerate(sc.changes):
        if c.type != "pedestrian" or c.trigger_distance_m is None:
            continue
        _, start, problem = _placed(ctx, c, f"changes[{i}]")
        if start is None or problem is not None:
            continue
        d = float(ctx.route.distance_to(start[None])[0])
        if d > c.trigger_distance_m:
            yield f"changes[{i}].trigger_distance_m", (
                f"{c.trigger_distance_m:g} m never fires: the walk starts {d:.1f} m from the "
                f"route")

@semantic_check
def _criteria_v2(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """The newer criteria can pass and do not contradict each other.

    min_stops <= max_stops; a "blocked" end needs a stop (max_stops >= 1);
    a "timeout" end needs max_time_s >= repeat.timeout_s; perception and clearance bounds need
    a change; must_not_evade with min_changes_avoided needing a change that stands in the path
    (it cannot be passed within |q| <= 0.5 m); [[criteria.changes]] indices exist, once each,
    and ask something.
    """
    c = sc.criteria
    n = len(sc.changes)
    if c.max_stops is not None and c.max_stops < c.min_stops:
        yield "criteria.max_stops", f"{c.max_stops} is below min_stops {c.min_stops}"
    if c.end_reason == "blocked" and c.max_stops == 0:
        yield "criteria.max_stops", ('0 contradicts end_reason = "blocked" (a blocked run ends '
                                     'standing still, which is a stop)')
    if c.end_reason == "timeout" and c.max_time_s is not None \
            and c.max_time_s < sc.repeat.timeout_s:
        yield "criteria.max_time_s", (f'{c.max_time_s:g} s contradicts end_reason = "timeout" '
                                      f'(the run times out at repeat.timeout_s = '
                                      f'{sc.repeat.timeout_s:g} s)')
    if n == 0:
        for name in ("min_perception_iou", "min_perception_recall", "min_perception_precision",
                     "min_corridor_iou", "min_corridor_precision"):
            if getattr(c, name) > 0:
                yield f"criteria.{name}", ("can never pass: the scenario has no changes, so no "
                                           "point is truly changed")
        if c.min_clearance_m is not None:
            yield "criteria.min_clearance_m", "can never pass: the scenario has no changes"
    if c.must_not_evade and c.max_evasions is not None and c.max_evasions > 0:
        yield "criteria.max_evasions", (f"{c.max_evasions} contradicts must_not_evade = true "
                                        f"(give one of them)")
    if c.must_not_evade:
        need = n if c.min_changes_avoided == "all" else int(c.min_changes_avoided)
        half = sc.vehicle.width_m / 2
        blocking = [i for i, ch in enumerate(sc.changes) if ch.along is not None
                    and ch.type != "pedestrian"
                    and abs(ch.along[1]) + ch.jitter_m + EVASION_Q_M < half
                    + _radius(ch.type, ch.scale)]
        if need > n - len(blocking):
            i = blocking[0]
            yield "criteria.must_not_evade", (
                f"true contradicts min_changes_avoided = {c.min_changes_avoided!s}: changes[{i}] "
                f"stands in the vehicle's path (q = {sc.changes[i].along[1]:g} m), and passing "
                f"it needs |q| > {EVASION_Q_M} m, an evasion")
    seen: dict[int, int] = {}
    for k, cc in enumerate(c.changes):
        where = f"criteria.changes[{k}]"
        if cc.index >= n:
            yield f"{where}.index", (f"{cc.index} is not a change: the scenario has {n} "
                                     f"change{'s' * (n != 1)} (indices from 0)")
        elif cc.index in seen:
            yield f"{where}.index", (f"{cc.index} is already given in "
                                     f"criteria.changes[{seen[cc.index]}]")
        seen.setdefault(cc.index, k)
        if not cc.must_avoid and cc.min_clearance_m is None:
            yield where, "asks nothing: give must_avoid = true or min_clearance_m"


#: The |q| beyond which the vehicle counts as evading [m] (sim.loop.metrics.EpisodeMetrics).
EVASION_Q_M = 0.5


@semantic_check
def _derived_speed(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """The repeat speed (given, or the teach speed) is at most planner.max_speed_mps."""
    v, vmax = sc.repeat.target_speed_mps, sc.planner.max_speed_mps
    if v is not None and v > vmax:
        given = "target_speed_mps" in sc.repeat.model_fields_set
        field = "repeat.target_speed_mps" if given else "teach.speed_mps"
        why = "" if given else (" (the repeat drives at the teach speed unless "
                                "repeat.target_speed_mps is given)")
        yield field, f"{v:g} m/s is above planner.max_speed_mps {vmax:g} m/s{why}"


@semantic_check
def _jitter(sc: Scenario, ctx: Context) -> Iterator[Problem]:
    """A change's jitter disc keeps it out of buildings and walls, and on the route.

    Jitter (``changes[i].jitter_m``) moves the change within a disc each episode; the disc,
    grown by the object's radius, must not reach a solid, and an ``along`` placement must stay
    within the route length (below 0 it is clamped to 0). Pedestrian walks are re-checked
    after jittering (:func:`sim.scenarios.jittered_episode`).
    """
    for i, ch in enumerate(sc.changes):
        if ch.jitter_m <= 0:
            continue
        field, xy, problem = _placed(ctx, ch, f"changes[{i}]")
        if problem is not None or xy is None:
            continue  # reported by _placements
        if ch.along is not None and ch.along[0] + ch.jitter_m > ctx.route.length + 1e-9:
            yield f"changes[{i}].jitter_m", (f"{ch.jitter_m:g} m moves s = {ch.along[0]:g} m "
                                             f"outside the route [0, {ctx.route.length:.1f}] m")
            continue
        r = _radius(ch.type, ch.scale) + ch.jitter_m
        for solid in ctx.solids:
            if _box_distance(xy[None], solid.center, solid.half, solid.yaw)[0] < r:
                yield f"changes[{i}].jitter_m", (f"{ch.jitter_m:g} m can move the {ch.type} "
                                                 f"into {solid.where}")
                break
