"""Point-wise change-detection metrics over live points: IoU, precision, recall."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lasersam.crop import project_onto_polyline


def _bool(name: str, a: NDArray, n: int | None) -> NDArray[np.bool_]:
    arr = np.asarray(a)
    if arr.ndim != 1 or (n is not None and len(arr) != n):
        raise ValueError(f"{name} must be a 1-D array of length {n}, got shape {arr.shape}")
    return arr.astype(bool)


def _ratios(tp: int, fp: int, fn: int) -> dict[str, float]:
    """IoU, precision, recall; a ratio with a zero denominator is 1.0 if nothing was missed."""
    def r(num: int, den: int) -> float:
        return num / den if den else 1.0

    return {"iou": r(tp, tp + fp + fn), "precision": r(tp, tp + fp), "recall": r(tp, tp + fn)}


def pointwise_metrics(
    pred: NDArray, truth: NDArray, valid: NDArray | None = None
) -> dict[str, float]:
    """Point-wise scores of a change prediction.

    Args:
        pred: (N,) bool predicted changed.
        truth: (N,) bool ground-truth changed.
        valid: (N,) bool points that count (e.g. in the camera view); default all.

    Returns:
        dict with int counts ``tp``, ``fp``, ``fn`` and ``iou`` = tp / (tp + fp + fn),
        ``precision`` = tp / (tp + fp), ``recall`` = tp / (tp + fn); an empty denominator
        gives 1.0 (nothing to find and nothing wrongly found).
    """
    p = _bool("pred", pred, None)
    t = _bool("truth", truth, len(p))
    v = np.ones(len(p), bool) if valid is None else _bool("valid", valid, len(p))
    tp = int(np.count_nonzero(p & t & v))
    fp = int(np.count_nonzero(p & ~t & v))
    fn = int(np.count_nonzero(~p & t & v))
    return {"tp": tp, "fp": fp, "fn": fn, **_ratios(tp, fp, fn)}


def corridor_mask(
    points_xy: NDArray,
    path_xy: NDArray,
    half_width_m: float,
    horizon_m: float,
    robot_xy: NDArray | None = None,
) -> NDArray[np.bool_]:
    """(N,) bool: points in the corridor, up to the horizon ahead of the robot.

    A point counts when it lies within ``half_width_m`` [m] of the path and its projection
    is within ``horizon_m`` [m] of arc length ahead of the robot's projection (default: the
    path start).

    ``points_xy`` (N, 2) and ``path_xy`` (M, 2) [m] must be in the same frame.
    """
    if half_width_m <= 0 or horizon_m <= 0:
        raise ValueError("half_width_m and horizon_m must be > 0")
    pts = np.asarray(points_xy, np.float64)
    if len(pts) == 0:
        return np.zeros(0, bool)
    s, lat, _ = project_onto_polyline(pts[:, :2], path_xy)
    s_r = 0.0
    if robot_xy is not None:
        s_r = float(project_onto_polyline(np.reshape(robot_xy, (1, 2)), path_xy)[0][0])
    return (lat <= half_width_m) & (s >= s_r) & (s <= s_r + horizon_m)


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
        return {"tp": tp, "fp": fp, "fn": fn, "frames": len(self.frames), **_ratios(tp, fp, fn)}

    def mean_per_frame(self) -> dict[str, float]:
        """Unweighted mean of the per-frame IoU, precision and recall (NaN if no frames)."""
        if not self.frames:
            return {"iou": float("nan"), "precision": float("nan"), "recall": float("nan")}
        return {k: float(np.mean([f[k] for f in self.frames]))
                for k in ("iou", "precision", "recall")}
