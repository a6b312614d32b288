"""Point prompts for the segmenter: where to look for changes.

Prompt coordinates are integer pixels in (x, y) = (column, row) order, shape (k, 2) int64,
the order SAM's predictor expects.

Two strategies (paper, "Segmenting Regions of Interest"):

* pixel difference: the top-k local maxima of || rgb_live - rgb_map || at pixels holding a real
  live measurement, greedily, each pick suppressing a ``window x window`` square around it;
* 3D difference: live points whose nearest map point lies farther than a threshold, grouped
  into connected components (26-connected voxels of edge ``cluster_radius_m``); the k
  largest components' centroids in the live image, snapped to the component's visible point
  nearest the centroid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from lasersam.map_index import MapIndex, hash_buckets, hash_slot
from lasersam.types import transform_points
from lasersam.union_find import find, union
from lasersam.views import VirtualView


def pixel_difference(live: VirtualView, map_view: VirtualView) -> NDArray[np.float32]:
    """(H, W) float32 norm of the RGB difference; 0 where the live pixel holds no measurement."""
    d = live.rgb.astype(np.float32) - map_view.rgb.astype(np.float32)
    diff = np.sqrt((d * d).sum(axis=2))
    diff[~live.valid] = 0.0
    return diff


def pixel_difference_prompts(
    live: VirtualView, map_view: VirtualView, k: int = 5, window: int = 7
) -> NDArray[np.int64]:
    """Top-k maxima of the live-minus-map difference with a minimum spacing.

    Args:
        live: the live view.
        map_view: the map view, same camera and pose.
        k: number of prompts (fewer if the difference runs out of positive pixels).
        window: odd suppression window [px]; two prompts differ by > window // 2 in x or y.

    Returns:
        (k', 2) int64 prompts (x = column, y = row), k' <= k, strongest first.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd pixel count, got {window}")
    diff = pixel_difference(live, map_view)
    H, W = diff.shape
    h = window // 2
    out = []
    for _ in range(k):  # k is tiny: a loop over prompts, not over pixels
        flat = int(np.argmax(diff))
        if diff.flat[flat] <= 0.0:
            break
        r, c = divmod(flat, W)
        out.append((c, r))
        diff[max(r - h, 0) : r + h + 1, max(c - h, 0) : c + h + 1] = -1.0
    return np.array(out, np.int64).reshape(-1, 2)


@dataclass(frozen=True)
class Diff3D:
    """3D difference of the live scan's in-view points against the map.

    Attributes:
        candidates: (M,) int64 live point indices that are in the live view (queried points).
        distance: (M,) float64 nearest-map-point distance [m] of each candidate; ``inf`` means
            farther than the query bound (> threshold).
        changed: (M,) bool, distance > threshold.
        components: list of int64 arrays of live point indices, one per connected component of
            changed points, largest first (components below ``min_points`` dropped).
    """

    candidates: NDArray[np.int64]
    distance: NDArray[np.float64]
    changed: NDArray[np.bool_]
    components: list[NDArray[np.int64]]

    def off_map(self, n_live: int) -> NDArray[np.bool_]:
        """(n_live,) bool, live point was queried and lies off the map."""
        out = np.zeros(n_live, bool)
        out[self.candidates[self.changed]] = True
        return out


_FORWARD_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
     if (i, j, k) > (0, 0, 0)],
    np.int64,
)


def connected_point_components(
    xyz: NDArray, cell_m: float, min_points: int
) -> list[NDArray[np.int64]]:
    """Connected components of (M, 3) points on a voxel grid, largest first.

    Points are binned into cubic voxels of edge ``cell_m`` [m]; points in the same or in
    26-neighbouring occupied voxels are connected (so points closer than ``cell_m`` always
    are, and no two points farther apart than 2 sqrt(3) ``cell_m`` are linked directly).
    Returns index arrays into ``xyz`` (ascending) for components with at least ``min_points``
    points, ties in size broken by the component's lowest point index. The voxels are hashed
    and joined by union-find in one compiled pass.
    """
    m = len(xyz)
    if m == 0:
        return []
    v = np.floor(np.asarray(xyz) / cell_m).astype(np.int64)
    v -= v.min(axis=0) - 1  # keep neighbour coordinates >= 0
    dims = v.max(axis=0) + 2
    key = (v[:, 0] * dims[1] + v[:, 1]) * dims[2] + v[:, 2]
    # neighbours' key offsets; coordinates stay in [0, dims) so keys never alias
    delta = (_FORWARD_OFFSETS[:, 0] * dims[1] + _FORWARD_OFFSETS[:, 1]) * dims[2] \
        + _FORWARD_OFFSETS[:, 2]
    lab = _voxel_components(key, delta, max(int(np.ceil(np.log2(2 * m))), 4))
    sizes = np.bincount(lab)
    # labels are numbered in order of their first point, so the label is the tie-break
    order = np.lexsort((np.arange(len(sizes)), -sizes))
    idx_sorted = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    return [
        idx_sorted[starts[c] : starts[c + 1]] for c in order if sizes[c] >= max(min_points, 1)
    ]


@numba.njit(cache=True, nogil=True)
def _voxel_components(key, delta, bits):  # pragma: no cover (compiled)
    """(M,) component label per point; voxels ``key`` and ``key + delta[j]`` are linked.

    Labels are 0, 1, ... in order of each component's first point.
    """
    table, bucket, start, order, vox = hash_buckets(key, bits)
    n_vox = len(start) - 1
    parent = np.arange(n_vox)
    for b in range(n_vox):
        k = key[order[start[b]]]
        for d in delta:
            j = hash_slot(table, k + d, bits)
            if table[j] == k + d:
                union(parent, b, bucket[j])
    label = np.full(n_vox, -1, np.int64)
    out = np.empty(len(key), np.int64)
    n_lab = 0
    for i in range(len(key)):
        r = find(parent, vox[i])
        if label[r] < 0:
            label[r] = n_lab
            n_lab += 1
        out[i] = label[r]
    return out


def map_distances(
    live_xyz: NDArray,
    T_map_live: NDArray,
    live_view: VirtualView,
    index: MapIndex,
    max_depth_m: float = np.inf,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The first half of :func:`diff_3d` (same arguments): the map lookups.

    Returns the in-view live points up to ``max_depth_m`` camera depth: (indices (M,),
    map-frame xyz (M, 3), map distance (M,)).
    """
    cand = np.flatnonzero((live_view.point_pixel >= 0) & (live_view.point_depth <= max_depth_m))
    xyz_map = transform_points(T_map_live, live_xyz[cand])
    return cand, xyz_map, index.distance(xyz_map)


def diff_3d(
    live_xyz: NDArray,
    T_map_live: NDArray,
    live_view: VirtualView,
    index: MapIndex,
    cluster_radius_m: float = 0.5,
    min_points: int = 5,
    max_depth_m: float = np.inf,
    also_off_map: NDArray[np.bool_] | None = None,
    never_off_map: NDArray[np.bool_] | None = None,
    distances: tuple[NDArray, NDArray, NDArray] | None = None,
) -> Diff3D:
    """3D difference of the in-view live points against the map index.

    Args:
        live_xyz: (N, 3) float64 live points in the sensor frame [m].
        T_map_live: (4, 4) sensor -> map pose (only in-view points are transformed).
        live_view: the live view (its ``point_pixel`` selects the in-view points).
        index: the map's :class:`MapIndex` (its threshold decides "changed").
        cluster_radius_m: voxel edge of the component grid [m]
            (:func:`connected_point_components`).
        min_points: smallest component kept.
        max_depth_m: only in-view points up to this camera depth [m] are compared.
        also_off_map: (N,) bool live points that count as off the map whatever their
            distance (other evidence, e.g. :mod:`lasersam.visibility`'s short returns).
        never_off_map: (N,) bool live points that never count as off the map (e.g. ground
            revealed behind a removed object); applied after ``also_off_map``.
        distances: :func:`map_distances` of these arguments, if already computed (e.g. on
            another thread while the visibility evidence was found).
    """
    if distances is None:
        distances = map_distances(live_xyz, T_map_live, live_view, index, max_depth_m)
    cand, xyz_map, dist = distances
    changed = dist > index.threshold_m
    if also_off_map is not None:
        changed |= np.asarray(also_off_map, bool)[cand]
    if never_off_map is not None:
        changed &= ~np.asarray(never_off_map, bool)[cand]
    comps = [cand[changed][c] for c in connected_point_components(
        xyz_map[changed], cluster_radius_m, min_points)]
    return Diff3D(cand, dist, changed, comps)


def cut_to_evidence(points: NDArray[np.int64], evidence: NDArray[np.int64], live_xyz: NDArray,
                    radius_m: float) -> NDArray[np.int64]:
    """The mask points within ``radius_m`` [m] (3D) of the evidence points, ascending.

    ``points`` and ``evidence`` index ``live_xyz`` (N, 3). A large mask (a near object filling
    the view, or one that leaked into the ground or a wall) is cut back to the object that the
    evidence (its prompt's 3D-difference component) shows, plus its parts within ``radius_m``
    (the object's own low points, which lie within the 3D threshold of the map's ground).
    """
    if not len(points) or not len(evidence):
        return np.zeros(0, np.int64)
    # the hashed voxel search of MapIndex: cKDTree's answer (distance_upper_bound=radius_m)
    d = MapIndex(live_xyz[evidence], radius_m).distance(live_xyz[points], bound_m=radius_m)
    return np.union1d(points[np.isfinite(d)], evidence).astype(np.int64)


def component_prompts(
    components: list[NDArray[np.int64]],
    live_view: VirtualView,
    k: int = 5,
    live_xyz: NDArray | None = None,
    T_cam_live: NDArray | None = None,
    with_sources: bool = False,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Prompts at the k largest components: the visible point nearest the centroid's pixel.

    The centroid is the mean of the component's points, projected into the image when the
    live points ``live_xyz`` (N, 3, sensor frame) and ``T_cam_live`` (4, 4) are given, else
    the mean of the points' pixel coordinates. The prompt is the pixel of the component point
    that wins its pixel (is visible in the live view) nearest that centroid, so it lands on
    the object. Components with no visible point are skipped. Returns (k', 2) int64 (x, y),
    and with ``with_sources`` also (k',) int64: the component index of each prompt.
    """
    W = live_view.camera.width
    cam = live_view.camera
    out: list[tuple[int, int]] = []
    src: list[int] = []
    for ci, comp in enumerate(components):  # a loop over the few components, not over points
        if len(out) >= k:
            break
        pix = live_view.point_pixel[comp]
        visible = live_view.index.reshape(-1)[pix] == comp
        if not visible.any():
            continue
        rows, cols = np.divmod(pix, W)
        if live_xyz is not None and T_cam_live is not None:
            c = transform_points(T_cam_live, live_xyz[comp].mean(axis=0, keepdims=True))
            cu, cv = cam.project(c)
            cc, cr = float(cu[0]) - 0.5, float(cv[0]) - 0.5  # pixel-centre coordinates
        else:
            cr, cc = rows.mean(), cols.mean()
        vr, vc = rows[visible], cols[visible]
        j = int(np.argmin((vr - cr) ** 2 + (vc - cc) ** 2))
        p = (int(vc[j]), int(vr[j]))
        if p not in out:
            out.append(p)
            src.append(ci)
    prompts = np.array(out, np.int64).reshape(-1, 2)
    return (prompts, np.array(src, np.int64)) if with_sources else prompts


def track_prompts(track_xyz: NDArray, live_view: VirtualView, T_cam_live: NDArray,
                  existing: NDArray[np.int64], window_px: int, min_depth_m: float = 0.1
                  ) -> NDArray[np.int64]:
    """Prompts at tracked objects' predicted centroids (paper, future work: re-prompting).

    ``track_xyz`` (K, 3) live sensor frame [m] is projected into the live view; each prompt is
    the live-measured pixel nearest the projection within ``window_px`` (none there: no
    prompt), left out when an ``existing`` (E, 2) prompt lies within ``window_px`` of it.
    Returns (k', 2) int64 (x, y).
    """
    pts = np.asarray(track_xyz, np.float64).reshape(-1, 3)
    cam = live_view.camera
    if not len(pts):
        return np.zeros((0, 2), np.int64)
    c = transform_points(T_cam_live, pts)
    front = c[:, 2] > min_depth_m
    u, v = cam.project(np.where(front[:, None], c, 1.0))
    valid = live_view.index >= 0
    out: list[tuple[int, int]] = [tuple(p) for p in np.asarray(existing).reshape(-1, 2)]
    n0 = len(out)
    for uu, vv, ok in zip(u - 0.5, v - 0.5, front, strict=True):
        if not ok or not (-window_px <= uu < cam.width + window_px
                          and -window_px <= vv < cam.height + window_px):
            continue
        r0, r1 = max(int(vv) - window_px, 0), min(int(vv) + window_px + 1, cam.height)
        c0, c1 = max(int(uu) - window_px, 0), min(int(uu) + window_px + 1, cam.width)
        rr, cc = np.nonzero(valid[r0:r1, c0:c1])
        if not len(rr):
            continue
        j = int(np.argmin((rr + r0 - vv) ** 2 + (cc + c0 - uu) ** 2))
        p = (int(cc[j] + c0), int(rr[j] + r0))
        if all(max(abs(p[0] - q[0]), abs(p[1] - q[1])) > window_px for q in out):
            out.append(p)
    return np.array(out[n0:], np.int64).reshape(-1, 2)
