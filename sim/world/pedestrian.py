"""Kinematic pedestrians: a mocap body walking a polyline at constant speed, pose analytic in t."""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

LoopMode = Literal["stop", "pingpong", "loop"]


class PedestrianPath:
    """A walk along world-xy waypoints at ``speed_mps``, starting at ``start_time_s``.

    ``points`` (P,2) world [m] is the walked polyline, starting at the start position. Before
    ``start_time_s`` the walker stands at the start facing the first segment. ``loop``: "stop"
    halts at the end, "pingpong" walks back and forth, "loop" returns to the start and repeats.
    ``height_fn(x, y) -> z`` places the feet on the terrain.
    """

    def __init__(
        self,
        points: np.ndarray,
        speed_mps: float,
        start_time_s: float = 0.0,
        loop: LoopMode = "stop",
        height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
            raise ValueError(f"pedestrian points must be (P>=1, 2), got {pts.shape}")
        if speed_mps < 0 or not np.isfinite(speed_mps):
            raise ValueError(f"pedestrian speed_mps must be >= 0, got {speed_mps}")
        if loop not in ("stop", "pingpong", "loop"):
            raise ValueError(f"unknown pedestrian loop mode {loop!r}")
        if loop == "loop" and len(pts) > 1 and np.linalg.norm(pts[-1] - pts[0]) > 1e-9:
            pts = np.vstack([pts, pts[:1]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        self.points = pts[keep]
        self.cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0),
                                                                   axis=1))])
        self.length = float(self.cum[-1])
        self.speed, self.start_time, self.loop = float(speed_mps), float(start_time_s), loop
        self.height_fn = height_fn
        d = np.diff(self.points, axis=0)
        self.seg_yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(1)
        self._cum_list = self.cum.tolist()
        self._points_list = self.points.tolist()
        self._yaw_list = self.seg_yaw.tolist()

    @classmethod
    def from_relative(
        cls,
        start_xy: Sequence[float],
        waypoints: Sequence[Sequence[float]],
        speed_mps: float,
        start_time_s: float = 0.0,
        loop: LoopMode = "stop",
        height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> PedestrianPath:
        """Path from a world start and waypoints relative to it (the start is prepended)."""
        start = np.asarray(start_xy, dtype=np.float64).reshape(2)
        rel = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        return cls(np.vstack([start, start + rel]), speed_mps, start_time_s, loop, height_fn)

    def distance_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Walked path position ``d`` (n,) [m] in [0, length] and direction (+1/-1) at times t."""
        t = np.asarray(t, dtype=np.float64)
        walked = self.speed * np.clip(t - self.start_time, 0.0, None)
        direction = np.ones_like(walked)
        if self.length <= 0:
            return np.zeros_like(walked), direction
        if self.loop == "stop":
            return np.minimum(walked, self.length), direction
        if self.loop == "loop":
            return np.mod(walked, self.length), direction
        m = np.mod(walked, 2 * self.length)
        back = m > self.length
        return np.where(back, 2 * self.length - m, m), np.where(back, -1.0, 1.0)

    def xy_yaw_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World xy (n,2) [m] and facing yaw (n,) [rad] at times ``t`` (n,) [s]."""
        d, direction = self.distance_at(t)
        if self.length <= 0:
            xy = np.broadcast_to(self.points[0], (d.size, 2)).copy()
            return xy, np.zeros(d.size)
        i = np.clip(np.searchsorted(self.cum, d, side="right") - 1, 0, len(self.cum) - 2)
        frac = (d - self.cum[i]) / (self.cum[i + 1] - self.cum[i])
        xy = self.points[i] + frac[:, None] * (self.points[i + 1] - self.points[i])
        yaw = self.seg_yaw[i] + np.where(direction < 0, np.pi, 0.0)
        return xy, yaw

    def _xy_yaw_scalar(self, t: float) -> tuple[float, float, float]:
        """:meth:`xy_yaw_at` for one time, in plain floats (the physics loop calls it per step)."""
        walked = self.speed * max(t - self.start_time, 0.0)
        back = False
        if self.length <= 0:
            return float(self.points[0, 0]), float(self.points[0, 1]), 0.0
        if self.loop == "stop":
            d = min(walked, self.length)
        elif self.loop == "loop":
            d = walked % self.length
        else:
            m = walked % (2 * self.length)
            back = m > self.length
            d = 2 * self.length - m if back else m
        i = min(max(bisect.bisect_right(self._cum_list, d) - 1, 0), len(self._cum_list) - 2)
        c0, c1 = self._cum_list[i], self._cum_list[i + 1]
        frac = (d - c0) / (c1 - c0)
        (x0, y0), (x1, y1) = self._points_list[i], self._points_list[i + 1]
        yaw = self._yaw_list[i] + (math.pi if back else 0.0)
        return x0 + frac * (x1 - x0), y0 + frac * (y1 - y0), yaw

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """World pose of the body frame (feet centre, x facing) at times ``t`` (n,): (n,4,4)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if t.size == 1:  # same formulas in plain floats: ~10x cheaper than the array path
            x, y, yaw = self._xy_yaw_scalar(float(t[0]))
            z = float(self.height_fn(np.array([x]), np.array([y]))[0]) if self.height_fn else 0.0
            c, s = math.cos(yaw), math.sin(yaw)
            return np.array([[[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z],
                              [0.0, 0.0, 0.0, 1.0]]])
        xy, yaw = self.xy_yaw_at(t)
        z = self.height_fn(xy[:, 0], xy[:, 1]) if self.height_fn else np.zeros(len(t))
        T = np.zeros((len(t), 4, 4))
        c, s = np.cos(yaw), np.sin(yaw)
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
        T[:, 2, 2] = T[:, 3, 3] = 1.0
        T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = xy[:, 0], xy[:, 1], z
        return T


class Pedestrian:
    """A :class:`~sim.world.types.Mover`: a mocap body following a :class:`PedestrianPath`."""

    def __init__(self, path: PedestrianPath, body_id: int, mocap_id: int, geom_ids: np.ndarray,
                 instance_id: int) -> None:
        self.path = path
        self.body_id = int(body_id)
        self.mocap_id = int(mocap_id)
        self.geom_ids = np.asarray(geom_ids, dtype=np.int64)
        self.instance_id = int(instance_id)

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """World pose T_world_body at times ``t`` (n,) [s]: (n,4,4) float64."""
        return self.path.pose_at(t)
