"""The teach record: vertex poses, compressed keyframe scans, paths; npz + blobs + manifest.

Frames: ``vertex_poses[k]`` is T_world_vehicle at vertex k; keyframe scans are in the sensor
frame (``T_vehicle_sensor`` maps them to the vehicle frame); submap k is in vertex k's vehicle
frame, built from the keyframes when used (:class:`~sim.teach.submap.Submaps`) with the
``submap_neighbours`` and ``submap_voxel_m`` of the manifest. Each keyframe point carries the
ground-truth instance id of what it hit (``keyframe_instance``, the voxel's most frequent one;
the repeat's scoring reads it, the robot never does), so submap points carry instances too
(:meth:`TeachRecord.submap_instances`). Full scans are not kept (the repeat needs only submaps).

Windowed: each vertex's keyframe is one compressed blob (:mod:`sim.teach.keyframes`; on
``record_quantum_m`` of the manifest: coordinates on that grid, 0 = exact float32). A loaded
record reads only its small arrays; a keyframe is read from ``keyframes.bin`` and decoded when
a submap near it is asked for, and only a window of keyframes and submaps is kept, so the
repeat's memory does not grow with the route. A record just taught keeps its blobs in memory
and decodes them the same way (the same arrays bit for bit as after a save and load).

Files: ``teach.npz`` (poses, paths, ``keyframe_offsets`` (K+1,) int64 so that vertex k owns
points ``offsets[k]:offsets[k+1]`` of the concatenated keyframes, ``blob_offsets`` (K+1,)
int64 byte ranges of ``keyframes.bin``), ``keyframes.bin`` and ``manifest.json``. A record of
another ``FORMAT_VERSION`` fails to load (the cache then re-teaches).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.io.results import atomic_file, write_json_atomic
from sim.teach.keyframes import KeyframeStore, encode
from sim.teach.submap import Submaps

ARRAYS_FILE = "teach.npz"
KEYFRAMES_FILE = "keyframes.bin"
MANIFEST_FILE = "manifest.json"
# 2: voxel-filtered keyframes, no stored submaps; 3: per-point instances; 4: one compressed
# (optionally quantised) blob per keyframe in keyframes.bin, read by window
FORMAT_VERSION = 4
PREFETCH = 4  # keyframes decoded ahead of the submap window (on the store's worker thread)
SUBMAP_CACHE = 6  # submaps kept (least recently used evicted)


class TeachRecordError(ValueError):
    """A teach record directory is missing, incomplete, inconsistent or of another version."""


def _offsets(sizes: Sequence[int]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.asarray(sizes, np.int64))]).astype(np.int64)


def _manifest_numbers(manifest: dict[str, Any]) -> tuple[int, float, float]:
    try:
        neighbours = int(manifest["submap_neighbours"])
        voxel_m = float(manifest["submap_voxel_m"])
        quantum_m = float(manifest.get("record_quantum_m", 0.0))
    except (KeyError, TypeError, ValueError):
        raise TeachRecordError("manifest lacks submap_neighbours / submap_voxel_m") from None
    return neighbours, voxel_m, quantum_m


@dataclass
class TeachRecord:
    """Everything the repeat needs from the teach pass.

    vertex_poses: (K,4,4) float64 T_world_vehicle; T_vehicle_sensor: (4,4) float64;
    keyframe_offsets (K+1,) int64 (points per vertex, cumulated); store: the keyframes
    (:class:`~sim.teach.keyframes.KeyframeStore`: voxel-filtered scans, sensor frame, with
    intensities and ground-truth instance ids); path_xy (P,2) float64 driven path, world [m];
    route_xy (R,2) float64 smoothed route; manifest: JSON-able dict with
    ``submap_neighbours``, ``submap_voxel_m`` and ``record_quantum_m`` (absent: 0, exact).
    """

    vertex_poses: np.ndarray
    T_vehicle_sensor: np.ndarray
    keyframe_offsets: np.ndarray
    path_xy: np.ndarray
    route_xy: np.ndarray
    store: KeyframeStore
    manifest: dict[str, Any] = field(default_factory=dict)
    _submaps: Submaps = field(init=False, repr=False, compare=False)

    # the arrays a record compares by (the keyframe ones concatenate every keyframe)
    ARRAY_FIELDS = ("vertex_poses", "T_vehicle_sensor", "keyframe_xyz", "keyframe_intensity",
                    "keyframe_offsets", "path_xy", "route_xy", "keyframe_instance")
    SMALL_FIELDS = ("vertex_poses", "T_vehicle_sensor", "keyframe_offsets", "path_xy",
                    "route_xy")

    def __post_init__(self) -> None:
        k = self.num_vertices
        if len(self.keyframe_offsets) != k + 1 or len(self.store) != k:
            raise TeachRecordError(f"keyframe offsets / keyframes do not match {k} vertices")
        neighbours, voxel_m, _ = _manifest_numbers(self.manifest)
        self._submaps = Submaps(self.vertex_poses, self.T_vehicle_sensor, self.store,
                                neighbours, voxel_m, cache_size=SUBMAP_CACHE, prefetch=PREFETCH)

    @staticmethod
    def _store_size(manifest: dict[str, Any]) -> int:
        """Decoded keyframes kept: a submap's window, the prefetch and a spare each side."""
        return 2 * _manifest_numbers(manifest)[0] + 1 + PREFETCH + 2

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
        (None: zeros). Each keyframe is encoded at once (the manifest's ``record_quantum_m``).
        """
        if len(vertex_poses) != len(keyframes):
            raise TeachRecordError(f"{len(vertex_poses)} poses but {len(keyframes)} keyframes")
        if keyframe_instances is not None and len(keyframe_instances) != len(keyframes):
            raise TeachRecordError(f"{len(keyframe_instances)} instance arrays for "
                                   f"{len(keyframes)} keyframes")
        _, voxel_m, quantum_m = _manifest_numbers(manifest)
        blobs, sizes = [], []
        for j, (xyz, inten) in enumerate(keyframes):
            xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
            inst = (np.zeros(len(xyz), np.int32) if keyframe_instances is None else
                    np.asarray(keyframe_instances[j]).reshape(-1))
            if len(inst) != len(xyz):
                raise TeachRecordError(f"{len(inst)} keyframe instance labels for {len(xyz)} "
                                       f"points (vertex {j})")
            blobs.append(encode(xyz, inten, inst, quantum_m=quantum_m, voxel_m=voxel_m))
            sizes.append(len(xyz))
        return cls.from_blobs(vertex_poses, T_vehicle_sensor, blobs, sizes, path_xy, route_xy,
                              manifest)

    @classmethod
    def from_blobs(cls, vertex_poses: np.ndarray, T_vehicle_sensor: np.ndarray,
                   blobs: Sequence[bytes], sizes: Sequence[int], path_xy: np.ndarray,
                   route_xy: np.ndarray, manifest: dict[str, Any]) -> TeachRecord:
        """Build from keyframe blobs (:func:`sim.teach.keyframes.encode`) and their point counts."""
        _, voxel_m, quantum_m = _manifest_numbers(manifest)
        store = KeyframeStore(quantum_m=quantum_m, voxel_m=voxel_m, blobs=blobs,
                              cache_size=cls._store_size(manifest))
        return cls(vertex_poses=np.asarray(vertex_poses, np.float64).reshape(-1, 4, 4),
                   T_vehicle_sensor=np.asarray(T_vehicle_sensor, np.float64),
                   keyframe_offsets=_offsets(sizes),
                   path_xy=np.asarray(path_xy, np.float64).reshape(-1, 2),
                   route_xy=np.asarray(route_xy, np.float64).reshape(-1, 2),
                   store=store, manifest=dict(manifest))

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
        """Voxel-filtered scan of vertex k: xyz (n,3) float32 sensor frame, intensity (n,).

        Decoded on demand (a window is kept); read-only arrays.
        """
        xyz, inten, _ = self.store[self._check_k(k)]
        return xyz, inten

    def keyframe_instances(self, k: int) -> np.ndarray:
        """(n,) int32 instance ids of vertex k's keyframe points (as :meth:`keyframe`)."""
        return self.store[self._check_k(k)][2]

    def _all(self, i: int, empty: np.ndarray) -> np.ndarray:
        parts = [self.store[k][i] for k in range(self.num_vertices)]
        return np.concatenate(parts) if parts else empty

    @property
    def keyframe_xyz(self) -> np.ndarray:
        """(S,3) float32 every keyframe's points in vertex order (decodes the whole record)."""
        return self._all(0, np.zeros((0, 3), np.float32))

    @property
    def keyframe_intensity(self) -> np.ndarray:
        """(S,) float32 every keyframe's intensities (decodes the whole record)."""
        return self._all(1, np.zeros(0, np.float32))

    @property
    def keyframe_instance(self) -> np.ndarray:
        """(S,) int32 every keyframe's instance ids (decodes the whole record)."""
        return self._all(2, np.zeros(0, np.int32))

    @property
    def nbytes_stored(self) -> int:
        """Size of the keyframe blobs [bytes] (the bulk of the record on disk)."""
        return self.store.nbytes

    def submap(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Submap of vertex k: xyz (m,3) float32 in vertex k's vehicle frame, intensity (m,)."""
        return self._submaps[self._check_k(k)]

    def submap_instances(self, k: int) -> np.ndarray:
        """(m,) int32 ground-truth instance id per point of :meth:`submap` (k) (scoring only)."""
        return self._submaps.instances(self._check_k(k))

    @property
    def submaps(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """All submaps as a list of (xyz, intensity) (builds every one: the whole record)."""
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
        """Write ``teach.npz``, ``keyframes.bin`` and ``manifest.json`` atomically; the dir."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in self.SMALL_FIELDS}
        with atomic_file(d / KEYFRAMES_FILE, "wb") as fh:
            self.store.write(fh)
        with atomic_file(d / ARRAYS_FILE, "wb") as fh:
            np.savez_compressed(fh, **arrays, blob_offsets=self.store.blob_offsets)
        write_json_atomic(d / MANIFEST_FILE, {**self.manifest, "format_version": FORMAT_VERSION},
                          sort_keys=True)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> TeachRecord:
        """Load a record written by :meth:`save`; raise :class:`TeachRecordError` if invalid.

        Reads the small arrays only; keyframes are read from ``keyframes.bin`` when used. A
        record of another format version is refused before its arrays are read.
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
                arrays = {name: z[name] for name in (*cls.SMALL_FIELDS, "blob_offsets")}
        except (KeyError, ValueError, OSError) as exc:
            raise TeachRecordError(f"{d}: unreadable teach record ({exc})") from None
        blobs = d / KEYFRAMES_FILE
        size = blobs.stat().st_size if blobs.is_file() else None
        if size != int(arrays["blob_offsets"][-1]):
            raise TeachRecordError(f"{d}: {KEYFRAMES_FILE} is missing or truncated ({size} "
                                   f"bytes, expected {int(arrays['blob_offsets'][-1])})")
        _, voxel_m, quantum_m = _manifest_numbers(manifest)
        store = KeyframeStore(quantum_m=quantum_m, voxel_m=voxel_m, path=blobs,
                              blob_offsets=arrays.pop("blob_offsets"),
                              cache_size=cls._store_size(manifest))
        return cls(**arrays, store=store, manifest=manifest)
