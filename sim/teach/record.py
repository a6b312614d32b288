"""The teach record: vertex poses, per-vertex scans and submaps; saved as npz + manifest.json.

Frames: ``vertex_poses[k]`` is T_world_vehicle at vertex k; scans are in the sensor frame
(``T_vehicle_sensor`` maps them to the vehicle frame); submap k is in vertex k's vehicle frame.
Ragged per-vertex arrays are stored concatenated with ``offsets`` (K+1,) so that vertex k owns
rows ``offsets[k]:offsets[k+1]``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.io.results import atomic_file, write_json_atomic

ARRAYS_FILE = "teach.npz"
MANIFEST_FILE = "manifest.json"
FORMAT_VERSION = 1


class TeachRecordError(ValueError):
    """A teach record directory is missing, incomplete or inconsistent."""


def _offsets(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)


@dataclass
class TeachRecord:
    """Everything the repeat needs from the teach pass.

    vertex_poses: (K,4,4) float64 T_world_vehicle; T_vehicle_sensor: (4,4) float64;
    scan_xyz (S,3) float32 sensor frame [m], scan_intensity (S,) float32, scan_instance (S,)
    int32 ground-truth instance, scan_offsets (K+1,) int64; submap_xyz (M,3) float32 vertex
    frame [m], submap_intensity (M,) float32, submap_offsets (K+1,) int64; path_xy (P,2) float64
    driven path, world [m]; route_xy (R,2) float64 smoothed route; manifest: JSON-able dict.
    """

    vertex_poses: np.ndarray
    T_vehicle_sensor: np.ndarray
    scan_xyz: np.ndarray
    scan_intensity: np.ndarray
    scan_instance: np.ndarray
    scan_offsets: np.ndarray
    submap_xyz: np.ndarray
    submap_intensity: np.ndarray
    submap_offsets: np.ndarray
    path_xy: np.ndarray
    route_xy: np.ndarray
    manifest: dict[str, Any] = field(default_factory=dict)

    ARRAY_FIELDS = (
        "vertex_poses", "T_vehicle_sensor", "scan_xyz", "scan_intensity", "scan_instance",
        "scan_offsets", "submap_xyz", "submap_intensity", "submap_offsets", "path_xy", "route_xy",
    )

    @classmethod
    def from_parts(
        cls,
        vertex_poses: np.ndarray,
        T_vehicle_sensor: np.ndarray,
        scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        submaps: list[tuple[np.ndarray, np.ndarray]],
        path_xy: np.ndarray,
        route_xy: np.ndarray,
        manifest: dict[str, Any],
    ) -> TeachRecord:
        """Build from per-vertex lists: scans (xyz, intensity, instance), submaps (xyz, i)."""
        if not (len(vertex_poses) == len(scans) == len(submaps)):
            raise TeachRecordError(
                f"{len(vertex_poses)} poses, {len(scans)} scans, {len(submaps)} submaps differ")
        return cls(
            vertex_poses=np.asarray(vertex_poses, np.float64).reshape(-1, 4, 4),
            T_vehicle_sensor=np.asarray(T_vehicle_sensor, np.float64),
            scan_xyz=np.concatenate([s[0] for s in scans] or [np.zeros((0, 3))]).astype(
                np.float32).reshape(-1, 3),
            scan_intensity=np.concatenate([s[1] for s in scans] or [np.zeros(0)]).astype(
                np.float32),
            scan_instance=np.concatenate([s[2] for s in scans] or [np.zeros(0)]).astype(
                np.int32),
            scan_offsets=_offsets([s[0] for s in scans]),
            submap_xyz=np.concatenate([m[0] for m in submaps] or [np.zeros((0, 3))]).astype(
                np.float32).reshape(-1, 3),
            submap_intensity=np.concatenate([m[1] for m in submaps] or [np.zeros(0)]).astype(
                np.float32),
            submap_offsets=_offsets([m[0] for m in submaps]),
            path_xy=np.asarray(path_xy, np.float64).reshape(-1, 2),
            route_xy=np.asarray(route_xy, np.float64).reshape(-1, 2),
            manifest=dict(manifest),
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

    def scan(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scan of vertex k: xyz (n,3) float32 sensor frame, intensity (n,), instance (n,)."""
        k = self._check_k(k)
        a, b = self.scan_offsets[k], self.scan_offsets[k + 1]
        return self.scan_xyz[a:b], self.scan_intensity[a:b], self.scan_instance[a:b]

    def submap(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Submap of vertex k: xyz (m,3) float32 in vertex k's vehicle frame, intensity (m,)."""
        k = self._check_k(k)
        a, b = self.submap_offsets[k], self.submap_offsets[k + 1]
        return self.submap_xyz[a:b], self.submap_intensity[a:b]

    @property
    def submaps(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """All submaps as a list of (xyz, intensity)."""
        return [self.submap(k) for k in range(self.num_vertices)]

    def nearest_vertex(self, xy: np.ndarray | tuple[float, float]) -> int:
        """Index of the vertex nearest to world ``xy`` (2,) [m]."""
        p = np.asarray(xy, dtype=np.float64).reshape(2)
        return int(np.argmin(((self.vertex_xy - p) ** 2).sum(axis=1)))

    # ------------------------------------------------------------------ io
    def save(self, directory: str | Path) -> Path:
        """Write ``teach.npz`` and ``manifest.json`` into ``directory`` atomically; return it."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in self.ARRAY_FIELDS}
        with atomic_file(d / ARRAYS_FILE, "wb") as fh:
            np.savez(fh, **arrays)
        write_json_atomic(d / MANIFEST_FILE, {"format_version": FORMAT_VERSION, **self.manifest},
                          sort_keys=True)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> TeachRecord:
        """Load a record written by :meth:`save`; raise :class:`TeachRecordError` if invalid."""
        d = Path(directory)
        for f in (ARRAYS_FILE, MANIFEST_FILE):
            if not (d / f).is_file():
                raise TeachRecordError(f"{d}: no {f} (not a teach record directory)")
        try:
            manifest = json.loads((d / MANIFEST_FILE).read_text(encoding="utf-8"))
            with np.load(d / ARRAYS_FILE, allow_pickle=False) as z:
                arrays = {name: z[name] for name in cls.ARRAY_FIELDS}
        except (KeyError, ValueError, OSError) as exc:
            raise TeachRecordError(f"{d}: unreadable teach record ({exc})") from None
        if manifest.get("format_version") != FORMAT_VERSION:
            raise TeachRecordError(f"{d}: format_version {manifest.get('format_version')!r}, "
                                   f"expected {FORMAT_VERSION}")
        rec = cls(**arrays, manifest=manifest)
        k = rec.num_vertices
        if len(rec.scan_offsets) != k + 1 or len(rec.submap_offsets) != k + 1:
            raise TeachRecordError(f"{d}: offsets do not match {k} vertices")
        return rec
