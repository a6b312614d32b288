"""The teach record: vertex poses, voxel-filtered keyframe scans, paths; npz + manifest.json.

Frames: ``vertex_poses[k]`` is T_world_vehicle at vertex k; keyframe scans are in the sensor
frame (``T_vehicle_sensor`` maps them to the vehicle frame); submap k is in vertex k's vehicle
frame, built from the keyframes on first use (:class:`~sim.teach.submap.Submaps`) with the
``submap_neighbours`` and ``submap_voxel_m`` of the manifest. Ragged per-vertex arrays are
stored concatenated with ``offsets`` (K+1,) so that vertex k owns rows
``offsets[k]:offsets[k+1]``. Each keyframe point carries the ground-truth instance id of what
it hit (``keyframe_instance``, the voxel's most frequent one; the repeat's scoring reads it,
the robot never does), so submap points carry instances too (:meth:`TeachRecord.submap_instances`).
Saved compressed; full scans are not kept (the repeat needs only
submaps). A record of another ``FORMAT_VERSION`` fails to load (the cache then re-teaches).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.io.results import atomic_file, write_json_atomic
from sim.teach.submap import Submaps

ARRAYS_FILE = "teach.npz"
MANIFEST_FILE = "manifest.json"
FORMAT_VERSION = 3  # 2: voxel-filtered keyframes, no stored submaps; 3: per-point instances


class TeachRecordError(ValueError):
    """A teach record directory is missing, incomplete, inconsistent or of another version."""


def _offsets(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)


@dataclass
class TeachRecord:
    """Everything the repeat needs from the teach pass.

    vertex_poses: (K,4,4) float64 T_world_vehicle; T_vehicle_sensor: (4,4) float64;
    keyframe_xyz (S,3) float32 voxel-filtered keyframe scans, sensor frame [m],
    keyframe_intensity (S,) float32, keyframe_offsets (K+1,) int64; keyframe_instance (S,)
    int32 ground-truth instance id per keyframe point (0: ground/none); path_xy (P,2) float64
    driven path, world [m]; route_xy (R,2) float64 smoothed route; manifest: JSON-able dict
    with ``submap_neighbours`` and ``submap_voxel_m``.
    """

    vertex_poses: np.ndarray
    T_vehicle_sensor: np.ndarray
    keyframe_xyz: np.ndarray
    keyframe_intensity: np.ndarray
    keyframe_offsets: np.ndarray
    path_xy: np.ndarray
    route_xy: np.ndarray
    manifest: dict[str, Any] = field(default_factory=dict)
    keyframe_instance: np.ndarray | None = None  # None: all zeros
    _submaps: Submaps = field(init=False, repr=False, compare=False)

    ARRAY_FIELDS = ("vertex_poses", "T_vehicle_sensor", "keyframe_xyz", "keyframe_intensity",
                    "keyframe_offsets", "path_xy", "route_xy", "keyframe_instance")

    def __post_init__(self) -> None:
        k = self.num_vertices
        if len(self.keyframe_offsets) != k + 1:
            raise TeachRecordError(f"keyframe offsets do not match {k} vertices")
        try:
            neighbours = int(self.manifest["submap_neighbours"])
            voxel_m = float(self.manifest["submap_voxel_m"])
        except (KeyError, TypeError, ValueError):
            raise TeachRecordError("manifest lacks submap_neighbours / submap_voxel_m") from None
        if self.keyframe_instance is None:
            self.keyframe_instance = np.zeros(len(self.keyframe_xyz), np.int32)
        self.keyframe_instance = np.asarray(self.keyframe_instance, np.int32).reshape(-1)
        if len(self.keyframe_instance) != len(self.keyframe_xyz):
            raise TeachRecordError(f"{len(self.keyframe_instance)} keyframe instance labels for "
                                   f"{len(self.keyframe_xyz)} points")
        self._submaps = Submaps(self.vertex_poses, self.T_vehicle_sensor,
                                [self.keyframe(j) for j in range(k)], neighbours, voxel_m,
                                [self.keyframe_instances(j) for j in range(k)])

    @classmethod
    def from_parts(
        cls,
        vertex_poses: np.ndarray,
        T_vehicle_sensor: np.ndarray,
        keyframes: list[tuple[np.ndarray, np.ndarray]],
        path_xy: np.ndarray,
        route_xy: np.ndarray,
        manifest: dict[str, Any],
        keyframe_instances: list[np.ndarray] | None = None,
    ) -> TeachRecord:
        """Build from per-vertex voxel-filtered keyframe scans (xyz, intensity).

        ``keyframe_instances``: per vertex (n,) int instance ids of the keyframe points
        (None: zeros).
        """
        if len(vertex_poses) != len(keyframes):
            raise TeachRecordError(f"{len(vertex_poses)} poses but {len(keyframes)} keyframes")
        if keyframe_instances is not None and len(keyframe_instances) != len(keyframes):
            raise TeachRecordError(f"{len(keyframe_instances)} instance arrays for "
                                   f"{len(keyframes)} keyframes")
        return cls(
            vertex_poses=np.asarray(vertex_poses, np.float64).reshape(-1, 4, 4),
            T_vehicle_sensor=np.asarray(T_vehicle_sensor, np.float64),
            keyframe_xyz=np.concatenate([s[0] for s in keyframes] or [np.zeros((0, 3))]).astype(
                np.float32).reshape(-1, 3),
            keyframe_intensity=np.concatenate([s[1] for s in keyframes] or [np.zeros(0)]).astype(
                np.float32),
            keyframe_offsets=_offsets([s[0] for s in keyframes]),
            path_xy=np.asarray(path_xy, np.float64).reshape(-1, 2),
            route_xy=np.asarray(route_xy, np.float64).reshape(-1, 2),
            manifest=dict(manifest),
            keyframe_instance=None if keyframe_instances is None else np.concatenate(
                [np.asarray(a, np.int32).reshape(-1) for a in keyframe_instances]
                or [np.zeros(0, np.int32)]),
        )

    @property
    def num_vertices(self) -> int:
        """Number of vertices K."""
        return len(self.vertex_poses)

    @property
    def vertex_xy(self) -> np.ndarray:
        """(K,2) float64 world xy of the vertices [m]."""
        return self.vertex_poses[:, :2, 3]

    def _check_k(self, k: int) -> int:
        if not 0 <= k < self.num_vertices:
            raise IndexError(f"vertex {k} out of range [0, {self.num_vertices})")
        return int(k)

    def keyframe(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Voxel-filtered scan of vertex k: xyz (n,3) float32 sensor frame, intensity (n,)."""
        k = self._check_k(k)
        a, b = self.keyframe_offsets[k], self.keyframe_offsets[k + 1]
        return self.keyframe_xyz[a:b], self.keyframe_intensity[a:b]

    def keyframe_instances(self, k: int) -> np.ndarray:
        """(n,) int32 instance ids of vertex k's keyframe points (as :meth:`keyframe`)."""
        k = self._check_k(k)
        assert self.keyframe_instance is not None
        return self.keyframe_instance[self.keyframe_offsets[k]:self.keyframe_offsets[k + 1]]

    def submap(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Submap of vertex k: xyz (m,3) float32 in vertex k's vehicle frame, intensity (m,)."""
        return self._submaps[self._check_k(k)]

    def submap_instances(self, k: int) -> np.ndarray:
        """(m,) int32 ground-truth instance id per point of :meth:`submap` (k) (scoring only)."""
        return self._submaps.instances(self._check_k(k))

    @property
    def submaps(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """All submaps as a list of (xyz, intensity) (builds any not built yet)."""
        return [self.submap(k) for k in range(self.num_vertices)]

    @property
    def submap_xyz(self) -> np.ndarray:
        """All submaps' points concatenated in vertex order, (M,3) float32."""
        return np.concatenate([m[0] for m in self.submaps] or [np.zeros((0, 3), np.float32)])

    def nearest_vertex(self, xy: np.ndarray | tuple[float, float]) -> int:
        """Index of the vertex nearest to world ``xy`` (2,) [m]."""
        p = np.asarray(xy, dtype=np.float64).reshape(2)
        return int(np.argmin(((self.vertex_xy - p) ** 2).sum(axis=1)))

    # ------------------------------------------------------------------ io
    def save(self, directory: str | Path) -> Path:
        """Write ``teach.npz`` (compressed) and ``manifest.json`` atomically; return the dir."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in self.ARRAY_FIELDS}
        with atomic_file(d / ARRAYS_FILE, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        write_json_atomic(d / MANIFEST_FILE, {**self.manifest, "format_version": FORMAT_VERSION},
                          sort_keys=True)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> TeachRecord:
        """Load a record written by :meth:`save`; raise :class:`TeachRecordError` if invalid.

        A record of another format version is refused before its arrays are read.
        """
        d = Path(directory)
        for f in (ARRAYS_FILE, MANIFEST_FILE):
            if not (d / f).is_file():
                raise TeachRecordError(f"{d}: no {f} (not a teach record directory)")
        try:
            manifest = json.loads((d / MANIFEST_FILE).read_text(encoding="utf-8"))
        except (ValueError, OSError) as exc:
            raise TeachRecordError(f"{d}: unreadable manifest ({exc})") from None
        version = manifest.get("format_version") if isinstance(manifest, dict) else None
        if version != FORMAT_VERSION:
            raise TeachRecordError(f"{d}: teach record format_version {version!r}, this "
                                   f"version reads {FORMAT_VERSION}: teach again")
        try:
            with np.load(d / ARRAYS_FILE, allow_pickle=False) as z:
                arrays = {name: z[name] for name in cls.ARRAY_FIELDS}
        except (KeyError, ValueError, OSError) as exc:
            raise TeachRecordError(f"{d}: unreadable teach record ({exc})") from None
        return cls(**arrays, manifest=manifest)
