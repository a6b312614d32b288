"""Scan-to-submap registration: the live scan against the nearest teach submap (small_gicp).

Frames: the teach record stores one submap per vertex k, in that vertex's vehicle frame
(``T_world_vertex`` = ``vertex_poses[k]``). The live scan is in the sensor frame. GICP estimates
``T_vertex_sensor`` from a prior (wheel odometry), and the vehicle pose follows as
``T_world_vehicle = T_world_vertex @ T_vertex_sensor @ inv(T_vehicle_sensor)``.

Speed (2 shared cores, 10 Hz): the target submap is preprocessed (voxel grid, covariances,
KD-tree: ~70 ms for a 100k-point submap) once per vertex and cached; the source is a
fixed-stride subset of the scan (at most ``max_source_points``, deterministic) that small_gicp
voxelises and gives covariances (~1.4k points, ~2-3 ms); the registration itself takes 3-4
iterations from a good prior (~3-5 ms, one thread: two gain nothing on shared cores). A
registration that does not converge, keeps too few inliers or moves the prior implausibly far
is rejected and the prior is kept (``fallback``).

Degeneracy (:mod:`sim.robot.degeneracy`): every registration's Hessian is eigen-analysed; its
weakest direction's information per inlier is the frame's ``health``. With
``degeneracy="remap"`` the update is kept only along the well-constrained directions and the
odometry prior stands in the blind ones (``degenerate_dims`` > 0 marks such a frame).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import small_gicp

from sim.robot.degeneracy import DEGENERATE_BELOW, Degeneracy, analyze, remap


class LocalizationError(ValueError):
    """Bad input to the localizer (shape, NaN, empty teach)."""


@dataclass(frozen=True)
class LocalizationResult:
    """One localization.

    T_world_vehicle: (4, 4) float64 estimated vehicle pose; vertex: teach vertex registered
    against; converged: small_gicp's flag; fallback: True when the prior was kept (ICP rejected
    or not run); inlier_ratio: inliers / source points; correction_m: translation between prior
    and estimate [m]; time_ms: wall time of the call; health: information per inlier of the
    weakest direction [1/m^2] (:func:`sim.robot.degeneracy.analyze`; 0 when not run);
    degenerate_dims: directions below the threshold (their update was dropped when remapping);
    remapped: the update was projected onto the well-constrained directions. For the pose's
    covariance (:mod:`sim.robot.covariance`): H (6, 6) small_gicp's Hessian at the solution
    (``[rx, ry, rz, tx, ty, tz]``, right perturbation of ``T_vertex_sensor``; None when no
    registration ran, or for a peer), cost (small_gicp's ``error``), num_inliers and
    degeneracy (the Hessian's :class:`~sim.robot.degeneracy.Degeneracy`).
    """

    T_world_vehicle: np.ndarray
    vertex: int
    converged: bool
    fallback: bool
    inlier_ratio: float
    correction_m: float
    iterations: int
    time_ms: float
    health: float = 0.0
    degenerate_dims: int = 0
    remapped: bool = False
    H: np.ndarray | None = None
    cost: float = 0.0
    num_inliers: int = 0
    degeneracy: Degeneracy | None = None


class Aligned(NamedTuple):
    """One alignment of a scan to a submap.

    ``T_target_source`` (4, 4) is ``T_vertex_sensor``; then the convergence flag, inliers /
    source points, iterations, and the degeneracy figures of :class:`LocalizationResult`;
    then its covariance inputs (None, 0, 0, None from a registration without a Hessian).
    """

    T_target_source: np.ndarray
    converged: bool
    inlier_ratio: float
    iterations: int
    health: float
    degenerate_dims: int
    remapped: bool
    H: np.ndarray | None = None
    cost: float = 0.0
    num_inliers: int = 0
    degeneracy: Degeneracy | None = None


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise LocalizationError(f"{name} must be a finite (4, 4) pose, got shape {T.shape}")
    return T


def _check_points(xyz: np.ndarray, name: str) -> np.ndarray:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise LocalizationError(f"{name} must have shape (N, 3), got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        raise LocalizationError(f"{name} contains NaN or inf")
    return xyz


class Localizer:
    """small_gicp registration of live scans against per-vertex teach submaps.

    Args:
        vertex_poses: (K, 4, 4) float64 ``T_world_vertex`` of the teach vertices.
        submap_xyz: callable ``k -> (M, 3)`` submap points of vertex k in its frame [m].
        T_vehicle_sensor: (4, 4) LiDAR mount pose on the vehicle.
        voxel_m: source/target voxel size [m]; max_correspondence_m: GICP gate [m].
        registration_type: small_gicp type: "GICP" (default), "PLANE_ICP" or "ICP".
        max_source_points: cap of the source subset (fixed stride, deterministic).
        max_range_m: source points farther than this from the sensor are ignored [m].
        min_inlier_ratio, max_correction_m, max_correction_deg: acceptance gates.
        switch_margin_m: the current vertex is kept until another is this much nearer [m]
            (each switch to a vertex not cached preprocesses a new target, ~70 ms here).
        degeneracy: ``"remap"`` keeps the prior along blind directions (solution remapping),
            ``"detect"`` only reports them.
        degenerate_below: information per inlier below which a direction is blind [1/m^2].
    """

    def __init__(
        self,
        vertex_poses: np.ndarray,
        submap_xyz: Callable[[int], np.ndarray],
        T_vehicle_sensor: np.ndarray,
        *,
        voxel_m: float = 0.3,
        max_correspondence_m: float = 1.0,
        registration_type: str = "GICP",
        max_source_points: int = 2000,
        max_range_m: float = 40.0,
        max_iterations: int = 20,
        num_neighbors: int = 10,
        min_inlier_ratio: float = 0.3,
        max_correction_m: float = 1.0,
        max_correction_deg: float = 10.0,
        cache_size: int = 6,
        switch_margin_m: float = 1.0,
        degeneracy: str = "remap",
        degenerate_below: float = DEGENERATE_BELOW,
    ) -> None:
        poses = np.asarray(vertex_poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
            raise LocalizationError(f"vertex_poses must be (K>0, 4, 4), got {poses.shape}")
        if registration_type not in ("GICP", "PLANE_ICP", "ICP"):
            raise LocalizationError(f"unknown registration_type {registration_type!r}")
        if degeneracy not in ("remap", "detect"):
            raise LocalizationError(f"unknown degeneracy handling {degeneracy!r}")
        self.degeneracy = degeneracy
        self.degenerate_below = float(degenerate_below)
        self.vertex_poses = poses
        self._vertex_xy = poses[:, :2, 3].copy()
        self._submap_xyz = submap_xyz
        self.T_vehicle_sensor = _check_pose(T_vehicle_sensor, "T_vehicle_sensor")
        self._T_sensor_vehicle = np.linalg.inv(self.T_vehicle_sensor)
        self.voxel_m = float(voxel_m)
        self.max_correspondence_m = float(max_correspondence_m)
        self.registration_type = registration_type
        self.max_source_points = int(max_source_points)
        self.max_range_m = float(max_range_m)
        self.max_iterations = int(max_iterations)
        self.num_neighbors = int(num_neighbors)
        self.min_inlier_ratio = float(min_inlier_ratio)
        self.max_correction_m = float(max_correction_m)
        self.max_correction_rad = float(np.deg2rad(max_correction_deg))
        self._cache: OrderedDict[int, tuple[small_gicp.PointCloud, small_gicp.KdTree]] = (
            OrderedDict()
        )
        self._cache_size = int(cache_size)
        self.switch_margin_m = float(switch_margin_m)
        self._last_vertex: int | None = None
        self.failures = 0

    def nearest_vertex(self, xy: tuple[float, float]) -> int:
        """Teach vertex nearest to world ``xy``, searched near the previous one when known.

        The local search (5 back, 10 ahead) keeps a route that passes near itself from jumping
        to the wrong pass; the previous vertex is kept unless another is ``switch_margin_m``
        nearer.
        """
        d2 = np.sum((self._vertex_xy - np.asarray(xy, dtype=np.float64)) ** 2, axis=1)
        last = self._last_vertex
        if last is not None:
            lo = max(0, last - 5)
            hi = min(len(d2), last + 11)
            k = lo + int(np.argmin(d2[lo:hi]))
            if d2[k] > 25.0:  # lost (> 5 m): global search
                k = int(np.argmin(d2))
            elif np.sqrt(d2[last]) <= np.sqrt(d2[k]) + self.switch_margin_m:
                k = last  # hysteresis: keep the cached submap until another is clearly nearer
        else:
            k = int(np.argmin(d2))
        self._last_vertex = k
        return k

    def reset(self) -> None:
        """Forget the previous vertex: the next :meth:`nearest_vertex` searches globally.

        For a fresh start away from the last pose (a benchmark's independent scans); the loop
        never needs it.
        """
        self._last_vertex = None

    def prepare(self, k: int) -> None:
        """Preprocess (and cache) vertex k's submap now, e.g. before timing registrations."""
        self._target(k)

    def _target(self, k: int) -> tuple[small_gicp.PointCloud, small_gicp.KdTree]:
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        xyz = _check_points(self._submap_xyz(k), f"submap {k}").astype(np.float64)
        if len(xyz) < 10:
            raise LocalizationError(f"submap {k} has only {len(xyz)} points")
        target = small_gicp.preprocess_points(
            xyz, downsampling_resolution=self.voxel_m, num_neighbors=self.num_neighbors
        )
        self._cache[k] = target
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return target

    def _source(self, scan_xyz: np.ndarray) -> small_gicp.PointCloud | None:
        xyz = scan_xyz[np.einsum("ij,ij->i", scan_xyz, scan_xyz) < self.max_range_m**2]
        if len(xyz) < 50:
            return None
        # Fixed stride before voxelising: deterministic and ~10x cheaper than voxelising 131k;
        # the voxel grid then evens out the near-range density, leaving <= max_source_points.
        stride = max(1, len(xyz) // self.max_source_points)
        sub = np.ascontiguousarray(xyz[::stride], dtype=np.float64)
        source, _ = small_gicp.preprocess_points(
            sub, downsampling_resolution=self.voxel_m, num_neighbors=self.num_neighbors
        )
        return source

    def localize(
        self, scan_xyz_sensor: np.ndarray, T_world_vehicle_prior: np.ndarray
    ) -> LocalizationResult:
        """Estimate the vehicle pose from a scan and a prior.

        Args:
            scan_xyz_sensor: (N, 3) live points in the sensor frame [m] (float32/64).
            T_world_vehicle_prior: (4, 4) odometry prior of the vehicle pose.

        Returns:
            A :class:`LocalizationResult`; on rejection its pose is the prior.
        """
        t0 = time.perf_counter()
        scan = _check_points(scan_xyz_sensor, "scan_xyz_sensor")
        prior = _check_pose(T_world_vehicle_prior, "T_world_vehicle_prior")
        k = self.nearest_vertex((prior[0, 3], prior[1, 3]))
        T_world_vertex = self.vertex_poses[k]
        init = np.linalg.inv(T_world_vertex) @ prior @ self.T_vehicle_sensor
        aligned = self._align(k, scan, init)
        if aligned is None:
            self.failures += 1
            return LocalizationResult(prior, k, False, True, 0.0, 0.0, 0, _ms(t0))
        T_ts, converged, ratio, iterations, health, dims, remapped = aligned[:7]
        est = T_world_vertex @ T_ts @ self._T_sensor_vehicle
        delta = np.linalg.inv(prior) @ est
        corr_m = float(np.linalg.norm(delta[:3, 3]))
        corr_rad = float(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1.0, 1.0)))
        ok = (
            converged
            and ratio >= self.min_inlier_ratio
            and corr_m <= self.max_correction_m
            and corr_rad <= self.max_correction_rad
            and bool(np.all(np.isfinite(est)))
        )
        if not ok:
            self.failures += 1
        return LocalizationResult(
            est if ok else prior,
            k,
            converged,
            not ok,
            ratio,
            corr_m,
            iterations,
            _ms(t0),
            health,
            dims,
            remapped,
            aligned.H,
            aligned.cost,
            aligned.num_inliers,
            aligned.degeneracy,
        )

    def _align(self, k: int, scan: np.ndarray, init: np.ndarray) -> Aligned | None:
        """GICP of the scan (sensor frame) against submap k from ``init`` (``T_vertex_sensor``).

        None when the scan has too few points in range.
        """
        target, tree = self._target(k)
        source = self._source(scan)
        if source is None:
            return None
        res = small_gicp.align(
            target,
            source,
            tree,
            init_T_target_source=init,
            registration_type=self.registration_type,
            max_correspondence_distance=self.max_correspondence_m,
            max_iterations=self.max_iterations,
        )
        T_ts = np.asarray(res.T_target_source)
        deg = analyze(np.asarray(res.H), int(res.num_inliers), threshold=self.degenerate_below)
        remapped = self.degeneracy == "remap" and deg.dims > 0
        if remapped:
            T_ts = remap(init, T_ts, deg)
        ratio = res.num_inliers / max(source.size(), 1)
        return Aligned(T_ts, bool(res.converged), float(ratio), int(res.iterations), deg.health,
                       deg.dims, remapped, np.array(res.H, np.float64), float(res.error),
                       int(res.num_inliers), deg)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
