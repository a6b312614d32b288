"""Kinematic pedestrians: a mocap body walking a polyline, pose analytic in t.

A walk runs at one speed, or at one speed per leg with optional pauses at the waypoints (a
piecewise-linear timeline of walked distance). It starts at a fixed time, or, for a triggered
pedestrian, at the time the world's observer calls :meth:`Pedestrian.trigger` (once, when the
trigger condition on the robot's true pose first holds) plus its dwell; until then it stands at
its first waypoint. The start is a state set once, so ``pose_at(t)`` stays a deterministic,
analytic function of t that the LiDAR evaluates per ray.
"""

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
        start_time_s: float | None = 0.0,
        loop: LoopMode = "stop",
        height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        *,
        leg_speeds_mps: Sequence[float] | None = None,
        waypoint_dwell_s: Sequence[float] | None = None,
    ) -> None:
        """A walk; see the class docstring.

        ``start_time_s`` None: not started (see :meth:`start`); ``leg_speeds_mps`` (P-1,)
        replaces ``speed_mps`` per leg, ``waypoint_dwell_s`` (P-1,) pauses at each waypoint
        after the start [s]; both need ``loop = "stop"``.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
            raise ValueError(f"pedestrian points must be (P>=1, 2), got {pts.shape}")
        if speed_mps < 0 or not np.isfinite(speed_mps):
            raise ValueError(f"pedestrian speed_mps must be >= 0, got {speed_mps}")
        if loop not in ("stop", "pingpong", "loop"):
            raise ValueError(f"unknown pedestrian loop mode {loop!r}")
        self._timeline = self._make_timeline(pts, speed_mps, leg_speeds_mps, waypoint_dwell_s,
                                             loop)
        if loop == "loop" and len(pts) > 1 and np.linalg.norm(pts[-1] - pts[0]) > 1e-9:
            pts = np.vstack([pts, pts[:1]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        self.points = pts[keep]
        self.cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0),
                                                                   axis=1))])
        self.length = float(self.cum[-1])
        self.speed, self.loop = float(speed_mps), loop
        self.start_time = math.inf if start_time_s is None else float(start_time_s)
        self.height_fn = height_fn
        d = np.diff(self.points, axis=0)
        self.seg_yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(1)
        self._cum_list = self.cum.tolist()
        self._points_list = self.points.tolist()
        self._yaw_list = self.seg_yaw.tolist()
        self._last_z: tuple[float, float, float] | None = None  # (x, y, height there)

    @staticmethod
    def _make_timeline(pts: np.ndarray, speed: float, legs: Sequence[float] | None,
                       dwell: Sequence[float] | None, loop: str
                       ) -> tuple[np.ndarray, np.ndarray] | None:
        """(elapsed times (k,) [s], walked distances (k,) [m]) knots, or None (one speed)."""
        if legs is None and dwell is None:
            return None
        n = len(pts) - 1
        if loop != "stop":
            raise ValueError("per-leg speeds and waypoint pauses need loop = 'stop'")
        speeds = np.full(n, float(speed)) if legs is None else np.asarray(legs, np.float64)
        pauses = np.zeros(n) if dwell is None else np.asarray(dwell, np.float64)
        if len(speeds) != n or len(pauses) != n:
            raise ValueError(f"{len(speeds)} leg speeds and {len(pauses)} pauses for {n} legs")
        if np.any(speeds <= 0) or np.any(pauses < 0):
            raise ValueError("leg speeds must be > 0 and pauses >= 0")
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        t, d = [0.0], [0.0]
        for length, v, pause in zip(lengths, speeds, pauses, strict=True):
            if length > 1e-9:
                t.append(t[-1] + length / v)
                d.append(d[-1] + length)
            if pause > 0:
                t.append(t[-1] + pause)
                d.append(d[-1])
        return np.asarray(t), np.asarray(d)

    def start(self, t: float) -> None:
        """Start the walk at sim time ``t`` [s] (a triggered pedestrian; see the module)."""
        self.start_time = float(t)

    @property
    def started(self) -> bool:
        """Whether the walk has a start time."""
        return math.isfinite(self.start_time)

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
        elapsed = np.clip(t - self.start_time, 0.0, None)
        walked = self.speed * elapsed
        direction = np.ones_like(walked)
        if self.length <= 0:
            return np.zeros_like(walked), direction
        if self._timeline is not None:
            return np.interp(elapsed, *self._timeline), direction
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
        elapsed = max(t - self.start_time, 0.0)
        walked = self.speed * elapsed
        back = False
        if self.length <= 0:
            return float(self.points[0, 0]), float(self.points[0, 1]), 0.0
        if self._timeline is not None:
            d = float(np.interp(elapsed, *self._timeline))
        elif self.loop == "stop":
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

    def _height_scalar(self, x: float, y: float) -> float:
        """``height_fn`` at one point; the last point's answer reused (a standing walker)."""
        if self.height_fn is None:
            return 0.0
        last = self._last_z
        if last is not None and last[0] == x and last[1] == y:
            return last[2]
        z = float(self.height_fn(np.array([x]), np.array([y]))[0])
        self._last_z = (x, y, z)
        return z

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """World pose of the body frame (feet centre, x facing) at times ``t`` (n,): (n,4,4)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if t.size == 1:  # same formulas in plain floats: ~10x cheaper than the array path
            x, y, yaw = self._xy_yaw_scalar(float(t[0]))
            z = self._height_scalar(x, y)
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
                 instance_id: int, *, trigger_distance_m: float | None = None,
                 trigger_s_m: float | None = None, dwell_s: float = 0.0) -> None:
        self.path = path
        self.body_id = int(body_id)
        self.mocap_id = int(mocap_id)
        self.geom_ids = np.asarray(geom_ids, dtype=np.int64)
        self.instance_id = int(instance_id)
        self.trigger_distance_m = trigger_distance_m
        self.trigger_s_m = trigger_s_m
        self.dwell_s = float(dwell_s)
        self.triggered_at: float | None = None

    @property
    def waits_for_trigger(self) -> bool:
        """A triggered pedestrian whose trigger has not fired yet."""
        return (self.trigger_distance_m is not None or self.trigger_s_m is not None) \
            and self.triggered_at is None

    def trigger_holds(self, robot_xy: np.ndarray, robot_s: float) -> bool:
        """Whether the trigger condition holds for the robot's true xy (2,) and arc length."""
        if self.trigger_distance_m is not None:
            d = float(np.hypot(*(np.asarray(robot_xy, np.float64) - self.path.points[0])))
            return d <= self.trigger_distance_m
        return self.trigger_s_m is not None and robot_s >= self.trigger_s_m

    def trigger(self, t: float) -> None:
        """Fire the trigger at sim time ``t`` [s]: the walk starts at ``t + dwell_s`` (once)."""
        if self.triggered_at is None:
            self.triggered_at = float(t)
            self.path.start(t + self.dwell_s)

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """World pose T_world_body at times ``t`` (n,) [s]: (n,4,4) float64."""
        return self.path.pose_at(t)
