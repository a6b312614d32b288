"""Point-wise change-detection metrics over live points: IoU, precision, recall."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lasersam.crop import project_onto_polyline


def _bool(name: str, a: NDArray, n: int | None) -> NDArray[np.bool_]:
    arr = np.asarray(a)
    if arr.ndim != 1 or (n is not None and len(arr) != n):
        raise ValueError(f"{name} must be a 1-D array of length {n}, got shape {arr.shape}")
    return arr.astype(bool)


def scores(tp: int, fp: int, fn: int) -> dict[str, float | None]:
    """IoU, precision and recall from confusion counts: the one definition in the project.

    ``iou`` = tp / (tp + fp + fn), ``precision`` = tp / (tp + fp), ``recall`` = tp / (tp + fn);
    a ratio whose denominator is 0 is undefined and given as ``None`` (JSON ``null``), never
    as 0 or 1: nothing to find and nothing found is no evidence either way.
    """
    def r(num: int, den: int) -> float | None:
        return num / den if den else None

    return {"iou": r(tp, tp + fp + fn), "precision": r(tp, tp + fp), "recall": r(tp, tp + fn)}


def confusion(pred: NDArray, truth: NDArray, valid: NDArray | None = None) -> tuple[int, int, int]:
    """(tp, fp, fn) of ``pred`` against ``truth`` over the ``valid`` points ((N,) bool each)."""
    p = _bool("pred", pred, None)
    t = _bool("truth", truth, len(p))
    if valid is not None:
        v = _bool("valid", valid, len(p))
        p, t = p & v, t & v
    return (int(np.count_nonzero(p & t)), int(np.count_nonzero(p & ~t)),
            int(np.count_nonzero(~p & t)))


def pointwise_metrics(
    pred: NDArray, truth: NDArray, valid: NDArray | None = None
) -> dict[str, Any]:
    """Point-wise scores of a change prediction.

    Args:
        pred: (N,) bool predicted changed.
        truth: (N,) bool ground-truth changed.
        valid: (N,) bool points that count (e.g. in the camera view); default all.

    Returns:
        dict with int counts ``tp``, ``fp``, ``fn`` and the :func:`scores` (``None`` where a
        denominator is 0).
    """
    tp, fp, fn = confusion(pred, truth, valid)
    return {"tp": tp, "fp": fp, "fn": fn, **scores(tp, fp, fn)}


class Corridor:
    """The scoring corridor around a taught path: the one definition in the project.

    A point is in the corridor when its horizontal distance to the path is at most
    ``half_width_m`` and its projection onto the path lies between the robot's projection and
    ``horizon_m`` of arc length ahead of it. Only the part of the path near the robot (from
    ``half_width_m + 1`` m behind it to ``half_width_m + 1`` m past the horizon) is considered,
    so a route that passes near itself does not score points against its other pass.

    Args:
        path_xy: (M, 2) path vertices [m], M >= 2, the frame of the points to test.
        half_width_m: corridor half-width [m] (the planner's ``q_max``).
        horizon_m: arc length ahead of the robot [m] (the planning window).
        sample_m: spacing of the path samples of the KD-tree pre-filter [m].
    """

    def __init__(self, path_xy: NDArray, half_width_m: float, horizon_m: float,
                 sample_m: float = 0.1) -> None:
        if not (half_width_m > 0 and horizon_m > 0 and sample_m > 0):
            raise ValueError("half_width_m, horizon_m and sample_m must be > 0")
        path = np.asarray(path_xy, np.float64)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ValueError(f"path_xy must have shape (M >= 2, 2), got {path.shape}")
        self.path_xy = path
        self.half_width_m = float(half_width_m)
        self.horizon_m = float(horizon_m)
        self.sample_m = float(sample_m)
        self.vertex_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0),
                                                                         axis=1))])
        self.length_m = float(self.vertex_s[-1])
        self._s_dense = np.arange(0.0, self.length_m + sample_m, sample_m)
        self._dense = np.stack([np.interp(self._s_dense, self.vertex_s, path[:, 0]),
                                np.interp(self._s_dense, self.vertex_s, path[:, 1])], 1)

    def robot_s(self, robot_xy: NDArray) -> float:
        """Arc length [m] of the robot's projection onto the whole path."""
        return float(project_onto_polyline(np.reshape(robot_xy, (1, 2)), self.path_xy)[0][0])

    def mask(self, points_xy: NDArray, robot_xy: NDArray | None = None,
             robot_s: float | None = None) -> NDArray[np.bool_]:
        """(N,) bool: which of ``points_xy`` (N, 2) [m] lie in the corridor.

        The robot is at arc length ``robot_s`` [m] when given (a caller that tracks it along
        the path), else at the projection of ``robot_xy``, else at the path start.
        """
        pts = np.asarray(points_xy, np.float64)
        if pts.ndim != 2 or pts.shape[1] < 2:
            raise ValueError(f"points_xy must have shape (N, 2), got {pts.shape}")
        out = np.zeros(len(pts), bool)
        if not len(pts):
            return out
        if robot_s is None:
            robot_s = 0.0 if robot_xy is None else self.robot_s(robot_xy)
        hw, margin = self.half_width_m, self.half_width_m + 1.0
        lo = max(int(np.searchsorted(self.vertex_s, robot_s - margin, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(self.vertex_s, robot_s + self.horizon_m + margin,
                                     side="left")) + 1, len(self.vertex_s))
        if hi - lo < 2:
            lo, hi = len(self.vertex_s) - 2, len(self.vertex_s)
        # pre-filter: near a dense sample of the window (exact test only for those); a tree
        # per call over the window's samples (a few hundred), not the whole path's nearest
        # sample, which may lie on another pass of the route
        ds = (self._s_dense >= self.vertex_s[lo]) & (self._s_dense <= self.vertex_s[hi - 1])
        d, _ = cKDTree(self._dense[ds]).query(pts[:, :2], distance_upper_bound=hw + self.sample_m)
        cand = np.flatnonzero(np.isfinite(d))
        if not len(cand):
            return out
        s, lat, _ = project_onto_polyline(pts[cand, :2], self.path_xy[lo:hi])
        s = s + self.vertex_s[lo]
        out[cand] = (lat <= hw) & (s >= robot_s) & (s <= robot_s + self.horizon_m)
        return out


def corridor_mask(
    points_xy: NDArray,
    path_xy: NDArray,
    half_width_m: float,
    horizon_m: float,
    robot_xy: NDArray | None = None,
) -> NDArray[np.bool_]:
    """(N,) bool: points in the :class:`Corridor` of ``path_xy`` (a one-off; see the class)."""
    return Corridor(path_xy, half_width_m, horizon_m).mask(points_xy, robot_xy=robot_xy)


@dataclass
class MetricsAccumulator:
    """Per-frame and pooled metrics: pooled sums tp/fp/fn over frames before the ratios."""

    frames: list[dict[str, float]] = field(default_factory=list)

    def add(self, pred: NDArray, truth: NDArray, valid: NDArray | None = None) -> dict:
        """Score one frame, store it and return its metrics."""
        m = pointwise_metrics(pred, truth, valid)
        self.frames.append(m)
        return m

    def pooled(self) -> dict[str, float]:
        """Metrics of all frames' points pooled together (tp, fp, fn summed)."""
        tp = int(sum(f["tp"] for f in self.frames))
        fp = int(sum(f["fp"] for f in self.frames))
        fn = int(sum(f["fn"] for f in self.frames))
        return {"tp": tp, "fp": fp, "fn": fn, "frames": len(self.frames), **scores(tp, fp, fn)}

    def mean_per_frame(self) -> dict[str, float]:
        """Unweighted mean of the per-frame IoU, precision and recall.

        Each is averaged over the frames where it is defined (``None`` if in none).
        """
        out: dict[str, float | None] = {}
        for k in ("iou", "precision", "recall"):
            vals = [f[k] for f in self.frames if f[k] is not None]
            out[k] = float(np.mean(vals)) if vals else None
        return out
