"""Obstacle memory of changed points (map frame, time-stamped), after vtr3's costmap queue.

* A queue of the last ``n_frames`` detections (each an ``(M, 2)`` array with its time).
* Persistence: a point of one frame survives if more than ``min_support`` points of the *other*
  frames lie within ``support_radius_m`` of it (one-frame false positives die out; with a
  single frame in the queue nothing survives yet).
* Blind-spot persistence: surviving points are also kept in a store; a stored point that is
  within ``blind_radius_m`` of the vehicle (where the LiDAR can no longer see it) stays an
  obstacle for up to ``blind_max_age_s`` after it was last confirmed, even when the queue no
  longer supports it.
* Tall objects are not stored (``blind_height_m``): a point with a point of its own frame
  higher than ``blind_height_m`` above the vehicle's ground within ``support_radius_m`` belongs to
  something the LiDAR still sees beside the vehicle (a standing person, a sign), so the queue
  keeps it while it is there, and a walking pedestrian's trail does not outlive it. Points the
  caller marks as moving (:meth:`ObstacleMemory.add`) are not stored either: close to the
  vehicle a pedestrian's head is out of view, and its legs alone are low.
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

TALL_NEIGHBOURS = 16  # neighbours whose height decides whether a memory point is tall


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
        blind_height_m: points of cells reaching higher than this above the vehicle's ground
            are not stored in the blind spot [m] (only with heights, see :meth:`add`).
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
        blind_height_m: float = math.inf,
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
        self.blind_height_m = float(blind_height_m)
        # (time, points (M, 2), tall (M,) bool) per queued detection
        self._frames: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=self.n_frames)
        self._store = np.zeros((0, 2))  # persisted points, map frame [m]
        self._store_t = np.zeros(0)  # time each was last confirmed [s]

    def add(
        self,
        points_xy: np.ndarray,
        t: float,
        robot_xy: np.ndarray | tuple[float, float],
        heights_m: np.ndarray | None = None,
        moving: np.ndarray | None = None,
    ) -> None:
        """Queue one detection.

        Args:
            points_xy: ``(M, 2)`` changed points, map frame [m] (M may be 0: a frame with no
                detections still counts in the queue).
            t: detection time [s]; must not go backwards.
            robot_xy: vehicle position at detection, map frame [m].
            heights_m: ``(M,)`` height of each point above the vehicle's ground [m], or None
                (no point counts as tall).
            moving: ``(M,)`` bool, points of an object seen moving (a walking pedestrian whose
                top the LiDAR no longer sees beside the vehicle): kept out of the blind-spot
                store like tall ones, or None (none).
        """
        pts = _check_points(points_xy, "points_xy")
        tall = np.zeros(len(pts), bool)
        if heights_m is not None and len(pts):
            h = np.asarray(heights_m, np.float64).reshape(-1)
            if h.shape != (len(pts),) or not np.all(np.isfinite(h)):
                raise PlannerInputError(f"heights_m must be {len(pts)} finite numbers")
            if math.isfinite(self.blind_height_m):
                # tall: a point of this frame within support_radius_m reaches above the limit
                # (the TALL_NEIGHBOURS nearest suffice: a person's column is dense)
                k = min(TALL_NEIGHBOURS, len(pts))
                _, nb = cKDTree(pts).query(pts, k=k, distance_upper_bound=self.support_radius_m)
                nb = np.asarray(nb).reshape(len(pts), k)
                top = np.r_[h, -np.inf][np.minimum(nb, len(pts))].max(axis=1)
                tall = top > self.blind_height_m
        if moving is not None and len(pts):
            mv = np.asarray(moving, bool).reshape(-1)
            if mv.shape != (len(pts),):
                raise PlannerInputError(f"moving must be {len(pts)} booleans, got {mv.shape}")
            tall = tall | mv
        _check_xy(robot_xy)
        if not math.isfinite(t):
            raise PlannerInputError(f"t must be finite, got {t}")
        if self._frames and t < self._frames[-1][0]:
            raise PlannerInputError(f"t went backwards: {t} < {self._frames[-1][0]}")
        self._frames.append((float(t), pts, tall))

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
        for t_f, pts, tall in self._frames:
            keep = outside(pts)
            dropped += int((~keep).sum())
            frames.append((t_f, pts[keep], tall[keep]))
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
        survivors, tall = self._survivors()
        # blind-spot store: keep old points near the vehicle, refresh the confirmed ones (not
        # those of tall objects: the LiDAR still sees them)
        if self._store.shape[0]:
            near = np.linalg.norm(self._store - rxy, axis=1) <= self.blind_radius_m
            young = (t - self._store_t) <= self.blind_max_age_s
            keep = near & young
            old, old_t = self._store[keep], self._store_t[keep]
        else:
            old, old_t = np.zeros((0, 2)), np.zeros(0)
        low = survivors[~tall]
        pts = np.vstack([low, old])
        times = np.concatenate([np.full(low.shape[0], float(t)), old_t])
        if pts.shape[0]:
            # one point per voxel, the most recently confirmed
            key = np.floor(pts / self.voxel_m).astype(np.int64)
            order = np.argsort(-times, kind="stable")
            _, first = np.unique(key[order], axis=0, return_index=True)
            idx = order[np.sort(first)]
            pts, times = pts[idx], times[idx]
        self._store, self._store_t = pts, times
        return np.vstack([survivors[tall], pts])

    def _survivors(self) -> tuple[np.ndarray, np.ndarray]:
        """Queue points with more than ``min_support`` points of other frames nearby.

        Returns the points (K, 2) and which of them are tall (K,).
        """
        frames = [(f, tall) for _, f, tall in self._frames]
        none = (np.zeros((0, 2)), np.zeros(0, bool))
        if len(frames) < 2 or not any(f.shape[0] for f, _ in frames):
            return none
        # a point survives if its (min_support + 1)-th nearest point of the other frames lies
        # within the radius: a k-NN query, cheap even inside dense clusters
        k_need = self.min_support + 1
        keep, keep_tall = [], []
        for k, (f, tall) in enumerate(frames):
            if f.shape[0] == 0:
                continue
            others = [g for j, (g, _) in enumerate(frames) if j != k and g.shape[0]]
            if not others:
                continue
            other = np.vstack(others)
            if other.shape[0] < k_need:
                continue
            d, _ = cKDTree(other).query(f, k=k_need, distance_upper_bound=self.support_radius_m)
            d = d.reshape(f.shape[0], k_need)
            ok = np.isfinite(d[:, -1])
            keep.append(f[ok])
            keep_tall.append(tall[ok])
        if not keep:
            return none
        return np.vstack(keep), np.concatenate(keep_tall)
