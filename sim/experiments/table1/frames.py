"""The frames of Table I: poses of a repeat driven open-loop along the teach path.

The candidates are the poses of a repeat driven along the teach path at the target speed, one
per LiDAR period (every 0.1 m at 1 m/s), each interpolated between its two neighbouring teach
vertices (translation lerp, rotation slerp), so frames lie between vertices as repeat poses do.
Candidates where the vehicle would overlap a change are dropped (driving the teach path
open-loop goes through the changes that the closed loop avoids), and ``frames_per_scenario``
frames are taken evenly among the rest (0: all of them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from sim.config import Scenario
from sim.experiments.table1.methods import EvaluationError
from sim.teach.record import TeachRecord

ClearFn = Callable[[np.ndarray, float], bool]  # (T_world_vehicle (4,4), time [s]) -> clear?


def select_evenly(m: int, n: int) -> np.ndarray:
    """Indices of ``n`` items spread evenly over ``m``: ``floor(m (i + 1/2) / n)``, i < n.

    The midpoints of n equal bins; all ``m`` indices when ``n >= m``.
    """
    if n < 1:
        raise EvaluationError(f"need at least one frame, got {n}")
    if n >= m:
        return np.arange(m)
    return np.floor(m * (np.arange(n) + 0.5) / n).astype(np.int64)


def poses_along(vertex_poses: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses (n,4,4) at arc lengths ``s`` (n,) [m] along a chain of vertex poses (K,4,4).

    Arc length is measured on the vertices' xy positions; each pose interpolates its two
    neighbouring vertices (translation lerp, rotation slerp). ``s`` outside [0, L] is clipped.
    """
    V = np.asarray(vertex_poses, np.float64)
    if V.ndim != 3 or V.shape[1:] != (4, 4) or len(V) < 2:
        raise EvaluationError(f"need >= 2 vertex poses (K,4,4), got shape {V.shape}")
    seg = np.linalg.norm(np.diff(V[:, :2, 3], axis=0), axis=1)
    s_v = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])  # drop repeated vertices (zero-length steps)
    V, s_v = V[keep], s_v[keep]
    if len(V) < 2:
        raise EvaluationError("the teach vertices do not move: no path to evaluate along")
    q = np.clip(np.asarray(s, np.float64).reshape(-1), 0.0, s_v[-1])
    out = np.zeros((len(q), 4, 4))
    out[:, 3, 3] = 1.0
    for d in range(3):
        out[:, d, 3] = np.interp(q, s_v, V[:, d, 3])
    out[:, :3, :3] = Slerp(s_v, Rotation.from_matrix(V[:, :3, :3]))(q).as_matrix()
    return out


@dataclass(frozen=True)
class EvalFrame:
    """One open-loop frame of the repeat.

    ``T_world_vehicle`` (4,4) float64 is the vehicle pose at arc length ``s`` [m] of the teach
    path, ``time`` [s] the sim time when the repeat reaches it, ``vertex`` the nearest teach
    vertex (its submap is the map of this frame).
    """

    index: int
    s: float
    time: float
    T_world_vehicle: np.ndarray
    vertex: int


def make_frames(
    teach: TeachRecord,
    scenario: Scenario,
    frames_per_scenario: int,
    is_clear: ClearFn | None = None,
) -> list[EvalFrame]:
    """Frames along the teach path of ``teach``.

    Candidates are the poses of a repeat driven along the teach path at the target speed, one
    per LiDAR period (``s = step (j + 1/2)``, ``step = speed / rate``). Candidates for which
    ``is_clear(T_world_vehicle, t)`` is False (the open-loop pass would drive through a change
    that the closed loop avoids) are dropped; ``frames_per_scenario`` frames are then taken
    evenly among the rest (all of them if 0).
    """
    V = teach.vertex_poses
    if len(V) < 2:
        raise EvaluationError(f"teach record of {scenario.name} has {len(V)} vertices (need 2)")
    length = float(np.linalg.norm(np.diff(V[:, :2, 3], axis=0), axis=1).sum())
    speed = float(scenario.planner.target_speed_mps)
    step = speed / float(scenario.lidar.rate_hz)
    s = np.arange(0.5 * step, length, step)
    poses = poses_along(V, s)
    times = s / speed
    ok = np.array(
        [is_clear is None or is_clear(P, float(t)) for P, t in zip(poses, times, strict=True)]
    )
    cand = np.flatnonzero(ok)
    if not len(cand):
        raise EvaluationError(f"{scenario.name}: no frame along the teach path is clear")
    if frames_per_scenario:
        cand = cand[select_evenly(len(cand), frames_per_scenario)]
    return [
        EvalFrame(n, float(s[j]), float(times[j]), poses[j], teach.nearest_vertex(poses[j][:2, 3]))
        for n, j in enumerate(cand)
    ]
