"""LaserSAM change detection: render -> prompt -> segment -> compare -> back-project.

Map points are in the map frame, live points in the sensor frame; ``T_cam_map`` and
``T_cam_live`` (4, 4) map each into the virtual camera frame (z forward, x right, y down).

Decision per prompt (paper, "Detecting Changes"): the segmenter's masks at the same prompt
in the live and the map view are compared; the prompt's object is *changed* when

1. IoU(live mask, map mask) < ``iou_threshold`` (an empty map mask gives IoU 0),
2. the live mask covers less than ``max_mask_area_fraction`` of the image (big background
   regions are not objects), and
3. (``check_3d``) at least ``min_off_map_fraction`` of the mask's live points lie farther than
   ``diff_threshold_m`` from the map (the clouds differ in 3D, not only in projection).

With ``large_masks = "cut"`` a changed mask of a 3D prompt (every one with ``cut_masks =
"all"``, else only those over the area rule) keeps only its live points within
``cut_radius_m`` of its prompt's 3D-difference component (no leak into the ground or a wall).
With ``keep_3d_evidence`` (and the visibility evidence on), a 3D-difference component whose
points are mostly short returns (``keep_min_short_fraction``) is changed whatever the masks
say (objects sharing a component get one prompt; the detector never reports less than its 3D
evidence).

Changed live points are those back-projected from changed masks (pixels holding a real live
measurement; see :func:`lasersam.detection.backproject_mask`); each changed mask is one
instance (a mask repeating an earlier instance's mask, IoU > 0.9, is merged into it).

The 3D difference (3D prompts, 3D check, 3D baseline) covers live points in the view up to
``max_diff_depth_m`` camera depth (default 30 m, the hue range and beyond the planning
horizon); farther points are never changed.

Cached across calls: the map's nearest-neighbour index (KD-tree + voxel set), keyed on the
identity of the map ``PointCloud`` object (the cache holds a reference to it), and the map's
frustum-culling cell grid (:func:`lasersam.views.render_virtual_view`, ``cull=True``); pass
the same object for the same submap.
"""

from __future__ import annotations

import time
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.align import Alignment, SelfCheck
from lasersam.baselines import diff3d_baseline, pixel_baseline
from lasersam.cloud_evidence import cloud_visibility, removed_objects
from lasersam.config import LaserSAMConfig, SelfCheckConfig, as_config, check_pose_covariance
from lasersam.detection import ChangeInstance, Detection, backproject_mask, empty_detection
from lasersam.map_index import MapIndex
from lasersam.parallel import beside, single_threaded_blas
from lasersam.prompts import (
    Diff3D,
    component_prompts,
    cut_to_evidence,
    diff_3d,
    map_distances,
    pixel_difference_prompts,
    track_prompts,
)
from lasersam.segmenters.base import Segmenter, make_segmenter
from lasersam.types import (
    LaserSAMError,
    PinholeCamera,
    PointCloud,
    as_point_cloud,
    check_pose,
    invert_pose,
    transform_points,
)
from lasersam.views import VirtualView, render_virtual_view
from lasersam.visibility import keep_3d_evidence


def mask_iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """IoU of two (H, W) bool masks: |a AND b| / |a OR b|; 0.0 when both are empty."""
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


class LaserSAM:
    """The change detector. ``LaserSAM(config).detect(map, live, T_cam_map, T_cam_live)``."""

    def __init__(
        self,
        config: LaserSAMConfig | Mapping[str, Any] | None = None,
        segmenter: Segmenter | None = None,
    ) -> None:
        """Set up from a config; ``segmenter`` overrides ``config.segmenter`` (built lazily).

        ``config`` is a :class:`LaserSAMConfig`, a mapping of its fields (validated into one;
        a bad or unknown key raises :class:`LaserSAMError`, a ``ValueError``, naming it) or
        None (the defaults). Anything else, or a ``segmenter`` that is not a
        :class:`~lasersam.segmenters.base.Segmenter`, raises ``TypeError``.
        """
        self.config = as_config(config)
        if segmenter is not None and not isinstance(segmenter, Segmenter):
            raise TypeError(
                f"LaserSAM segmenter must be a lasersam Segmenter or None, "
                f"got {type(segmenter).__name__}"
            )
        c = self.config.camera
        self.camera = PinholeCamera(c.width, c.height, c.fov_u_deg, c.fov_v_deg)
        self._segmenter = segmenter
        self._map_cache: tuple[PointCloud, MapIndex] | None = None
        self._for_sensor: tuple[LaserSAMConfig, LaserSAMConfig] | None = None
        # (its config, the self-check): its map target cached per map object
        self._self_checker: tuple[SelfCheckConfig, SelfCheck] | None = None
        # the last detection's prompts stage in parts [ms] (lasersam bench perception): the
        # visibility test, the 3D difference (its map lookups ran beside it), the prompt points
        self.prompt_parts: dict[str, float] = {}

    @property
    def segmenter(self) -> Segmenter:
        """The segmenter, built from the config on first use."""
        if self._segmenter is None:
            cfg = self.config
            if cfg.segmenter == "geometric":
                self._segmenter = make_segmenter(
                    "geometric", camera=self.camera, **cfg.geometric.model_dump()
                )
            else:
                self._segmenter = make_segmenter(
                    cfg.segmenter, checkpoint=cfg.checkpoint, device=cfg.device
                )
        return self._segmenter

    def map_index(self, map_cloud: PointCloud) -> MapIndex:
        """The map's nearest-neighbour index, cached on the map object and the threshold."""
        thr = self.config.diff_threshold_m
        if self._map_cache is None or self._map_cache[0] is not map_cloud \
                or self._map_cache[1].threshold_m != thr:
            self._map_cache = (map_cloud, MapIndex(map_cloud.xyz, thr))
        return self._map_cache[1]

    def detect(
        self,
        map_cloud: PointCloud,
        live_cloud: PointCloud,
        T_cam_map: NDArray,
        T_cam_live: NDArray,
        map_key: Hashable | None = None,
        no_return_dirs: NDArray | None = None,
        T_world_map: NDArray | None = None,
        pose_sigma: tuple[float, float] | None = None,
        track_points: NDArray | None = None,
        pose_cov: NDArray | None = None,
    ) -> Detection:
        """Detect the live points that are new with respect to the map.

        The call of :class:`lasersam.detectors.ChangeDetector`.

        Args:
            map_cloud: submap, map frame.
            live_cloud: live scan, sensor frame.
            T_cam_map: (4, 4) map -> camera.
            T_cam_live: (4, 4) sensor -> camera.
            map_key: optional name of the map view (same key = same map cloud and
                ``T_cam_map``); a segmenter may then reuse its embedding (``mobile_sam``).
            no_return_dirs: optional (K, 3) directions (sensor frame) of the rays that
                returned nothing (an Ouster's zero-range pixels): evidence for removed objects
                with nothing but sky behind them (:func:`lasersam.visibility.visibility_evidence`).
            T_world_map: the map frame's pose in the teach's world frame (the protocol's;
                LaserSAM does not need it).
            pose_sigma: optional (translation [m], yaw [deg]) 1-sigma uncertainty of the live
                pose against the map (e.g. from the localization's covariance); None: the
                config's ``pose_sigma_m`` / ``pose_sigma_deg``. The tolerances widen with it
                (:meth:`~lasersam.config.LaserSAMConfig.with_pose_uncertainty`).
            track_points: optional (K, 3) tracked objects' predicted centroids, live sensor
                frame: prompts beside the difference ones (:func:`lasersam.prompts.track_prompts`).
            pose_cov: optional (3, 3) covariance of the live pose's planar error against the
                map, over (x [m], y [m], yaw [rad]) in the live sensor frame (e.g. the
                localization's, :func:`sim.robot.covariance.sensor_covariance`); it replaces
                ``pose_sigma``, and the tolerances widen along its uncertain directions only
                (:meth:`~lasersam.config.LaserSAMConfig.with_pose_covariance`).

        Returns:
            A :class:`Detection` (empty with a ``reason`` if the live cloud is empty or has no
            point in the camera view). Raises :class:`LaserSAMError` for bad input.
        """
        base = self.config
        sm, sd = (base.pose_sigma_m, base.pose_sigma_deg) if pose_sigma is None else pose_sigma
        if not (np.isfinite(sm) and np.isfinite(sd) and sm >= 0 and sd >= 0):
            raise LaserSAMError(f"pose_sigma must be finite and >= 0, got {pose_sigma}")
        pose = (float(sm), float(sd)) if pose_cov is None else check_pose_covariance(pose_cov)
        try:
            with single_threaded_blas():  # lasersam.parallel: spinning BLAS workers steal a core
                return self._detect(map_cloud, live_cloud, T_cam_map, T_cam_live, map_key,
                                    no_return_dirs, track_points, pose)
        finally:
            self.config = base  # _detect sets this call's config (the steps read self.config)

    def _detect(
        self,
        map_cloud: PointCloud,
        live_cloud: PointCloud,
        T_cam_map: NDArray,
        T_cam_live: NDArray,
        map_key: Hashable | None,
        no_return_dirs: NDArray | None,
        track_points: NDArray | None = None,
        pose: tuple[float, float] | NDArray = (0.0, 0.0),
    ) -> Detection:
        base = self._sensor_config()
        t0 = time.perf_counter()
        self.prompt_parts = {}
        cached = self._map_cache is not None and self._map_cache[0] is map_cloud
        map_cloud = as_point_cloud("map_cloud", map_cloud, check=not cached)
        live_cloud = as_point_cloud("live_cloud", live_cloud)
        T_cam_map = check_pose(T_cam_map, "T_cam_map")
        T_cam_live = check_pose(T_cam_live, "T_cam_live")
        n = len(live_cloud)
        if no_return_dirs is not None:
            no_return_dirs = np.asarray(no_return_dirs, np.float64)
            if no_return_dirs.size and (no_return_dirs.ndim != 2 or no_return_dirs.shape[1] != 3
                                        or not np.all(np.isfinite(no_return_dirs))):
                raise LaserSAMError(f"no_return_dirs must be finite (K, 3) directions, got "
                                    f"shape {no_return_dirs.shape}")
        if n == 0:
            return empty_detection(base.method, 0, "live cloud is empty")

        # 0. Self-check: the map-to-live pose refined from the two clouds (lasersam.align).
        aligned = None
        if base.self_check.enabled and base.method == "lasersam":
            T_cam_map, T_cam_live, aligned = self._self_check(
                map_cloud, live_cloud, T_cam_map, T_cam_live, map_key)
            if aligned.applied and aligned.blind_dims == 0:
                pose = (0.0, 0.0)  # the registration's residual is within the tolerances
        self.config = cfg = (base.with_pose_uncertainty(*pose) if isinstance(pose, tuple)
                             else base.with_pose_covariance(pose))
        t_align = time.perf_counter()

        # 1. Virtual views (the map's on the worker thread).
        pending = beside(render_virtual_view, map_cloud, T_cam_map, self.camera,
                         cfg.min_depth_m, cull=True)
        live = render_virtual_view(live_cloud, T_cam_live, self.camera, cfg.min_depth_m)
        mview = pending.result()
        if live.is_empty:
            return empty_detection(cfg.method, n, "no live point in the camera view",
                                   live_view=live, alignment=aligned)
        t1 = time.perf_counter()
        timings = {"self_check": (t_align - t0) * 1e3, "render": (t1 - t_align) * 1e3}
        T_map_live = invert_pose(T_cam_map) @ T_cam_live
        index = None if cfg.method == "pixel_baseline" else self.map_index(map_cloud)

        base = dict(live_view=live, map_view=mview, alignment=aligned)
        if cfg.method == "pixel_baseline":
            changed, inst = pixel_baseline(live, mview, cfg.pixel_threshold,
                                           cfg.depth_tolerance_m)
            t2 = time.perf_counter()
            timings.update(prompts=0.0, segment=0.0, compare=(t2 - t1) * 1e3,
                           total=(t2 - t0) * 1e3)
            return Detection(cfg.method, changed, live.in_view, inst, timings=timings, **base)
        assert index is not None

        # 2. Evidence and prompts.
        diff = None
        vis = None
        distances = None
        want_3d = cfg.method == "3d_baseline" or cfg.prompts == "3d"
        if want_3d:  # the map lookups on the worker thread, beside the visibility test
            distances = beside(map_distances, live_cloud.xyz, T_map_live, live, index,
                               cfg.max_diff_depth_m)
        if cfg.method == "lasersam" and (cfg.visibility.enabled or cfg.visibility.removed):
            vis = cloud_visibility(cfg, live_cloud, map_cloud, live, mview, T_map_live, index,
                                   no_return_dirs, worker_free=distances is None)
        t_vis = time.perf_counter()
        if distances is not None:
            use = vis is not None and cfg.visibility.enabled
            dist = distances.result()
            never = vis.revealed if use else None
            if cfg.method == "lasersam" and cfg.surface_radius_m > 0:  # between sparse rings
                cand, xyz_map, d = dist
                ask = d > index.threshold_m
                if use:
                    ask |= vis.short[cand]
                on = np.zeros(n, bool)
                on[cand[ask]] = self._on_surface(map_cloud, xyz_map[ask])
                never = on if never is None else (never | on)
            diff = diff_3d(live_cloud.xyz, T_map_live, live, index, cfg.cluster_radius_m,
                           cfg.min_cluster_points, cfg.max_diff_depth_m,
                           also_off_map=vis.short if use else None,
                           never_off_map=never, distances=dist)
        if cfg.method == "3d_baseline":
            assert diff is not None
            changed, inst = diff3d_baseline(diff, n)
            t2 = time.perf_counter()
            timings.update(prompts=0.0, segment=0.0, compare=(t2 - t1) * 1e3,
                           total=(t2 - t0) * 1e3)
            return Detection(cfg.method, changed, live.in_view, inst, timings=timings,
                             off_map=diff.off_map(n), **base)
        t_diff = time.perf_counter()
        sources = np.zeros(0, np.int64)
        if diff is not None:
            prompts, sources = component_prompts(diff.components, live, cfg.num_prompts,
                                                 live_cloud.xyz, T_cam_live, with_sources=True)
        else:
            prompts = pixel_difference_prompts(live, mview, cfg.num_prompts,
                                               cfg.prompt_window_px)
        tp = np.zeros((0, 2), np.int64) if track_points is None else track_prompts(  # last:
            track_points, live, T_cam_live, prompts, cfg.prompt_window_px, cfg.min_depth_m)
        prompts = np.vstack([prompts, tp])  # no source: never cut, a large one rejected
        t2 = time.perf_counter()
        timings["prompts"] = (t2 - t1) * 1e3
        self.prompt_parts = {"visibility": (t_vis - t1) * 1e3, "difference": (t_diff - t_vis) * 1e3,
                             "points": (t2 - t_diff) * 1e3}

        # 3. Segment both views at the same prompts.
        H, W = self.camera.shape
        seg = self.segmenter
        if len(prompts):
            live_masks, map_masks = seg.segment_pair(live, mview, prompts, map_key=map_key)
        else:
            live_masks = map_masks = np.zeros((0, H, W), bool)
        t3 = time.perf_counter()
        timings["segment"] = (t3 - t2) * 1e3

        # 4. Compare masks, 3D check, back-project.
        off_map = diff.off_map(n) if diff is not None else None
        if off_map is None and vis is not None and cfg.visibility.enabled:
            off_map = vis.short  # pixel prompts: the 3D check still sees short returns
        changed, inst, decided, ious = self._compare_masks(
            prompts, sources, live_masks, map_masks, live, live_cloud, diff, off_map, index,
            T_map_live)
        if cfg.keep_3d_evidence and diff is not None and vis is not None \
                and cfg.visibility.enabled:
            keep_3d_evidence(diff, vis, changed, inst, cfg.keep_min_short_fraction)
        removed, removed_inst = removed_objects(cfg, vis, map_cloud, live_cloud, T_map_live, index)
        t4 = time.perf_counter()
        timings.update(compare=(t4 - t3) * 1e3, total=(t4 - t0) * 1e3)
        return Detection(cfg.method, changed, live.in_view, inst, prompts=prompts,
                         live_masks=live_masks, map_masks=map_masks, ious=ious,
                         mask_changed=decided, timings=timings, removed=removed,
                         removed_instances=removed_inst, off_map=off_map,
                         track_prompts=len(tp), **base)

    def _sensor_config(self) -> LaserSAMConfig:
        """``config.for_sensor()``, kept while the config is the same object."""
        if self._for_sensor is None or self._for_sensor[0] is not self.config:
            self._for_sensor = (self.config, self.config.for_sensor())
        return self._for_sensor[1]

    def _checker(self) -> SelfCheck:
        """The self-check (its map target: the map voxelised with normals, per map object)."""
        sc = self.config.self_check
        if self._self_checker is None or self._self_checker[0] != sc:
            self._self_checker = (sc, SelfCheck(**sc.model_dump(exclude={"enabled"})))
        return self._self_checker[1]

    def _on_surface(self, map_cloud: PointCloud, xyz_map: NDArray) -> NDArray[np.bool_]:
        """(M,) bool: map-frame points on a sampled map surface between its samples.

        A sparse LiDAR samples a surface in rings: a live point between two of the map's rings
        is farther than ``diff_threshold_m`` from every map point, and the map's range along its
        ray may come from the next ring. It is on the surface when the nearest point of the
        map's voxelised cloud (the self-check's target, with its normals) is within
        ``surface_radius_m`` and the point lies within ``surface_plane_m`` of that voxel's
        tangent plane. An object standing on the ground or before a wall rises off the plane.
        """
        cfg = self.config
        return self._checker().on_surface(map_cloud, map_cloud.xyz, xyz_map,
                                          cfg.surface_radius_m, cfg.surface_plane_m)

    def _self_check(self, map_cloud: PointCloud, live_cloud: PointCloud, T_cam_map: NDArray,
                    T_cam_live: NDArray, map_key: Hashable | None
                    ) -> tuple[NDArray, NDArray, Alignment]:
        """The camera chain through the self-checked map-to-live pose, and the check.

        The refined pose moves the map's view (``T_cam_map``), unless the caller keys the map
        view (``map_key``: one map view, one map embedding per key, e.g. the camera at a teach
        vertex): then the live view moves instead. Either way the camera stays where the caller
        put it relative to the cloud it did not correct.
        """
        T_map_live = invert_pose(T_cam_map) @ T_cam_live
        index = self.map_index(map_cloud)

        def agreement(xyz_map: NDArray) -> NDArray[np.bool_]:  # within the difference threshold
            return np.isfinite(index.distance(xyz_map))

        a = self._checker().align(map_cloud, map_cloud.xyz, live_cloud.xyz, T_map_live,
                                  agreement)
        if not a.applied:
            return T_cam_map, T_cam_live, a
        if map_key is None:
            return T_cam_live @ invert_pose(a.T_map_live), T_cam_live, a
        return T_cam_map, T_cam_map @ a.T_map_live, a

    def _compare_masks(
        self,
        prompts: NDArray[np.int64],
        sources: NDArray[np.int64],
        live_masks: NDArray[np.bool_],
        map_masks: NDArray[np.bool_],
        live: VirtualView,
        live_cloud: PointCloud,
        diff: Diff3D | None,
        off_map: NDArray[np.bool_] | None,
        index: MapIndex,
        T_map_live: NDArray,
    ) -> tuple[NDArray[np.bool_], list[ChangeInstance], NDArray[np.bool_], NDArray[np.float64]]:
        """Step 4: compare the masks at each prompt, cut back to evidence, 3D check.

        Returns (changed (N_live,) bool, instances, decided (k,) bool, ious (k,)).
        """
        cfg = self.config
        H, W = self.camera.shape
        n = len(live_cloud)
        ious = np.array([mask_iou(a, b) for a, b in zip(live_masks, map_masks, strict=True)])
        decided = np.zeros(len(prompts), bool)
        changed = np.zeros(n, bool)
        inst: list[ChangeInstance] = []
        for i in range(len(prompts)):
            area = float(live_masks[i].sum()) / (H * W)
            if ious[i] >= cfg.iou_threshold or area == 0:
                continue
            large = area >= cfg.max_mask_area_fraction
            if large and (cfg.large_masks == "reject" or i >= len(sources)):
                continue
            if any(inst_k.mask is not None and mask_iou(inst_k.mask, live_masks[i]) > 0.9
                   for inst_k in inst):
                decided[i] = True
                continue
            pts = backproject_mask(live_masks[i], live, cfg.depth_tolerance_m)
            cut = large or (cfg.large_masks == "cut" and cfg.cut_masks == "all"
                            and i < len(sources))
            if cut:  # near, large object or a leak into ground/wall: cut back to evidence
                assert diff is not None
                pts = cut_to_evidence(pts, diff.components[sources[i]], live_cloud.xyz,
                                      cfg.cut_radius_m)
            if len(pts) == 0:
                continue
            if off_map is None:
                d_pts = index.distance(transform_points(T_map_live, live_cloud.xyz[pts]))
                frac = float(np.mean(d_pts > index.threshold_m))
            else:
                frac = float(np.mean(off_map[pts]))
            if cfg.check_3d and frac < cfg.min_off_map_fraction:
                continue
            decided[i] = True
            changed[pts] = True
            inst.append(ChangeInstance(pts, live_masks[i], prompts[i], float(ious[i]), area,
                                       frac))
        return changed, inst, decided, ious
