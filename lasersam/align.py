"""LaserSAM's self-check: the map-to-live pose refined from the two clouds before rendering.

The detector is handed a live pose it cannot trust blindly: the localization's (with its own
error), a sweep's perturbed one, or a teach vertex's. Nothing else tells it how far off that
pose is. A misaligned map shifts every static surface in the virtual views and in 3D; with
0.2 m / 1 deg of error the default's IoU fell to about 30% (issue 33), because walls and trunks
then look new.

So before anything is rendered the detector registers the live scan to the map itself:
small_gicp's point-to-plane ICP of a fixed-stride subset of the live points (sensor frame,
about ``max_points`` within ``max_range_m``) against the map (map frame, voxelised at
``voxel_m`` with its normals, prepared once per map object), from the pose it was handed.
Point to plane, not GICP: the live points need no covariances of their own, so the per-frame
cost is the registration alone (on the 2-core EPYC: ~1.7 ms for ~1250 points and 3 iterations
against ~3 ms for GICP with its source preprocessing, the same IoU on the pose-error sweep;
1000 points instead of 1500 lost nothing there either). The result is accepted only when

- it converged (or, unconverged, a few more iterations move it less than 5 cm / 0.3 deg), with
  at least ``min_inlier_ratio`` of the source points matched;
- the correction is at most ``max_correction_m`` / ``max_correction_deg`` (1 m, 10 deg: a
  larger one is a wrong basin, not a refinement);
- (LaserSAM asks this too) at least as many of the registered points lie within the difference
  threshold of the map through the refined pose as through the given one: a registration that
  slid along rolling ground or a row of trees makes fewer agree, however well it converged.
  On steep ground a vehicle rocking on its springs tilts by degrees between scans; the
  localization's prior lags, and there the check is what corrects the pitch (up to 5.7 deg in
  ``steep_hills``);

and it keeps the pose it was given along the directions the scene does not constrain (the
Hessian's eigen-analysis, :mod:`lasersam.degeneracy`, solution remapping, with point-to-plane's
scale: a unit normal gives at most 1 per inlier, and ``degenerate_below`` = 0.003 is a direction
almost no surface faces; the pose-error sweep's scenes have 0.01 or more): an open field cannot
say where on it the robot is, and there a shift changes little the detector could see anyway.

Changed objects are a small share of a scan and most of their points lie off the map's
surfaces: the correspondence gate (``max_correspondence_m``) keeps them from pulling the pose.
The alignment's residual error is what the static surfaces leave: a centimetre or two, inside
the detector's own tolerances, so an accepted alignment without blind directions replaces
whatever pose sigma the caller told (:meth:`lasersam.change.LaserSAM.detect`); a rejected one,
or one with blind directions, keeps the caller's sigma.

Deterministic: one thread, a fixed stride, the same inputs give the same bits.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import small_gicp
from numpy.typing import NDArray

from lasersam.degeneracy import analyze, remap


@dataclass(frozen=True)
class Alignment:
    """One self-check.

    Attributes:
        applied: the refined pose was used (else the given one).
        T_map_live: (4, 4) the pose used (refined when ``applied``).
        correction_m, correction_deg: translation [m] and rotation angle [deg] between the
            given and the refined pose (what it would have corrected, applied or not).
        inlier_ratio: matched source points / source points.
        iterations: the registration's iterations.
        blind_dims: directions the scene leaves unconstrained (their update was dropped).
        health: the information per inlier of the weakest direction [1/m^2]
            (:class:`lasersam.degeneracy.Degeneracy`).
        agree_before, agree_after: the registered points' fraction that agrees with the map
            through the given and the refined pose (NaN: not asked).
        reason: why it was not applied ("" when applied).
        time_ms: its wall time, the map's preprocessing included when it ran.
    """

    applied: bool
    T_map_live: NDArray[np.float64]
    correction_m: float = 0.0
    correction_deg: float = 0.0
    inlier_ratio: float = 0.0
    iterations: int = 0
    blind_dims: int = 0
    health: float = 0.0
    agree_before: float = float("nan")
    agree_after: float = float("nan")
    reason: str = ""
    time_ms: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The figures as a JSON-ready dict (no pose)."""
        return {"applied": self.applied, "correction_m": round(self.correction_m, 4),
                "correction_deg": round(self.correction_deg, 4),
                "inlier_ratio": round(self.inlier_ratio, 3), "iterations": self.iterations,
                "blind_dims": self.blind_dims, "health": round(self.health, 3),
                "agree": [None if np.isnan(v) else round(v, 4)
                          for v in (self.agree_before, self.agree_after)],
                "reason": self.reason,
                "time_ms": round(self.time_ms, 3)}


def pose_change(T_a: NDArray, T_b: NDArray) -> tuple[float, float]:
    """Translation [m] and rotation angle [deg] of ``inv(T_a) @ T_b``."""
    d = np.linalg.inv(T_a) @ T_b
    ang = np.arccos(np.clip((np.trace(d[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
    return float(np.linalg.norm(d[:3, 3])), float(np.rad2deg(ang))


class SelfCheck:
    """The map-to-live registration of one detector, its map target cached per map object.

    Args: the fields of :class:`lasersam.config.SelfCheckConfig` (voxel_m, max_points,
    max_range_m, max_correspondence_m, max_iterations, min_inlier_ratio, max_correction_m,
    max_correction_deg, degenerate_below).
    """

    def __init__(self, *, voxel_m: float = 0.5, max_points: int = 1000, max_range_m: float = 30.0,
                 max_correspondence_m: float = 1.0, max_iterations: int = 20,
                 min_inlier_ratio: float = 0.5, max_correction_m: float = 1.0,
                 max_correction_deg: float = 10.0,
                 degenerate_below: float = 0.003) -> None:
        self.voxel_m = float(voxel_m)
        self.max_points = int(max_points)
        self.max_range_m = float(max_range_m)
        self.max_correspondence_m = float(max_correspondence_m)
        self.max_iterations = int(max_iterations)
        self.min_inlier_ratio = float(min_inlier_ratio)
        self.max_correction_m = float(max_correction_m)
        self.max_correction_deg = float(max_correction_deg)
        self.degenerate_below = float(degenerate_below)
        self._target: tuple[object, Any, Any] | None = None  # (map object, cloud, tree)
        self._surfaces: tuple[NDArray, NDArray] | None = None  # the target's points, normals

    def target(self, map_key: object, map_xyz: NDArray) -> tuple[Any, Any] | None:
        """The map's small_gicp cloud (normals) and tree, once per ``map_key`` (None: too few)."""
        if self._target is None or self._target[0] is not map_key:
            xyz = np.ascontiguousarray(map_xyz, np.float64)
            cloud = tree = None
            if len(xyz) >= 50:
                cloud, tree = small_gicp.preprocess_points(
                    xyz, downsampling_resolution=self.voxel_m, num_neighbors=10)
            self._target = (map_key, cloud, tree)
            self._surfaces = None if cloud is None else (  # copied out once, not per frame
                np.asarray(cloud.points())[:, :3], np.asarray(cloud.normals())[:, :3])
        _, cloud, tree = self._target
        return None if cloud is None else (cloud, tree)

    def on_surface(self, map_key: object, map_xyz: NDArray, xyz_map: NDArray,
                   radius_m: float, plane_m: float) -> NDArray[np.bool_]:
        """(M,) bool: map-frame points on the map's surface between its samples.

        True where the nearest voxel of the map target is within ``radius_m`` and the point
        lies within ``plane_m`` of that voxel's tangent plane (LaserSAM's surface test,
        :meth:`lasersam.change.LaserSAM._on_surface`).
        """
        out = np.zeros(len(xyz_map), bool)
        target = self.target(map_key, map_xyz)
        if target is None or not len(xyz_map):
            return out
        idx, sq = target[1].batch_nearest_neighbor_search(
            np.ascontiguousarray(xyz_map, np.float64))
        idx, sq = np.asarray(idx, np.int64).reshape(-1), np.asarray(sq).reshape(-1)
        ok = (idx >= 0) & (sq <= radius_m ** 2)
        if ok.any():
            pts, nrm = self._surfaces
            d = np.einsum("ij,ij->i", xyz_map[ok] - pts[idx[ok]], nrm[idx[ok]])
            out[ok] = np.abs(d) <= plane_m
        return out

    def source(self, live_xyz: NDArray) -> Any | None:
        """The live points registered: a fixed stride of those in range (None: too few).

        Strided to ``4 max_points``, the ones within ``max_range_m`` kept, strided again to at
        most ``max_points`` (deterministic; cheap before anything touches 131k points). Point
        to plane needs no covariances of its own: the points go in as they are.
        """
        xyz = np.asarray(live_xyz)
        sub = xyz[:: max(1, len(xyz) // (4 * self.max_points))]
        sub = sub[np.einsum("ij,ij->i", sub, sub) < self.max_range_m ** 2]
        sub = sub[:: max(1, int(np.ceil(len(sub) / self.max_points)))]
        if len(sub) < 50:
            return None
        return small_gicp.PointCloud(np.ascontiguousarray(sub, np.float64))

    def _settled(self, target: tuple[Any, Any], src: Any, T: NDArray) -> bool:
        """Whether an unconverged answer ``T`` is a settled one.

        A few more iterations from it move it less than 5 cm and 0.3 deg (the registration's
        own epsilons are 1 mm and 0.1 deg; a solution oscillating below them at a surface's
        discretisation is a solution).
        """
        res = small_gicp.align(target[0], src, target[1], init_T_target_source=T,
                               registration_type="PLANE_ICP",
                               max_correspondence_distance=self.max_correspondence_m,
                               max_iterations=5, num_threads=1)
        dm, dd = pose_change(T, np.asarray(res.T_target_source, np.float64))
        return dm < 0.05 and dd < 0.3

    def align(self, map_key: object, map_xyz: NDArray, live_xyz: NDArray,
              T_map_live: NDArray,
              agreement: Callable[[NDArray], NDArray] | None = None) -> Alignment:
        """Refine ``T_map_live`` (4, 4): live sensor frame -> map frame. See the module doc.

        ``agreement``: optional ``(M, 3) map-frame points -> (M,) bool``, the points the caller
        counts as on the map (LaserSAM: within its difference threshold). Given, a refined
        pose is used only when at least as many of the registered points agree with the map
        through it as through the given pose (less 0.5 points of the percentage): a
        registration that slid into another basin (rolling ground, a row of trees) makes
        fewer of them agree, however well it converged.
        """
        t0 = time.perf_counter()
        T0 = np.asarray(T_map_live, np.float64)

        def keep(reason: str, **kw: Any) -> Alignment:
            return Alignment(False, T0, reason=reason,
                             time_ms=(time.perf_counter() - t0) * 1e3, **kw)

        target = self.target(map_key, map_xyz)
        if target is None:
            return keep("map has too few points")
        src = self.source(live_xyz)
        if src is None:
            return keep("live scan has too few points in range")
        res = small_gicp.align(target[0], src, target[1], init_T_target_source=T0,
                               registration_type="PLANE_ICP",
                               max_correspondence_distance=self.max_correspondence_m,
                               max_iterations=self.max_iterations, num_threads=1)
        T = np.asarray(res.T_target_source, np.float64)
        n = int(res.num_inliers)
        ratio = n / max(src.size(), 1)
        deg = analyze(np.asarray(res.H), n, threshold=self.degenerate_below)
        if deg.dims:
            T = remap(T0, T, deg) if deg.dims < 6 else T0
        dm, dd = pose_change(T0, T)
        kw = dict(correction_m=dm, correction_deg=dd, inlier_ratio=float(ratio),
                  iterations=int(res.iterations), blind_dims=deg.dims, health=deg.health)
        if not res.converged and not self._settled(target, src, T):
            return keep("did not converge", **kw)
        if ratio < self.min_inlier_ratio:
            return keep(f"inlier ratio {ratio:.2f} < {self.min_inlier_ratio}", **kw)
        if dm > self.max_correction_m or dd > self.max_correction_deg:
            return keep(f"correction {dm:.2f} m / {dd:.1f} deg beyond the gate", **kw)
        if agreement is not None:
            pts = np.asarray(src.points())[:, :3]
            before = float(np.mean(agreement(pts @ T0[:3, :3].T + T0[:3, 3])))
            after = float(np.mean(agreement(pts @ T[:3, :3].T + T[:3, 3])))
            kw.update(agree_before=before, agree_after=after)
            if after < before - 0.005:
                return keep(f"fewer points agree with the map ({after:.3f} < {before:.3f})",
                            **kw)
        return Alignment(True, T, time_ms=(time.perf_counter() - t0) * 1e3, **kw)
