"""Obstacle memory of changed points (map frame, time-stamped), after vtr3's costmap queue.

* A queue of the last ``n_frames`` detections (each an ``(M, 2)`` array with its time).
* Persistence: a point of one frame survives if more than ``min_support`` points of the *other*
  frames lie within ``support_radius_m`` of it (one-frame false positives die out; with a
  single frame in the queue nothing survives yet).
* Blind-spot persistence: surviving points are also kept in a store; a stored point that is
  within ``blind_radius_m`` of the vehicle (where the LiDAR can no longer see it) stays an
  obstacle for up to ``blind_max_age_s`` after it was last confirmed, even when the queue no
  longer supports it.
* Expiry: frames older than ``max_age_s`` leave the queue; stored points farther than
  ``blind_radius_m`` from the vehicle, or older than ``blind_max_age_s``, are dropped.
* Clearing (:meth:`ObstacleMemory.clear_free`): points, queued or stored, that lie in space a
  later scan observed to be free (e.g. ground where a pedestrian walked: every return there at
  ground height) are forgotten at once, so the trail of a moving object does not outlive it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial import cKDTree

from planner.errors import PlannerInputError


def _check_points(points_xy: np.ndarray, name: str) -> np.ndarray:
    """Validate ``(M, 2)`` finite points; an empty input gives ``(0, 2)``."""
    arr = np.asarray(points_xy, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise PlannerInputError(f"{name} must have shape (M, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlannerInputError(f"{name} contains NaN or inf")
    return arr


def _check_xy(robot_xy: np.ndarray | tuple[float, float]) -> np.ndarray:
    """Validate a robot position ``(2,)`` [m]."""
    xy = np.asarray(robot_xy, dtype=np.float64).ravel()[:2]
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise PlannerInputError(f"robot_xy must be 2 finite numbers, got {robot_xy}")
    return xy


class ObstacleMemory:
    """Queue of changed-point detections with persistence and blind-spot memory.

    Args:
        n_frames: detections kept in the queue.
        support_radius_m: neighbourhood radius of the persistence rule [m].
        min_support: a point survives if strictly more points of other frames are near it.
        max_age_s: frames older than this leave the queue [s].
        blind_radius_m: radius around the vehicle of the blind spot [m].
        blind_max_age_s: how long a blind-spot point outlives its last confirmation [s].
        voxel_m: grid size used to thin the blind-spot store [m].
    """

    def __init__(
        self,
        n_frames: int = 6,
        support_radius_m: float = 0.5,
        min_support: int = 5,
        max_age_s: float = 3.0,
        blind_radius_m: float = 3.0,
        blind_max_age_s: float = 10.0,
        voxel_m: float = 0.1,
    ) -> None:
        if n_frames < 1:
            raise PlannerInputError(f"n_frames must be >= 1, got {n_frames}")
        self.n_frames = int(n_frames)
        self.support_radius_m = float(support_radius_m)
        self.min_support = int(min_support)
        self.max_age_s = float(max_age_s)
        self.blind_radius_m = float(blind_radius_m)
        self.blind_max_age_s = float(blind_max_age_s)
        self.voxel_m = float(voxel_m)
        self._frames: deque[tuple[float, np.ndarray]] = deque(maxlen=self.n_frames)
        self._store = np.zeros((0, 2))  # persisted points, map frame [m]
        self._store_t = np.zeros(0)  # time each was last confirmed [s]

    def add(
        self, points_xy: np.ndarray, t: float, robot_xy: np.ndarray | tuple[float, float]
    ) -> None:
        """Queue one detection.

        Args:
            points_xy: ``(M, 2)`` changed points, map frame [m] (M may be 0: a frame with no
                detections still counts in the queue).
            t: detection time [s]; must not go backwards.
            robot_xy: vehicle position at detection, map frame [m].
        """
        pts = _check_points(points_xy, "points_xy")
        _check_xy(robot_xy)
        if not math.isfinite(t):
            raise PlannerInputError(f"t must be finite, got {t}")
        if self._frames and t < self._frames[-1][0]:
            raise PlannerInputError(f"t went backwards: {t} < {self._frames[-1][0]}")
        self._frames.append((float(t), pts))

    def clear_free(self, free_xy: np.ndarray, radius_m: float) -> int:
        """Forget every point within ``radius_m`` of a free-space sample ``free_xy`` (F, 2) [m].

        ``free_xy``: centres of cells a scan observed to be free, map frame; ``radius_m``: the
        radius of the disc each one clears (e.g. half the cell size). Returns how many queued
        and stored points were dropped.
        """
        free = _check_points(free_xy, "free_xy")
        if not free.shape[0] or radius_m <= 0:
            return 0
        tree = cKDTree(free)

        def outside(pts: np.ndarray) -> np.ndarray:
            if not pts.shape[0]:
                return np.zeros(0, bool)
            d, _ = tree.query(pts, distance_upper_bound=radius_m)
            return ~np.isfinite(d)

        dropped = 0
        frames = deque(maxlen=self.n_frames)
        for t_f, pts in self._frames:
            keep = outside(pts)
            dropped += int((~keep).sum())
            frames.append((t_f, pts[keep]))
        self._frames = frames
        keep = outside(self._store)
        dropped += int((~keep).sum())
        self._store, self._store_t = self._store[keep], self._store_t[keep]
        return dropped

    def clear(self) -> None:
        """Forget everything."""
        self._frames.clear()
        self._store = np.zeros((0, 2))
        self._store_t = np.zeros(0)

    def points(self, t: float, robot_xy: np.ndarray | tuple[float, float]) -> np.ndarray:
        """Persisted obstacle points at time ``t`` [s] for a vehicle at ``robot_xy`` [m].

        Returns:
            ``(K, 2)`` float64, map frame [m].
        """
        rxy = _check_xy(robot_xy)
        while self._frames and t - self._frames[0][0] > self.max_age_s:
            self._frames.popleft()
        survivors = self._survivors()
        # blind-spot store: keep old points near the vehicle, refresh the confirmed ones
        if self._store.shape[0]:
            near = np.linalg.norm(self._store - rxy, axis=1) <= self.blind_radius_m
            young = (t - self._store_t) <= self.blind_max_age_s
            keep = near & young
            old, old_t = self._store[keep], self._store_t[keep]
        else:
            old, old_t = np.zeros((0, 2)), np.zeros(0)
        pts = np.vstack([survivors, old])
        times = np.concatenate([np.full(survivors.shape[0], float(t)), old_t])
        if pts.shape[0]:
            # one point per voxel, the most recently confirmed
            key = np.floor(pts / self.voxel_m).astype(np.int64)
            order = np.argsort(-times, kind="stable")
            _, first = np.unique(key[order], axis=0, return_index=True)
            idx = order[np.sort(first)]
            pts, times = pts[idx], times[idx]
        self._store, self._store_t = pts, times
        return pts.copy()

    def _survivors(self) -> np.ndarray:
        """Queue points with more than ``min_support`` points of other frames nearby."""
        frames = [f for _, f in self._frames]
        if len(frames) < 2:
            return np.zeros((0, 2))
        allpts = np.vstack(frames) if any(f.shape[0] for f in frames) else np.zeros((0, 2))
        if allpts.shape[0] == 0:
            return allpts
        # a point survives if its (min_support + 1)-th nearest point of the other frames lies
        # within the radius: a k-NN query, cheap even inside dense clusters
        k_need = self.min_support + 1
        keep = []
        for k, f in enumerate(frames):
            if f.shape[0] == 0:
                continue
            others = [g for j, g in enumerate(frames) if j != k and g.shape[0]]
            if not others:
                continue
            other = np.vstack(others)
            if other.shape[0] < k_need:
                continue
            d, _ = cKDTree(other).query(f, k=k_need, distance_upper_bound=self.support_radius_m)
            d = d.reshape(f.shape[0], k_need)
            keep.append(f[np.isfinite(d[:, -1])])
        return np.vstack(keep) if keep else np.zeros((0, 2))
