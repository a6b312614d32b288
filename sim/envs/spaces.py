"""Observation and action spaces of ``lasersam/Repeat-v0`` and the frame helpers that fill them.

World = map frame; robot frame: x forward, y left.

- action: ``Box(-1, 1, (2,), float32)``: ``v = a[0] * max_speed``, ``omega = a[1] * max_omega``
  (:func:`scale_action`); out-of-range values are clipped, a wrong shape or NaN is an error.
- observation ``Dict`` (:func:`observation_space`): ``state`` (4,) float32 ``[p m, q m, heading
  error rad, speed m/s]``; ``path_ahead`` (path_points, 2) float32 robot frame [m]
  (:func:`path_ahead`); ``lidar_range`` / ``lidar_intensity`` (beams, columns) float32;
  ``changes`` (change_points, 3) float32 rows ``[x, y, valid]`` (:func:`changes_array`).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from sim.config import LidarConfig
from sim.envs.errors import EnvConfigError

MAX_SPEED_MPS = 1.5  # default action scale: a[0] = 1 -> 1.5 m/s (DESIGN: tracker max speed)
MAX_OMEGA_RADPS = 0.85  # default action scale: a[1] = 1 -> 0.85 rad/s
STATE_SPEED_LIMIT = 5.0  # |speed| bound of the state box [m/s]
ARC_LENGTH_LIMIT_M = 10_000.0  # p bound of the state box [m]
LATERAL_LIMIT_M = 1_000.0  # |q| and |path_ahead| bound [m]


def action_space() -> spaces.Box:
    """The normalised ``(v, omega)`` action: ``Box(-1, 1, (2,), float32)``."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def observation_space(lidar: LidarConfig, path_points: int, change_points: int) -> spaces.Dict:
    """The observation space; only the LiDAR (and the two row counts) shape it.

    So a reset may switch to any scenario with the same LiDAR; p, q and the path have fixed
    generous bounds.
    """
    reach = LATERAL_LIMIT_M
    state_hi = np.array([ARC_LENGTH_LIMIT_M, reach, math.pi, STATE_SPEED_LIMIT], np.float32)
    state_lo = np.array([0.0, -reach, -math.pi, -STATE_SPEED_LIMIT], np.float32)
    r = lidar.max_range_m
    change_lo = np.tile(np.array([-r, -r, 0.0], np.float32), (change_points, 1))
    change_hi = np.tile(np.array([r, r, 1.0], np.float32), (change_points, 1))
    img = (lidar.beams, lidar.columns)
    return spaces.Dict(
        {
            "state": spaces.Box(state_lo, state_hi, dtype=np.float32),
            "path_ahead": spaces.Box(-reach, reach, (path_points, 2), np.float32),
            "lidar_range": spaces.Box(0.0, r, img, np.float32),
            "lidar_intensity": spaces.Box(0.0, lidar.intensity_max, img, np.float32),
            "changes": spaces.Box(change_lo, change_hi, dtype=np.float32),
        }
    )


def scale_action(
    action: ArrayLike, max_speed: float = MAX_SPEED_MPS, max_omega: float = MAX_OMEGA_RADPS
) -> tuple[float, float]:
    """Map a normalised action (2,) in [-1, 1] to ``(v [m/s], omega [rad/s])``.

    ``v = a[0] * max_speed``, ``omega = a[1] * max_omega``; values outside [-1, 1] are clipped.
    Raises :class:`EnvConfigError` on a wrong shape or NaN/inf.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        raise EnvConfigError(f"action must have shape (2,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise EnvConfigError(f"action contains NaN or inf: {a.tolist()}")
    a = np.clip(a, -1.0, 1.0)
    return float(a[0] * max_speed), float(a[1] * max_omega)


def normalise_command(
    v: float, omega: float, max_speed: float = MAX_SPEED_MPS, max_omega: float = MAX_OMEGA_RADPS
) -> np.ndarray:
    """Inverse of :func:`scale_action`: ``(v, omega)`` -> (2,) float32 action in [-1, 1]."""
    a = np.array([v / max_speed, omega / max_omega], dtype=np.float64)
    return np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)


def world_to_robot(points_xy: np.ndarray, pose2d: tuple[float, float, float]) -> np.ndarray:
    """World xy (N,2) [m] -> robot frame (N,2) float64 for a robot at ``(x, y, yaw)``."""
    x, y, yaw = pose2d
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2) - (x, y)
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def path_ahead(
    path_xy: np.ndarray,
    path_s: np.ndarray,
    p: float,
    pose2d: tuple[float, float, float],
    n_points: int,
    spacing_m: float,
) -> np.ndarray:
    """Teach path ahead of the robot in the robot frame.

    Args:
        path_xy: (N,2) teach path, world frame [m].
        path_s: (N,) its arc length [m], increasing.
        p: the robot's arc length on the path [m].
        pose2d: robot ``(x, y, yaw)``, world frame [m, m, rad].
        n_points: number of samples.
        spacing_m: arc-length step between samples [m].

    Returns:
        (n_points, 2) float32, robot frame [m]: the path at ``s_k = p + k * spacing_m``,
        k = 0..n_points-1, with ``s_k`` clamped to the path's ends (so points past the end
        repeat the last point).
    """
    s = np.clip(p + spacing_m * np.arange(n_points), path_s[0], path_s[-1])
    pts = np.stack([np.interp(s, path_s, path_xy[:, 0]), np.interp(s, path_s, path_xy[:, 1])], 1)
    return world_to_robot(pts, pose2d).astype(np.float32)


def changes_array(
    points_xy: np.ndarray,
    pose2d: tuple[float, float, float],
    n_points: int,
    max_range_m: float,
) -> np.ndarray:
    """Fixed-size array of changed points in the robot frame.

    Args:
        points_xy: (K,2) changed points, world frame [m] (K may be 0).
        pose2d: robot ``(x, y, yaw)``, world frame [m, m, rad].
        n_points: rows of the output.
        max_range_m: points farther than this from the robot are dropped.

    Returns:
        (n_points, 3) float32 rows ``[x, y, valid]``: the nearest points first (a stable sort,
        so deterministic), valid = 1; remaining rows are zeros with valid = 0.
    """
    out = np.zeros((n_points, 3), dtype=np.float32)
    rel = world_to_robot(points_xy, pose2d)
    d = np.hypot(rel[:, 0], rel[:, 1])
    keep = np.isfinite(d) & (d <= max_range_m)
    rel, d = rel[keep], d[keep]
    order = np.argsort(d, kind="stable")[:n_points]
    out[: len(order), :2] = rel[order]
    out[: len(order), 2] = 1.0
    return out
