"""Obstacles of the taught world inside the corridor: what the teach map itself says to avoid.

The obstacle memory holds *changes*. A detour can still meet something that was there in the
teach, standing inside the corridor beside the taught path (a rock 2.4 m to the side: the
teach drove past it, a detour to that side does not). The teach map knows it: its points that
stand higher above the taught ground than the vehicle can drive over, lower than the vehicle
passes under, within the corridor.

- ground: the lowest map point of each ``cell_m`` cell (:class:`sim.robot.free_space.GroundGrid`);
- obstacle points: keyframe points (world frame, within ``max_range_m`` of their keyframe's
  sensor) whose height above that ground lies in ``(min_height_m, max_height_m]`` and that lie
  within ``half_width_m`` of the taught path, thinned to one per ``voxel_m`` cell.

The planner and the safety monitor treat them like the memory's points. Removed teach objects
are still in the map, so their old place is avoided too (a small, safe cost).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from sim.robot.free_space import FREE_CELL_M, GroundGrid
from sim.teach.record import TeachRecord

MAX_RANGE_M = 12.0  # keyframe points farther than this from their sensor are left out [m]
VOXEL_M = 0.1  # one obstacle point per cell of this size [m]


def taught_obstacles(
    teach: TeachRecord,
    path_xy: np.ndarray,
    half_width_m: float,
    min_height_m: float,
    max_height_m: float,
    cell_m: float = FREE_CELL_M,
    max_range_m: float = MAX_RANGE_M,
) -> np.ndarray:
    """(S, 2) float64 world-frame points of taught obstacles within the corridor [m].

    Args:
        teach: the teach record (keyframes and their poses).
        path_xy: (N, 2) the taught path [m].
        half_width_m: corridor half-width around the path [m].
        min_height_m: points at most this high above the taught ground are drivable [m].
        max_height_m: points higher than this are above the vehicle [m].
        cell_m: ground cell edge [m].
        max_range_m: keyframe points farther than this from their sensor are ignored [m].
    """
    path = _resample(np.asarray(path_xy, np.float64), cell_m)
    tree = cKDTree(path)
    parts = []
    for k in range(teach.num_vertices):  # one keyframe at a time: only corridor points kept
        xyz, _ = teach.keyframe(k)
        xyz = np.asarray(xyz, np.float64)
        xyz = xyz[np.hypot(xyz[:, 0], xyz[:, 1]) <= max_range_m]
        T = teach.vertex_poses[k] @ teach.T_vehicle_sensor
        world = xyz @ T[:3, :3].T + T[:3, 3]
        if len(world):
            d, _ = tree.query(world[:, :2], distance_upper_bound=half_width_m + cell_m)
            parts.append(world[d <= half_width_m])
    pts = np.concatenate(parts) if parts else np.zeros((0, 3))
    if not len(pts):
        return np.zeros((0, 2))
    height = pts[:, 2] - GroundGrid(pts, cell_m).ground_z(pts[:, :2])
    obstacle = pts[(height > min_height_m) & (height <= max_height_m), :2]
    if not len(obstacle):
        return np.zeros((0, 2))
    _, first = np.unique(np.floor(obstacle / VOXEL_M).astype(np.int64), axis=0,
                         return_index=True)
    return obstacle[np.sort(first)]


def _resample(path_xy: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline with a point at least every ``step_m`` [m] (its own points kept)."""
    out = [path_xy[:1]]
    for a, b in zip(path_xy[:-1], path_xy[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.vstack(out)
