"""Teach submaps: each keyframe scan voxel-filtered once, each vertex's submap built on demand.

As VT&R preprocesses scans, each keyframe scan is voxel-filtered once in its own (sensor) frame:
that is what a teach record stores. Submap k merges the filtered keyframes k-n..k+n moved into
vertex k's vehicle frame and voxel-filters them again; it is built when asked for and a few
are kept (the window around the robot), by the same code whether the record was just taught
or loaded from disk.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from sim.teach.keyframes import KeyframeStore


def voxel_downsample(xyz: np.ndarray, intensity: np.ndarray, voxel_m: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Mean xyz and mean intensity per occupied voxel of edge ``voxel_m`` [m].

    xyz: (n,3) any frame [m]; intensity: (n,). Returns (m,3) float32 and (m,) float32, in
    the order of sorted voxel keys (deterministic).
    """
    xyz_out, inten_out, _ = voxel_downsample_labelled(xyz, intensity, None, voxel_m)
    return xyz_out, inten_out


def voxel_downsample_labelled(xyz: np.ndarray, intensity: np.ndarray,
                              labels: np.ndarray | None, voxel_m: float
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`voxel_downsample` that also keeps a per-point int label per voxel.

    labels: (n,) int (instance ids) or None. The voxel's label is its most frequent one (the
    smallest id on a tie); returns (m,) int32, or None without labels.
    """
    if voxel_m <= 0:
        raise ValueError(f"voxel_m must be > 0, got {voxel_m}")
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    intensity = np.asarray(intensity, dtype=np.float64).reshape(-1)
    if len(xyz) != len(intensity):
        raise ValueError(f"xyz has {len(xyz)} points but intensity has {len(intensity)}")
    if labels is not None:
        labels = np.asarray(labels, dtype=np.int64).reshape(-1)
        if len(labels) != len(xyz):
            raise ValueError(f"xyz has {len(xyz)} points but labels has {len(labels)}")
        info = np.iinfo(np.int32)
        if len(labels) and (labels.min() < info.min or labels.max() > info.max):
            raise ValueError("labels must fit in int32 (instance ids)")
    if len(xyz) == 0:
        return (np.zeros((0, 3), np.float32), np.zeros(0, np.float32),
                None if labels is None else np.zeros(0, np.int32))
    keys = np.floor(xyz / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(np.float64))) >= 2.0**62:
        raise ValueError(f"voxel grid {span.tolist()} too large for voxel_m={voxel_m}")
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int64 per voxel
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    vals = np.column_stack([xyz, intensity])
    sums = np.stack([np.bincount(inv, weights=vals[:, j], minlength=len(counts))
                     for j in range(4)], axis=1)
    means = sums / counts[:, None]
    out_labels = None if labels is None else _mode_per_voxel(inv, labels, len(counts))
    return means[:, :3].astype(np.float32), means[:, 3].astype(np.float32), out_labels


def _mode_per_voxel(inv: np.ndarray, labels: np.ndarray, m: int) -> np.ndarray:
    """(m,) int32 most frequent label per voxel (smallest label on a tie)."""
    # one int64 key per (voxel, label) pair sorts as the pairs do (labels span < 2^32 and
    # m < 2^30), and a 1-D unique is ~15x faster than np.unique(..., axis=0)
    lo = int(labels.min())
    span = int(labels.max()) - lo + 1
    keys, pair_counts = np.unique(inv * span + (labels - lo), return_counts=True)
    pairs = np.stack([keys // span, keys % span + lo], axis=1)
    # pairs are sorted by voxel, then label: order each voxel's pairs by count, descending
    order = np.lexsort((pairs[:, 1], -pair_counts, pairs[:, 0]))
    first = np.ones(len(order), bool)
    first[1:] = pairs[order[1:], 0] != pairs[order[:-1], 0]
    out = np.zeros(m, np.int32)
    out[pairs[order[first], 0]] = pairs[order[first], 1]
    return out


class Submaps:
    """Submap per vertex from voxel-filtered keyframe scans, built on use, a window of them kept.

    vertex_poses: (K,4,4) T_world_vehicle; T_vehicle_sensor: (4,4); keyframes: per vertex
    (xyz (n,3) float32 sensor frame, intensity (n,) float32), already voxel-filtered, or a
    :class:`~sim.teach.keyframes.KeyframeStore` (whose items also carry the instances);
    ``neighbours`` keyframes each side go into a submap, filtered at ``voxel_m`` [m];
    ``instances``: per vertex (n,) int32 instance labels of the keyframe points, or None
    (:meth:`instances` then gives zeros; a store brings its own).

    Only ``cache_size`` submaps (and the keyframes around them in the world frame) are kept,
    least recently used evicted: memory does not grow with the route. A submap built again is
    the same bit for bit (the same code on the same keyframes). Asking for submap k asks a
    store to decode the next ``prefetch`` keyframes ahead on its worker thread.
    """

    def __init__(self, vertex_poses: np.ndarray, T_vehicle_sensor: np.ndarray,
                 keyframes: Sequence[tuple[np.ndarray, np.ndarray]] | KeyframeStore,
                 neighbours: int, voxel_m: float, instances: list[np.ndarray] | None = None,
                 *, cache_size: int = 6, prefetch: int = 4) -> None:
        if len(vertex_poses) != len(keyframes):
            raise ValueError(f"{len(vertex_poses)} poses but {len(keyframes)} keyframes")
        if instances is not None and len(instances) != len(keyframes):
            raise ValueError(f"{len(instances)} instance arrays for {len(keyframes)} keyframes")
        self.vertex_poses, self.T_vehicle_sensor = vertex_poses, T_vehicle_sensor
        self.keyframes, self.neighbours, self.voxel_m = keyframes, int(neighbours), voxel_m
        self.keyframe_instances = instances
        self.cache_size, self.prefetch = max(1, int(cache_size)), max(0, int(prefetch))
        self._world: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._maps: OrderedDict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.keyframes)

    def _keyframe(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        if isinstance(self.keyframes, KeyframeStore):
            return self.keyframes[j]
        p, i = self.keyframes[j]
        return p, i, None if self.keyframe_instances is None else self.keyframe_instances[j]

    def _world_points(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Keyframe j in the world frame: xyz (n,3) float64, intensity (n,) float64, labels."""
        p, i, labels = self._keyframe(j)
        with self._lock:
            hit = self._world.get(j)
            if hit is not None:
                self._world.move_to_end(j)
                return (*hit, labels)
        T = self.vertex_poses[j] @ self.T_vehicle_sensor
        world = (p.astype(np.float64) @ T[:3, :3].T + T[:3, 3], i.astype(np.float64))
        with self._lock:
            self._world[j] = world
            while len(self._world) > 2 * self.neighbours + 1 + self.cache_size:
                self._world.popitem(last=False)
        return (*world, labels)

    def _get(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self._lock:
            hit = self._maps.get(k)
            if hit is not None:
                self._maps.move_to_end(k)
                return hit
        lo, hi = max(0, k - self.neighbours), min(len(self), k + self.neighbours + 1)
        if isinstance(self.keyframes, KeyframeStore) and self.prefetch:
            self.keyframes.prefetch(range(hi, min(len(self), hi + self.prefetch)))
        parts = [self._world_points(j) for j in range(lo, hi)]
        pts = np.concatenate([p for p, _, _ in parts])
        inten = np.concatenate([i for _, i, _ in parts])
        labels = (None if parts[0][2] is None else
                  np.concatenate([lab for _, _, lab in parts]))
        T_inv = np.linalg.inv(self.vertex_poses[k])
        local = pts @ T_inv[:3, :3].T + T_inv[:3, 3]
        xyz, inten_out, inst = voxel_downsample_labelled(local, inten, labels, self.voxel_m)
        entry = (xyz, inten_out, np.zeros(len(xyz), np.int32) if inst is None else inst)
        with self._lock:
            self._maps[k] = entry
            while len(self._maps) > self.cache_size:
                self._maps.popitem(last=False)
        return entry

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Submap k: xyz (m,3) float32 in vertex k's vehicle frame, intensity (m,) float32."""
        xyz, inten, _ = self._get(k)
        return xyz, inten

    def instances(self, k: int) -> np.ndarray:
        """(m,) int32 instance id per point of submap k (the points of ``self[k]``)."""
        return self._get(k)[2]
