"""Visibility (free-space) evidence of change: where the map says a live ray should have ended.

The 3D nearest-neighbour difference misses objects lower than its threshold (a 0.3 m cone's
points lie within 0.3 m of the map's ground) and cannot see what is *gone*. Along a LiDAR ray
the map predicts more: the ray should travel through known free space until it reaches the
map's first surface. Both clouds are binned into one angular grid around the live sensor
(azimuth x elevation, ``bin_deg`` per cell); each cell keeps its nearest range (a z-buffer).

* **Short returns (new matter).** A live return at range ``r`` is *short* when the map's
  predicted range in its cell, taken as the minimum over a window of neighbouring cells
  (``window_az`` x ``window_el``, so an angular pose error or a grazing ground surface cannot
  make the prediction too long), exceeds ``r`` by more than ``max(margin_m, rel_margin * r)``,
  and the return does not lie on a map surface (nearest map point farther than
  ``surface_m``, i.e. not merely map ground seen at a slightly different angle). A cell the map
  never reached predicts nothing (unknown space is no evidence).
* **See-through (removed matter).** A map point at range ``r_m`` is *seen through* when the
  live returns around its cell (the window, at least half of its cells holding a return) all
  lie beyond ``r_m + max(margin_m, rel_margin * r_m)`` (the live rays passed where the map had
  a surface), and no live point lies within ``surface_m`` of it. Cells without a live return
  (sky, dropouts) say nothing. Live returns behind such a surface are *revealed*: matter the
  removed object used to hide from the teach, which the map never held but which is not new.

A told pose covariance (``VisibilityConfig.pose_cov_m2``) widens ``margin_m`` ray by ray, by its
standard deviation along the ray (:meth:`~lasersam.config.VisibilityConfig.margin`).

Frames: every input is in the live sensor frame (x forward, y left, z up) [m].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lasersam.config import VisibilityConfig
from lasersam.detection import ChangeInstance
from lasersam.map_index import query_workers
from lasersam.parallel import beside

if TYPE_CHECKING:
    from lasersam.prompts import Diff3D

NO_RETURN_RANGE_M = 1.0e6  # the range a ray that returned nothing stands for [m]


@dataclass(frozen=True)
class Visibility:
    """Result of :func:`visibility_evidence`.

    Attributes:
        short: (N_live,) bool, live return well in front of the map's predicted surface.
        seen_through: (N_map,) bool, map point that live rays passed through.
        predicted_m: (N_live,) float32 map-predicted range per live point [m] (``inf`` where
            the map predicts nothing).
        revealed: (N_live,) bool, live return behind a seen-through map surface: what a
            removed object used to hide (old, unmapped matter, not new matter).
        passed_through: (N_map,) bool, the removed-object seeds when the caller gave the
            rays that returned nothing: like ``seen_through``, with a no-return ray counting as
            a return beyond every map point (it travelled past the sensor's range); None: the
            same as ``seen_through``.
    """

    short: NDArray[np.bool_]
    seen_through: NDArray[np.bool_]
    predicted_m: NDArray[np.float32]
    revealed: NDArray[np.bool_]
    passed_through: NDArray[np.bool_] | None = None


class _AngularGrid:
    """Azimuth x elevation cells of ``bin_rad`` covering given directions (sensor frame)."""

    def __init__(self, az: NDArray, el: NDArray, az_b: NDArray, el_b: NDArray,
                 bin_rad: float) -> None:
        """Cover the directions (az, el) and (az_b, el_b) [rad], two sets of N and M >= 1."""
        self.bin = bin_rad
        self.az0 = min(float(az.min()), float(az_b.min())) - 2 * bin_rad
        self.el0 = min(float(el.min()), float(el_b.min())) - 2 * bin_rad
        self.n_az = int((max(float(az.max()), float(az_b.max())) - self.az0) / bin_rad) + 3
        self.n_el = int((max(float(el.max()), float(el_b.max())) - self.el0) / bin_rad) + 3

    def contains(self, az: NDArray, el: NDArray) -> NDArray[np.bool_]:
        """(N,) bool: the direction falls inside the grid (not clipped to its border)."""
        ia = (az - self.az0) / self.bin
        ie = (el - self.el0) / self.bin
        return (ia >= 0) & (ia < self.n_az) & (ie >= 0) & (ie < self.n_el)

    def cells(self, az: NDArray, el: NDArray) -> NDArray[np.int64]:
        """Flat cell index (row = elevation, column = azimuth) per (float32) direction."""
        out = np.empty(len(az), np.int64)
        _cells(az, el, np.float32(self.az0), np.float32(self.el0), np.float32(1.0 / self.bin),
               self.n_az, self.n_el, out)
        return out

    def zbuffer(self, cell: NDArray[np.int64], r: NDArray) -> NDArray[np.float32]:
        """(n_el, n_az) nearest range per cell [m], ``inf`` where empty."""
        z = np.full(self.n_el * self.n_az, np.inf, np.float32)
        _cell_minimum(z, cell, r.astype(np.float32, copy=False))
        return z.reshape(self.n_el, self.n_az)


@numba.njit(cache=True, nogil=True)
def _cells(az, el, az0, el0, inv, n_az, n_el, out):  # pragma: no cover (compiled)
    for i in range(len(az)):
        ia = min(max(np.int64((az[i] - az0) * inv), 0), n_az - 1)
        ie = min(max(np.int64((el[i] - el0) * inv), 0), n_el - 1)
        out[i] = ie * n_az + ia


@numba.njit(cache=True, nogil=True)
def _cell_minimum(z, cell, r):  # pragma: no cover (compiled)
    for i in range(len(cell)):
        if r[i] < z[cell[i]]:
            z[cell[i]] = r[i]


@numba.njit(cache=True, nogil=True)
def _spherical_kernel(xyz, az, el, r):  # pragma: no cover (compiled)
    for i in range(xyz.shape[0]):
        x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        rho2 = x * x + y * y
        az[i] = np.arctan2(y, x)
        el[i] = np.arctan2(z, np.sqrt(rho2))
        r[i] = np.sqrt(rho2 + z * z)


def _spherical(xyz: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Azimuth, elevation [rad] and range [m] of (N, 3) sensor-frame points (float32)."""
    xyz = np.asarray(xyz, np.float32)
    az, el, r = (np.empty(len(xyz), np.float32) for _ in range(3))
    _spherical_kernel(xyz, az, el, r)
    return az, el, r


def _window_min(z: NDArray[np.float32], size: tuple[int, int]) -> NDArray[np.float32]:
    """Minimum over a (rows, cols) window, edges repeated.

    ``scipy.ndimage.minimum_filter(z, size, mode="nearest")`` as OpenCV's erosion: the same
    values (a minimum rounds nothing), several times faster.
    """
    return cv2.erode(z, np.ones(size, np.uint8), borderType=cv2.BORDER_REPLICATE)


def _window_half(occupied: NDArray[np.bool_], size: tuple[int, int]) -> NDArray[np.bool_]:
    """At least half of the (rows, cols) window's cells occupied, edges repeated.

    Counted exactly (OpenCV's unnormalised box filter; the window's cell count is odd, so
    "half" is ``2 * count > cells``), the decision ``uniform_filter(...) >= 0.5`` made.
    """
    count = cv2.boxFilter(occupied.astype(np.float32), -1, (size[1], size[0]), normalize=False,
                          borderType=cv2.BORDER_REPLICATE)
    return 2 * count > size[0] * size[1]


def visibility_evidence(
    live_xyz: NDArray,
    map_xyz: NDArray,
    settings: VisibilityConfig | None = None,
    map_distance: Callable[[NDArray], NDArray] | None = None,
    no_return_dirs: NDArray | None = None,
    map_on_worker: bool = True,
) -> Visibility:
    """Short live returns and seen-through map points (see the module docstring).

    Args:
        live_xyz: (N, 3) live points, sensor frame [m] (e.g. the ones in the camera view).
        map_xyz: (M, 3) map points in the same live sensor frame [m] (e.g. those in view).
        settings: thresholds; defaults if None.
        map_distance: ``f(points (K, 3), live frame) -> (K,)`` distance to the map [m] (any
            value > ``surface_m`` for "far"), when the caller has a map index; else a
            KD-tree over ``map_xyz`` is built here.
        no_return_dirs: (K, 3) directions (sensor frame) of rays that returned nothing within
            the sensor's range, or None; used for the removed-object seeds only
            (``passed_through``): a map point up to ``no_return_range_m`` away with nothing
            behind it but sky is seen through when the rays around it returned nothing (its
            own cell, or one beside it in azimuth, must hold a ray).
        map_on_worker: find the map points' directions on the worker thread
            (:func:`lasersam.parallel.beside`) while this one finds the live points'; False
            when the caller has already given the worker other work (the map's would wait
            behind it), so both are found here. The results are the same.

    Returns:
        A :class:`Visibility` over these points.
    """
    s = settings or VisibilityConfig()
    # float32: angles to ~1e-7 rad and ranges to ~1e-5 m are far finer than any cell/margin
    live = np.asarray(live_xyz, np.float32).reshape(-1, 3)
    mp = np.asarray(map_xyz, np.float32).reshape(-1, 3)
    n, m = len(live), len(mp)
    short = np.zeros(n, bool)
    through = np.zeros(m, bool)
    if n == 0 or m == 0:
        return Visibility(short, through, np.full(n, np.inf, np.float32), np.zeros(n, bool))
    pending = beside(_spherical, mp) if map_on_worker else None  # the map's on the worker
    az_l, el_l, r_l = _spherical(live)
    az_m, el_m, r_m = _spherical(mp) if pending is None else pending.result()
    grid = _AngularGrid(az_l, el_l, az_m, el_m, float(np.deg2rad(s.bin_deg)))
    size = (2 * s.window_el + 1, 2 * s.window_az + 1)
    cell_l = grid.cells(az_l, el_l)
    cell_m = grid.cells(az_m, el_m)

    # short returns: in front of the nearest map surface anywhere in the window
    pred = _window_min(grid.zbuffer(cell_m, r_m), size).reshape(-1)
    predicted = pred[cell_l]
    cand = np.flatnonzero(np.isfinite(predicted) & (r_l < predicted - s.margin(r_l, live)))
    if len(cand):
        if map_distance is None:
            d = cKDTree(mp).query(live[cand], distance_upper_bound=s.surface_m,
                                  workers=query_workers(len(cand)))[0]
        else:
            d = np.asarray(map_distance(live[cand]), np.float64)
        short[cand[d > s.surface_m]] = True

    # see-through: the live returns around the map point's cell all lie well beyond it; a
    # window needs live returns in at least half its cells (empty cells say nothing)
    live_near = grid.zbuffer(cell_l, r_l)
    live_min = _window_min(live_near, size).reshape(-1)
    support = _window_half(np.isfinite(live_near), size).reshape(-1)
    lm = live_min[cell_m]
    cand = np.flatnonzero(support[cell_m] & np.isfinite(lm) & (lm > r_m + s.margin(r_m, mp)))
    if len(cand):
        d = cKDTree(live).query(mp[cand], distance_upper_bound=s.surface_m,
                                workers=query_workers(len(cand)))[0]
        through[cand[~np.isfinite(d)]] = True
    passed = None
    if no_return_dirs is not None and len(no_return_dirs):
        nr = np.asarray(no_return_dirs, np.float32).reshape(-1, 3)
        az_n, el_n, _ = _spherical(nr)
        inside = grid.contains(az_n, el_n)
        beyond = live_near.copy().reshape(-1)
        cell_n = grid.cells(az_n[inside], el_n[inside])
        beyond[cell_n[~np.isfinite(beyond[cell_n])]] = NO_RETURN_RANGE_M
        beyond = beyond.reshape(live_near.shape)
        sup_n = _window_half(np.isfinite(beyond), size).reshape(-1)
        lm_n = _window_min(beyond, size).reshape(-1)[cell_m]
        # the map point's own cell (or one beside it in azimuth: columns can be coarser than
        # the cells) must hold a ray: just outside the LiDAR's vertical field of view there is
        # none, and the sky beside it would say nothing about the point
        ray = cv2.dilate(np.isfinite(beyond).view(np.uint8), np.ones((1, 3), np.uint8),
                         borderType=cv2.BORDER_REPLICATE).reshape(-1).view(bool)
        passed = through.copy()
        cand = np.flatnonzero(~through & ray[cell_m] & sup_n[cell_m]
                              & (r_m <= s.no_return_range_m)
                              & np.isfinite(lm_n) & (lm_n > r_m + s.margin(r_m, mp)))
        if len(cand):
            d = cKDTree(live).query(mp[cand], distance_upper_bound=s.surface_m,
                                    workers=query_workers(len(cand)))[0]
            passed[cand[~np.isfinite(d)]] = True
    revealed = np.zeros(n, bool)
    if through.any():  # behind a surface that is gone (the window's nearest such surface)
        gone = _window_min(grid.zbuffer(cell_m[through], r_m[through]), size).reshape(-1)[cell_l]
        revealed = np.isfinite(gone) & (r_l > gone + s.margin(gone, live))
    return Visibility(short, through, predicted.astype(np.float32), revealed, passed)


def grow_unseen(seeds: NDArray[np.int64], map_xyz: NDArray, map_tree: cKDTree,
                live_tree: cKDTree | None, radius_m: float, surface_m: float, steps: int,
                ground_m: float = 0.0) -> NDArray[np.int64]:
    """``seeds`` grown ``steps`` times by ``radius_m`` through unseen map points.

    Unseen: no live point within ``surface_m`` (flood fill, breadth first). Returns the sorted
    unique map indices.
    """
    have = np.unique(seeds).astype(np.int64)
    frontier = have
    for _ in range(steps):
        if not len(frontier):
            break
        near = np.unique(np.concatenate(map_tree.query_ball_point(map_xyz[frontier], radius_m))
                         ).astype(np.int64)
        near = np.setdiff1d(near, have, assume_unique=True)
        if live_tree is not None and len(near):
            d, _ = live_tree.query(map_xyz[near], distance_upper_bound=surface_m)
            near = near[~np.isfinite(d)]
        if ground_m > 0 and len(near):  # not into the ground: keep points above the local floor
            nb = map_tree.query_ball_point(map_xyz[near], radius_m)
            floor = np.array([map_xyz[i, 2].min() for i in nb])
            near = near[map_xyz[near, 2] - floor > ground_m]
        have = np.union1d(have, near)
        frontier = near
    return have


def keep_3d_evidence(diff: Diff3D, vis: Visibility, changed: NDArray[np.bool_],
                      inst: list[ChangeInstance], min_short_fraction: float) -> None:
    """Never less than the 3D evidence: mark components of mostly short returns changed.

    A component whose rays ended in front of the map's surfaces (short returns) is new matter
    (one in space the map never reached, e.g. behind a tree, predicts nothing and is left to
    the masks). Updates ``changed`` and ``inst`` in place.
    """
    for comp in diff.components:
        if np.mean(vis.short[comp]) < min_short_fraction:
            continue
        if np.mean(changed[comp]) < 0.5:
            inst.append(ChangeInstance(comp, off_map_fraction=1.0))
        changed[comp] = True
