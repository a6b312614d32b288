"""Planar poses: (x, y, yaw) <-> (4, 4) homogeneous matrices, angle wrapping."""

from __future__ import annotations

import math

import numpy as np


def pose2d_to_matrix(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """(4, 4) float64 pose of a planar (x, y, yaw) at height z (roll = pitch = 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (x, y, z)
    return T


def matrix_to_pose2d(T: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of a (4, 4) pose; yaw from the rotated x axis [rad]."""
    return float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0]))


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
