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
from collections.abc import Hashable

import numpy as np
from numpy.typing import NDArray

from lasersam.baselines import diff3d_baseline, pixel_baseline
from lasersam.config import LaserSAMConfig
from lasersam.detection import ChangeInstance, Detection, backproject_mask, empty_detection
from lasersam.prompts import MapIndex, component_prompts, diff_3d, pixel_difference_prompts
from lasersam.segmenters.base import Segmenter, make_segmenter
from lasersam.types import (
    LaserSAMError,
    PinholeCamera,
    PointCloud,
    check_pose,
    invert_pose,
    transform_points,
)
from lasersam.views import render_virtual_view


def mask_iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """IoU of two (H, W) bool masks: |a AND b| / |a OR b|; 0.0 when both are empty."""
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


def _as_cloud(name: str, cloud: object, check: bool = True) -> PointCloud:
    if isinstance(cloud, PointCloud):
        # PointCloud validated at construction; re-check in case arrays were edited in place
        if check and not np.isfinite(cloud.xyz).all():
            raise LaserSAMError(f"{name} holds NaN/inf points")
        return cloud
    if isinstance(cloud, np.ndarray):
        try:
            return PointCloud(cloud)
        except LaserSAMError as exc:
            raise LaserSAMError(f"{name}: {exc}") from exc
    raise LaserSAMError(f"{name} must be a lasersam.PointCloud, got {type(cloud).__name__}")


class LaserSAM:
    """The change detector. ``LaserSAM(config).detect(map, live, T_cam_map, T_cam_live)``."""

    def __init__(
        self, config: LaserSAMConfig | None = None, segmenter: Segmenter | None = None
    ) -> None:
        """Set up from a config; ``segmenter`` overrides ``config.segmenter`` (built lazily)."""
        self.config = config or LaserSAMConfig()
        c = self.config.camera
        self.camera = PinholeCamera(c.width, c.height, c.fov_u_deg, c.fov_v_deg)
        self._segmenter = segmenter
        self._map_cache: tuple[PointCloud, MapIndex] | None = None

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
        """The map's nearest-neighbour index, cached on the map object's identity."""
        if self._map_cache is None or self._map_cache[0] is not map_cloud:
            self._map_cache = (map_cloud, MapIndex(map_cloud.xyz, self.config.diff_threshold_m))
        return self._map_cache[1]

    def detect(
        self,
        map_cloud: PointCloud,
        live_cloud: PointCloud,
        T_cam_map: NDArray,
        T_cam_live: NDArray,
        map_key: Hashable | None = None,
    ) -> Detection:
        """Detect the live points that are new with respect to the map.

        Args:
            map_cloud: submap, map frame.
            live_cloud: live scan, sensor frame.
            T_cam_map: (4, 4) map -> camera.
            T_cam_live: (4, 4) sensor -> camera.
            map_key: optional name of the map view (same key = same map cloud and
                ``T_cam_map``); a segmenter may then reuse its embedding (``mobile_sam``).

        Returns:
            A :class:`Detection` (empty with a ``reason`` if the live cloud is empty or has no
            point in the camera view). Raises :class:`LaserSAMError` for bad input.
        """
        cfg = self.config
        t0 = time.perf_counter()
        cached = self._map_cache is not None and self._map_cache[0] is map_cloud
        map_cloud = _as_cloud("map_cloud", map_cloud, check=not cached)
        live_cloud = _as_cloud("live_cloud", live_cloud)
        T_cam_map = check_pose(T_cam_map, "T_cam_map")
        T_cam_live = check_pose(T_cam_live, "T_cam_live")
        n = len(live_cloud)
        if n == 0:
            return empty_detection(cfg.method, 0, "live cloud is empty")

        # 1. Virtual views.
        live = render_virtual_view(live_cloud, T_cam_live, self.camera, cfg.min_depth_m)
        if live.is_empty:
            return empty_detection(cfg.method, n, "no live point in the camera view",
                                   live_view=live)
        mview = render_virtual_view(map_cloud, T_cam_map, self.camera, cfg.min_depth_m, cull=True)
        t1 = time.perf_counter()
        timings = {"render": (t1 - t0) * 1e3}
        T_map_live = invert_pose(T_cam_map) @ T_cam_live
        index = None if cfg.method == "pixel_baseline" else self.map_index(map_cloud)

        base = dict(live_view=live, map_view=mview)
        if cfg.method == "pixel_baseline":
            changed, inst = pixel_baseline(live, mview, cfg.pixel_threshold,
                                           cfg.depth_tolerance_m)
            t2 = time.perf_counter()
            timings.update(prompts=0.0, segment=0.0, compare=(t2 - t1) * 1e3,
                           total=(t2 - t0) * 1e3)
            return Detection(cfg.method, changed, live.in_view, inst, timings=timings, **base)
        assert index is not None

        # 2. Prompts.
        diff = None
        if cfg.method == "3d_baseline" or cfg.prompts == "3d":
            diff = diff_3d(live_cloud.xyz, T_map_live, live, index, cfg.cluster_radius_m,
                           cfg.min_cluster_points, cfg.max_diff_depth_m)
        if cfg.method == "3d_baseline":
            assert diff is not None
            changed, inst = diff3d_baseline(diff, n)
            t2 = time.perf_counter()
            timings.update(prompts=0.0, segment=0.0, compare=(t2 - t1) * 1e3,
                           total=(t2 - t0) * 1e3)
            return Detection(cfg.method, changed, live.in_view, inst, timings=timings, **base)
        if diff is not None:
            prompts = component_prompts(diff.components, live, cfg.num_prompts,
                                        live_cloud.xyz, T_cam_live)
        else:
            prompts = pixel_difference_prompts(live, mview, cfg.num_prompts,
                                               cfg.prompt_window_px)
        t2 = time.perf_counter()
        timings["prompts"] = (t2 - t1) * 1e3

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
        ious = np.array([mask_iou(a, b) for a, b in zip(live_masks, map_masks, strict=True)])
        decided = np.zeros(len(prompts), bool)
        changed = np.zeros(n, bool)
        inst: list[ChangeInstance] = []
        for i in range(len(prompts)):
            area = float(live_masks[i].sum()) / (H * W)
            if ious[i] >= cfg.iou_threshold or area >= cfg.max_mask_area_fraction or area == 0:
                continue
            if any(inst_k.mask is not None and mask_iou(inst_k.mask, live_masks[i]) > 0.9
                   for inst_k in inst):
                decided[i] = True
                continue
            pts = backproject_mask(live_masks[i], live, cfg.depth_tolerance_m)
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
        t4 = time.perf_counter()
        timings.update(compare=(t4 - t3) * 1e3, total=(t4 - t0) * 1e3)
        return Detection(cfg.method, changed, live.in_view, inst, prompts=prompts,
                         live_masks=live_masks, map_masks=map_masks, ious=ious,
                         mask_changed=decided, timings=timings, **base)
