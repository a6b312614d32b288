"""Nearest-neighbour lookups in a map cloud: hashed voxel grids, compiled.

:class:`MapIndex` answers the 3D difference's question (is a live point within the change
threshold of the map, and how far is it) in one compiled pass over hashed voxels, bit for bit
what a ``cKDTree`` query gives, and keeps a ``cKDTree`` for other callers' queries.
:func:`hash_buckets` / :func:`hash_slot` are the open-addressing hash of int64 keys it is built
on (also used by :func:`lasersam.prompts.connected_point_components`).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree


class MapIndex:
    """Nearest-neighbour index of a map cloud (map frame), built once per map.

    Holds a ``cKDTree`` over the map points (for other callers' queries; built when first
    asked for) and, for
    :meth:`distance`, hashed voxel grids: two occupancy sets at cell size
    ``threshold / sqrt(3)`` (the second grid shifted by half a cell along the diagonal) and the
    map points bucketed into voxels of edge ``threshold``. A query point whose voxel in either
    occupancy grid holds a map point is provably within ``threshold`` of the map (~90% of
    static points take this cheap path on the benchmark scene); the rest get the exact nearest
    distance from the 27 threshold-voxels around them, which hold every map point within
    ``threshold`` (voxels farther than the best distance so far are skipped). One compiled
    pass; the distances equal ``cKDTree.query(..., distance_upper_bound=threshold)``'s bit for
    bit.
    """

    def __init__(self, map_xyz: NDArray, threshold_m: float) -> None:
        """Build from (N, 3) float64 map-frame points [m] for a fixed distance threshold [m]."""
        if threshold_m <= 0:
            raise ValueError(f"threshold_m must be > 0, got {threshold_m}")
        map_xyz = np.ascontiguousarray(map_xyz, np.float64)
        self.threshold_m = float(threshold_m)
        self.cell_m = self.threshold_m / np.sqrt(3.0) * (1.0 - 1e-9)
        self.n = len(map_xyz)
        self._xyz = map_xyz
        self._tree: cKDTree | None = None  # built on first use (:attr:`tree`)
        self._shift = self.cell_m / 2.0
        self._bits = max(int(np.ceil(np.log2(2 * max(self.n, 1)))), 4)  # load factor <= 1/2
        self._occupied = [hash_buckets(_voxel_keys(map_xyz, s, self.cell_m), self._bits)[0]
                          for s in (0.0, self._shift)]
        # the exact search's grid: edge >= threshold, map points bucketed by voxel
        self._near_cell = self.threshold_m * (1.0 + 1e-9)
        self._near_table, self._near_bucket, self._near_start, order, _ = hash_buckets(
            _voxel_keys(map_xyz, 0.0, self._near_cell), self._bits)
        self._near_xyz = map_xyz[order]

    @property
    def tree(self) -> cKDTree | None:
        """A ``cKDTree`` over the map points (None for an empty map), built on first use."""
        if self._tree is None and self.n:
            self._tree = cKDTree(self._xyz)
        return self._tree

    def distance(self, xyz: NDArray, bound_m: float | None = None) -> NDArray[np.float64]:
        """(M,) float64 distance [m] from each (M, 3) map-frame point to the map, capped.

        Without ``bound_m``: exact for distances <= threshold; ``inf`` for points farther
        than the threshold (or all points when the map is empty). Points in an occupied
        voxel report a value <= threshold (the voxel diagonal bound, not the exact distance).

        With ``bound_m``: the exact distance where it is below ``bound_m``, else ``inf``
        (``cKDTree.query(xyz, distance_upper_bound=bound_m)``'s distances, bit for bit).
        """
        out = np.full(len(xyz), np.inf)
        if not self.n or not len(xyz):
            return out
        if bound_m is not None and bound_m > self.threshold_m:  # beyond the voxel search
            return self.tree.query(xyz, distance_upper_bound=bound_m,
                                   workers=query_workers(len(xyz)))[0]
        _distance_kernel(np.ascontiguousarray(xyz, np.float64), bound_m is None, self.cell_m,
                         self._shift, self._occupied[0], self._occupied[1],
                         float(self.cell_m * np.sqrt(3.0)), self._near_cell, self._near_table,
                         self._near_bucket, self._near_start, self._near_xyz,
                         self.threshold_m if bound_m is None else float(bound_m), self._bits,
                         out)
        return out


_VOXEL_OFFSET = 1 << 20  # voxel coordinates are offset into [0, 2^21) and packed in 63 bits
_EMPTY = -1  # an empty hash slot (packed keys are >= 0)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing multiplier


@numba.njit(cache=True, nogil=True, inline="always")
def _voxel_coord(x, shift, cell):  # pragma: no cover (compiled)
    """Voxel coordinate of ``x`` in a grid of edge ``cell`` shifted by ``shift``, in [0, 2^21)."""
    return min(max(np.int64(np.floor((x + shift) / cell)) + _VOXEL_OFFSET, 0), (1 << 21) - 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _voxel_key(x, y, z, shift, cell):  # pragma: no cover (compiled)
    """Packed int64 key of the voxel holding (x, y, z)."""
    return ((_voxel_coord(x, shift, cell) << 42) | (_voxel_coord(y, shift, cell) << 21)
            | _voxel_coord(z, shift, cell))


@numba.njit(cache=True, nogil=True)
def _voxel_keys(xyz, shift, cell):  # pragma: no cover (compiled)
    """(N,) :func:`_voxel_key` of (N, 3) points."""
    out = np.empty(xyz.shape[0], np.int64)
    for i in range(xyz.shape[0]):
        out[i] = _voxel_key(xyz[i, 0], xyz[i, 1], xyz[i, 2], shift, cell)
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def hash_slot(table, key, bits):  # pragma: no cover (compiled)
    """Open-addressing (linear probing) slot of ``key``: where it is, or where it would go."""
    mask = len(table) - 1
    i = np.int64((np.uint64(key) * _GOLDEN) >> np.uint64(64 - bits))
    while table[i] != key and table[i] != _EMPTY:
        i = (i + 1) & mask
    return i


@numba.njit(cache=True, nogil=True)
def hash_buckets(keys, bits):  # pragma: no cover (compiled)
    """Hash the (N,) keys into a table of 2^bits slots, one bucket per distinct key.

    Returns (table (slot -> key), bucket (slot -> bucket id), start (B + 1,), order (N,),
    ids (N,)): bucket b holds the key indices ``order[start[b]:start[b + 1]]``, in input
    order; ``ids[p]`` is key p's bucket. Buckets are numbered in order of first appearance.
    """
    table = np.full(1 << bits, _EMPTY, np.int64)
    bucket = np.empty(1 << bits, np.int64)
    ids = np.empty(len(keys), np.int64)
    n_buckets = 0
    for p in range(len(keys)):
        i = hash_slot(table, keys[p], bits)
        if table[i] == _EMPTY:
            table[i] = keys[p]
            bucket[i] = n_buckets
            n_buckets += 1
        ids[p] = bucket[i]
    start = np.zeros(n_buckets + 1, np.int64)
    for p in range(len(keys)):
        start[ids[p] + 1] += 1
    start = np.cumsum(start)
    fill = start[:-1].copy()
    order = np.empty(len(keys), np.int64)
    for p in range(len(keys)):
        order[fill[ids[p]]] = p
        fill[ids[p]] += 1
    return table, bucket, start, order, ids


@numba.njit(cache=True, nogil=True, inline="always")
def _occupied(table, key, bits):  # pragma: no cover (compiled)
    return table[hash_slot(table, key, bits)] == key


@numba.njit(cache=True, nogil=True, inline="always")
def _gap(x, i, cell):  # pragma: no cover (compiled)
    """Lower bound [m] on the distance from coordinate ``x`` to voxel coordinate ``i``'s slab.

    A micrometre short of the true gap, so rounding never skips a voxel it should not.
    """
    lo = (i - _VOXEL_OFFSET) * cell
    return max(max(lo - x, x - (lo + cell)) - 1e-6, 0.0)


@numba.njit(cache=True, nogil=True)
def _distance_kernel(xyz, shortcut, cell, shift, occupied_a, occupied_b, diag, near_cell,
                     near_table, near_bucket, near_start, near_xyz, bound, bits,
                     out):  # pragma: no cover (compiled)
    """:meth:`MapIndex.distance` of each point; ``shortcut``: occupied voxels give ``diag``."""
    bound2 = bound * bound
    for i in range(xyz.shape[0]):
        x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        if shortcut and (_occupied(occupied_a, _voxel_key(x, y, z, 0.0, cell), bits)
                         or _occupied(occupied_b, _voxel_key(x, y, z, shift, cell), bits)):
            out[i] = diag
            continue
        vx, vy, vz = (_voxel_coord(x, 0.0, near_cell), _voxel_coord(y, 0.0, near_cell),
                      _voxel_coord(z, 0.0, near_cell))  # the point's threshold-voxel
        best = np.inf
        for ix in range(vx - 1, vx + 2):
            gx = _gap(x, ix, near_cell)
            for iy in range(vy - 1, vy + 2):
                gy = _gap(y, iy, near_cell)
                for iz in range(vz - 1, vz + 2):
                    gz = _gap(z, iz, near_cell)
                    if gx * gx + gy * gy + gz * gz >= min(best, bound2):
                        continue  # no point of this voxel can be nearer
                    key = (ix << 42) | (iy << 21) | iz
                    j = hash_slot(near_table, key, bits)
                    if near_table[j] != key:
                        continue  # no map point there
                    b = near_bucket[j]
                    for k in range(near_start[b], near_start[b + 1]):
                        d0 = x - near_xyz[k, 0]
                        d1 = y - near_xyz[k, 1]
                        d2 = z - near_xyz[k, 2]
                        d = d0 * d0 + d1 * d1 + d2 * d2
                        if d < best:
                            best = d
        # cKDTree's rule: a neighbour counts when its squared distance is below the bound's
        out[i] = np.sqrt(best) if best < bound2 else np.inf


PARALLEL_QUERY_MIN = 4096  # KD-tree queries of at least this many points use every core


def query_workers(n: int) -> int:
    """``workers`` for a ``cKDTree`` query of ``n`` points.

    Every core for long queries (the result is the same; only the wall time changes), one for
    short ones (where starting the threads costs more than it saves).
    """
    return -1 if n >= PARALLEL_QUERY_MIN else 1
