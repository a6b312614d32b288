"""What every ray caster shares: hits, firing-time groups, input checks, the agreement test."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.world.types import GeomLabels, Mover


class RaycastError(ValueError):
    """Bad input to the ray casters (shapes, unsupported geoms, inconsistent labels)."""


@dataclass
class RayHits:
    """Result of casting N rays.

    distance: (N,) float64 [m] along the unit ray direction, ``inf`` where nothing was hit within
    the range; geom: (N,) int32 MuJoCo geom id, -1 on a miss; normal: (N,3) float32 unit surface
    normal, world frame (zero on a miss; sign as the surface defines it, not flipped to the ray).
    """

    distance: np.ndarray
    geom: np.ndarray
    normal: np.ndarray


@dataclass
class TimeGroups:
    """Rays grouped by firing time: ``times`` (K,) float64 [s] and ``index`` (N,) int in [0, K).

    Lets a caster evaluate each mover's pose K times instead of N times (a LiDAR has K = columns).
    ``origins`` (K,3), if given, promises that every ray of group k starts at ``origins[k]``
    (a LiDAR column), which makes culling rays against movers cheaper. Without it,
    ``near_origins`` (K,3), if given, says where group k's rays start to within a few
    millimetres (a moving LiDAR's columns): a caster may use it to skip rays that point away
    from a mover before its exact test.
    """

    times: np.ndarray
    index: np.ndarray
    origins: np.ndarray | None = None
    near_origins: np.ndarray | None = None

    @classmethod
    def from_times(cls, times: np.ndarray | float, n: int) -> TimeGroups:
        """Group ``times`` (scalar or (n,)) [s]."""
        t = np.asarray(times, dtype=np.float64)
        if t.ndim == 0:
            return cls(t.reshape(1), np.zeros(n, np.intp))
        if t.shape != (n,):
            raise RaycastError(f"times must be a scalar or shape ({n},), got {t.shape}")
        u, inv = np.unique(t, return_inverse=True)
        return cls(u, inv.reshape(-1))


def check_rays(origins: np.ndarray, dirs: np.ndarray, unit_dirs: bool = False,
                dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    o = np.ascontiguousarray(origins, dtype=dtype)
    d = np.ascontiguousarray(dirs, dtype=dtype)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise RaycastError(f"origins and dirs must both be (N,3), got {o.shape} and {d.shape}")
    if unit_dirs:  # caller guarantees unit directions (the LiDAR's hot path)
        return o, d
    ln = np.linalg.norm(d, axis=1)
    if np.any(ln < 1e-12) or not np.all(np.isfinite(ln)):
        raise RaycastError("dirs contain zero or non-finite vectors")
    return o, (d / ln[:, None]).astype(dtype)


def split_geoms(
    model: mujoco.MjModel, labels: GeomLabels, movers: Sequence[Mover],
    geom_ids: Sequence[int] | np.ndarray | None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Static geom ids and per-mover geom ids among the LiDAR-visible geoms."""
    if len(labels.lidar_visible) != model.ngeom:
        raise RaycastError(f"labels cover {len(labels.lidar_visible)} geoms, model has "
                           f"{model.ngeom}")
    ids = (np.flatnonzero(labels.lidar_visible) if geom_ids is None
           else np.asarray(geom_ids, dtype=np.int64))
    mover_sets = [np.intersect1d(np.asarray(m.geom_ids, dtype=np.int64), ids) for m in movers]
    on_mover = np.zeros(model.ngeom, bool)
    for s in mover_sets:
        on_mover[s] = True
    loose = ids[labels.moving[ids] & ~on_mover[ids]]
    if len(loose):
        raise RaycastError(f"geoms {loose.tolist()} are labelled moving but belong to no mover")
    return ids[~on_mover[ids]], mover_sets


def body_pose(data: mujoco.MjData, body_id: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body_id].reshape(3, 3)
    T[:3, 3] = data.xpos[body_id]
    return T


def agreement_mask(a: RayHits, b: RayHits, tol_m: float = 0.01) -> np.ndarray:
    """(N,) bool: both casters miss, or both hit within ``tol_m`` [m] of each other."""
    both_hit = (a.geom >= 0) & (b.geom >= 0)
    ok = (a.geom < 0) & (b.geom < 0)
    ok[both_hit] = np.abs(a.distance[both_hit] - b.distance[both_hit]) <= tol_m
    return ok
