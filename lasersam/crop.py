"""Path geometry: project points onto a polyline; the vtr3-style crop around the taught path."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def project_onto_polyline(
    points_xy: NDArray, path_xy: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Closest point on a polyline for each point (2D, same frame).

    Args:
        points_xy: (N, 2) float points [m].
        path_xy: (M, 2) float polyline vertices [m], M >= 2.

    Returns:
        (arc length s (N,) [m] of the closest path point, lateral distance (N,) [m],
        segment index (N,)). Memory is O(N M); paths here have tens of vertices.
    """
    p = np.asarray(points_xy, np.float64)
    path = np.asarray(path_xy, np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        raise ValueError(f"path must have shape (M >= 2, 2), got {path.shape}")
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {p.shape}")
    a, b = path[:-1], path[1:]
    ab = b - a
    seg_len = np.linalg.norm(ab, axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(seg_len)])[:-1]
    denom = np.where(seg_len > 0, seg_len**2, 1.0)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / denom, 0.0, 1.0)  # (N, M-1)
    closest = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(p[:, None, :] - closest, axis=-1)
    j = np.argmin(d, axis=1)
    rows = np.arange(len(p))
    return s0[j] + t[rows, j] * seg_len[j], d[rows, j], j.astype(np.int64)


def crop_to_path(
    xyz: NDArray,
    path_xyz: NDArray,
    robot_xy: NDArray | None = None,
    lateral_m: float = 2.0,
    vertical_m: float = 0.75,
    ahead_m: float = 20.0,
) -> NDArray[np.bool_]:
    """Points near the taught path (the vtr3 crop).

    Args:
        xyz: (N, 3) points [m], same frame as the path (z up).
        path_xyz: (M, 3) path vertices [m].
        robot_xy: (2,) robot position [m]; default the path's first vertex.
        lateral_m: largest horizontal distance from the path [m].
        vertical_m: largest height difference to the path at the projection [m].
        ahead_m: largest arc length ahead of the robot's projection onto the path [m].

    Returns:
        (N,) bool mask.
    """
    pts = np.asarray(xyz, np.float64)
    path = np.asarray(path_xyz, np.float64)
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path_xyz must have shape (M, 3), got {path.shape}")
    if len(pts) == 0:
        return np.zeros(0, bool)
    s, lat, seg = project_onto_polyline(pts[:, :2], path[:, :2])
    s_robot = 0.0
    if robot_xy is not None:
        s_robot = float(project_onto_polyline(np.reshape(robot_xy, (1, 2)), path[:, :2])[0][0])
    # path height at the projection, linear along the segment
    seg_len = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(seg_len)])
    z_path = np.interp(s, s0, path[:, 2])
    return (lat <= lateral_m) & (np.abs(pts[:, 2] - z_path) <= vertical_m) & (
        s >= s_robot) & (s <= s_robot + ahead_m)
