"""Synthetic LiDAR scenes for tests and benchmarks: an analytic ray caster in numpy.

A scene is a ground plane (z = 0), vertical cylinders (trees, person-sized posts), axis-aligned
boxes (walls, new boxes) and an optional inside-out ring (a forest edge that every ray hits).
World frame = map frame, z up. :meth:`SyntheticScene.scan` casts a spinning-LiDAR pattern and
returns a :class:`~lasersam.types.PointCloud` in the sensor frame (x forward, z up) whose
``labels`` are instance ids (ground 0, ring 1). This is the perception library's own test
fixture, independent of the MuJoCo simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lasersam.types import PointCloud, invert_pose, make_pose, rotation_rpy

GROUND_ID = 0
RING_ID = 1


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder standing on z = 0: centre (x, y) [m], radius, height [m]."""

    x: float
    y: float
    radius: float
    height: float
    instance: int
    intensity: float = 40.0


@dataclass(frozen=True)
class Box:
    """Axis-aligned box from ``lo`` (3,) to ``hi`` (3,) [m], world frame."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    instance: int
    intensity: float = 60.0


@dataclass(frozen=True)
class SyntheticScene:
    """Primitives of a static world plus an optional ring radius [m] (0 = none)."""

    cylinders: tuple[Cylinder, ...] = ()
    boxes: tuple[Box, ...] = ()
    ground_intensity: float = 20.0
    ring_radius: float = 0.0
    ring_height: float = 40.0
    changed_ids: frozenset[int] = field(default_factory=frozenset)

    def with_new(self, *objects: Cylinder | Box) -> SyntheticScene:
        """The scene with extra objects whose instance ids count as changed."""
        cyl = tuple(o for o in objects if isinstance(o, Cylinder))
        box = tuple(o for o in objects if isinstance(o, Box))
        ids = frozenset(o.instance for o in objects)
        return replace(
            self,
            cylinders=self.cylinders + cyl,
            boxes=self.boxes + box,
            changed_ids=self.changed_ids | ids,
        )

    def cast(self, origin: NDArray, dirs: NDArray, max_range: float) -> tuple[NDArray, NDArray]:
        """Cast (R, 3) unit rays from a (3,) world origin; -> range (R,) [m] (inf = miss), id."""
        n = len(dirs)
        best = np.full(n, np.inf)
        ids = np.full(n, -1, np.int64)

        def take(t: NDArray, inst: int) -> None:
            better = (t > 0.05) & (t < best)
            best[better] = t[better]
            ids[better] = inst

        ox, oy, oz = origin
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            take(np.where(dz < -1e-9, -oz / dz, np.inf), GROUND_ID)
            a = dx * dx + dy * dy
            for c in self.cylinders:
                fx, fy = ox - c.x, oy - c.y
                b = 2.0 * (fx * dx + fy * dy)
                cc = fx * fx + fy * fy - c.radius**2
                disc = b * b - 4.0 * a * cc
                t = (-b - np.sqrt(disc)) / (2.0 * a)
                z = oz + t * dz
                take(np.where((disc >= 0) & (z >= 0) & (z <= c.height), t, np.inf), c.instance)
            for bx in self.boxes:
                lo, hi = np.asarray(bx.lo), np.asarray(bx.hi)
                t1 = (lo - origin) / dirs
                t2 = (hi - origin) / dirs
                tmin = np.nanmax(np.minimum(t1, t2), axis=1)
                tmax = np.nanmin(np.maximum(t1, t2), axis=1)
                take(np.where(tmax >= np.maximum(tmin, 0.0), tmin, np.inf), bx.instance)
            if self.ring_radius > 0:
                b = 2.0 * (ox * dx + oy * dy)
                cc = ox * ox + oy * oy - self.ring_radius**2
                t = (-b + np.sqrt(b * b - 4.0 * a * cc)) / (2.0 * a)
                z = oz + t * dz
                take(np.where((z >= 0) & (z <= self.ring_height), t, np.inf), RING_ID)
        best[best > max_range] = np.inf
        ids[~np.isfinite(best)] = -1
        return best, ids

    def scan(
        self,
        T_world_sensor: NDArray,
        rng: np.random.Generator,
        beams: int = 128,
        columns: int = 1024,
        vfov_deg: tuple[float, float] = (-22.5, 22.5),
        max_range: float = 120.0,
        range_noise_m: float = 0.01,
    ) -> PointCloud:
        """One spinning-LiDAR scan -> cloud in the sensor frame, labels = instance ids.

        Args:
            T_world_sensor: (4, 4) sensor pose in the world (map) frame.
            rng: random generator for range and intensity noise.
            beams: rays per column (elevations).
            columns: columns per revolution (azimuths).
            vfov_deg: lowest and highest beam elevation [deg].
            max_range: returns beyond this [m] are dropped.
            range_noise_m: Gaussian range noise sigma [m].
        """
        el = np.radians(np.linspace(vfov_deg[0], vfov_deg[1], beams))
        az = np.linspace(0.0, 2 * np.pi, columns, endpoint=False)
        ee, aa = np.meshgrid(el, az, indexing="ij")
        d_s = np.stack(
            [np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1
        ).reshape(-1, 3)
        T = np.asarray(T_world_sensor, dtype=np.float64)
        d_w = d_s @ T[:3, :3].T
        r, ids = self.cast(T[:3, 3], d_w, max_range)
        hit = np.isfinite(r)
        r = r[hit] + rng.normal(0.0, range_noise_m, int(hit.sum()))
        ids = ids[hit]
        inten_of = {GROUND_ID: self.ground_intensity, RING_ID: 30.0}
        inten_of.update({c.instance: c.intensity for c in self.cylinders})
        inten_of.update({b.instance: b.intensity for b in self.boxes})
        lut_ids = np.array(sorted(inten_of), np.int64)
        lut_val = np.array([inten_of[i] for i in lut_ids], np.float32)
        base = lut_val[np.searchsorted(lut_ids, ids)]
        inten = np.maximum(base * rng.uniform(0.9, 1.1, len(ids)).astype(np.float32), 0.0)
        return PointCloud(d_s[hit] * r[:, None], inten, ids)

    def changed_mask(self, cloud: PointCloud) -> NDArray[np.bool_]:
        """(N,) bool ground truth: the point's label is a changed instance id."""
        if cloud.labels is None:
            raise ValueError("cloud has no labels")
        return np.isin(cloud.labels, np.array(sorted(self.changed_ids), np.int64))


def sensor_pose(x: float, y: float, yaw: float = 0.0, height: float = 0.843) -> NDArray:
    """(4, 4) world pose of a level LiDAR at (x, y, height) [m] with heading ``yaw`` [rad]."""
    return make_pose(rotation_rpy(0.0, 0.0, yaw), [x, y, height])


def perturb_pose(T: NDArray, rng: np.random.Generator, trans_m: float, rot_deg: float) -> NDArray:
    """Right-multiply a small random rigid motion (per-axis sigma in m and deg) onto ``T``."""
    r = np.radians(rng.normal(0.0, rot_deg, 3))
    d = make_pose(rotation_rpy(*r), rng.normal(0.0, trans_m, 3))
    return np.asarray(T) @ d


def forest_scene(
    rng: np.random.Generator,
    n_trees: int = 40,
    extent_m: float = 40.0,
    path_clearance_m: float = 3.0,
    wall: bool = True,
    ring_radius: float = 0.0,
) -> SyntheticScene:
    """A forest along the x axis: trees off a straight path (|y| > clearance), a wall."""
    cyl = []
    k = 10
    while len(cyl) < n_trees:
        x, y = rng.uniform(-extent_m / 2, extent_m), rng.uniform(-extent_m / 2, extent_m / 2)
        if abs(y) < path_clearance_m:
            continue
        cyl.append(Cylinder(x, y, float(rng.uniform(0.15, 0.4)), 8.0, k, 40.0))
        k += 1
    boxes = []
    if wall:
        boxes.append(Box((4.0, 5.0, 0.0), (20.0, 5.6, 2.5), 5, 80.0))
    return SyntheticScene(tuple(cyl), tuple(boxes), ring_radius=ring_radius)


def teach_map(
    scene: SyntheticScene,
    poses: list[NDArray],
    rng: np.random.Generator,
    max_points: int | None = None,
    **scan_kw: object,
) -> PointCloud:
    """Accumulate scans taken at world poses into one map-frame cloud (optionally subsampled)."""
    clouds = [scene.scan(T, rng, **scan_kw).transformed(T) for T in poses]  # type: ignore[arg-type]
    m = PointCloud.concatenate(clouds)
    if max_points is not None and len(m) > max_points:
        m = m.select(np.sort(rng.choice(len(m), max_points, replace=False)))
    return m


def camera_poses(T_world_sensor: NDArray, T_cam_sensor: NDArray) -> tuple[NDArray, NDArray]:
    """(T_cam_map, T_cam_live) for a camera rigidly mounted at ``T_cam_sensor`` on the sensor."""
    T_cam_map = np.asarray(T_cam_sensor) @ invert_pose(T_world_sensor)
    return T_cam_map, np.asarray(T_cam_sensor)


__all__ = [
    "Box",
    "Cylinder",
    "SyntheticScene",
    "camera_poses",
    "forest_scene",
    "perturb_pose",
    "sensor_pose",
    "teach_map",
]
