"""Evidence over whole clouds: the visibility test on the in-view points, and removed objects.

The steps of :class:`lasersam.change.LaserSAM` that turn the array-level tests of
:mod:`lasersam.visibility` into per-point answers over the live and map clouds: which live
points are short returns, which map points the live rays passed through, and which map points
belong to an object that is gone (seen-through points grown through the map points no live
point lies near). Frames as in :mod:`lasersam.change`: live sensor frame, map frame,
``T_map_live`` between them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lasersam.config import LaserSAMConfig
from lasersam.detection import ChangeInstance
from lasersam.map_index import MapIndex
from lasersam.prompts import connected_point_components
from lasersam.types import PointCloud, invert_pose, transform_points
from lasersam.views import VirtualView
from lasersam.visibility import Visibility, grow_unseen, visibility_evidence


def cloud_visibility(cfg: LaserSAMConfig, live_cloud: PointCloud, map_cloud: PointCloud,
                     live: VirtualView, mview: VirtualView, T_map_live: NDArray,
                     index: MapIndex, no_return_dirs: NDArray | None = None,
                     worker_free: bool = True) -> Visibility:
    """Visibility evidence over the in-view points of both clouds (live sensor frame).

    A :class:`Visibility` whose arrays span the whole live and map clouds; ``worker_free``
    False: the worker is busy, so the map's directions are found on this thread.
    """
    lsel = np.flatnonzero(live.in_view & (live.point_depth <= cfg.max_diff_depth_m))
    msel = np.flatnonzero(mview.in_view & (mview.point_depth <= cfg.max_diff_depth_m))
    T_live_map = invert_pose(T_map_live)
    surface = cfg.visibility.surface_m

    def map_distance(p: NDArray) -> NDArray:
        return index.distance(transform_points(T_map_live, p), bound_m=surface)

    # float32 (what the evidence works in), from the cloud's cached (3, N) float32 copy
    R32, t32 = T_live_map[:3, :3].astype(np.float32), T_live_map[:3, 3].astype(np.float32)
    map_live = (R32 @ np.take(map_cloud.xyz32_t, msel, axis=1)).T
    map_live += t32
    sub = visibility_evidence(live_cloud.xyz[lsel], map_live,
                              cfg.visibility, map_distance if index.n else None,
                              no_return_dirs if cfg.visibility.removed else None,
                              map_on_worker=worker_free)
    short = np.zeros(len(live_cloud), bool)
    short[lsel] = sub.short
    through = np.zeros(len(map_cloud), bool)
    through[msel] = sub.seen_through
    predicted = np.full(len(live_cloud), np.inf, np.float32)
    predicted[lsel] = sub.predicted_m
    revealed = np.zeros(len(live_cloud), bool)
    revealed[lsel] = sub.revealed
    passed = None
    if sub.passed_through is not None:
        passed = np.zeros(len(map_cloud), bool)
        passed[msel] = sub.passed_through
    return Visibility(short, through, predicted, revealed, passed)


def removed_objects(cfg: LaserSAMConfig, vis: Visibility | None, map_cloud: PointCloud,
                    live_cloud: PointCloud, T_map_live: NDArray, index: MapIndex
                    ) -> tuple[NDArray[np.bool_], list[ChangeInstance]]:
    """Map points of removed objects.

    Seen-through map points are grouped into connected components; each component grows,
    in steps of ``cluster_radius_m`` up to ``visibility.removed_grow_m``, through the map
    points that no live point lies near (within ``visibility.surface_m``): the parts of the
    object whose rays cannot tell (its base against the ground behind it, its edges, its
    top against the sky) but that the live scan does not show either.
    """
    removed = np.zeros(len(map_cloud), bool)
    seen = None if vis is None else (
        vis.seen_through if vis.passed_through is None else vis.passed_through)
    if seen is None or not cfg.visibility.removed or not seen.any():
        return removed, []
    cand = np.flatnonzero(seen)
    comps = connected_point_components(map_cloud.xyz[cand], cfg.cluster_radius_m,
                                       cfg.min_cluster_points)
    if not comps or not index.n:
        return removed, []
    mxyz = map_cloud.xyz
    seeds = np.concatenate([cand[c] for c in comps])
    pad = cfg.visibility.removed_grow_m + cfg.cluster_radius_m + cfg.visibility.surface_m
    lo, hi = mxyz[seeds].min(0) - pad, mxyz[seeds].max(0) + pad
    live_map = transform_points(T_map_live, live_cloud.xyz)
    near_live = live_map[np.all((live_map >= lo) & (live_map <= hi), axis=1)]
    live_tree = cKDTree(near_live) if len(near_live) else None
    steps = math.ceil(cfg.visibility.removed_grow_m / cfg.cluster_radius_m - 1e-9)
    inst = []
    for c in comps:
        pts = grow_unseen(cand[c], mxyz, index.tree, live_tree, cfg.cluster_radius_m,
                           cfg.visibility.surface_m, steps, cfg.visibility.removed_ground_m)
        removed[pts] = True
        inst.append(ChangeInstance(pts, off_map_fraction=1.0))
    return removed, inst
