"""``lasersam bench perception``: median per-stage times of one LaserSAM detection.

A deterministic synthetic forest (ground, trees, a wall, an enclosing ring so every ray
returns) is scanned by a 128 x 1024 LiDAR: the live scan has 131072 points, the map is the
teach scans accumulated and subsampled to 300000 points; the live scene holds 3 new objects.
The map index and culling grid are built once (a warm-up call, as in a repeat run that
reuses a submap), then ``repeats`` detections are timed (wall clock per stage, medians; plus
the median process CPU time per detection). A second detector with the visibility evidence
off (``visibility.enabled`` and ``visibility.removed`` false) runs interleaved with the first,
on the same frame, so that on a shared machine both see the same load: ``*_no_visibility``
figures and ``visibility_ms`` (median of the per-repeat differences; the visibility test's
cost). Pin to one core for the one-core figure:
``taskset -c 0 lasersam bench perception --json``.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from lasersam.change import LaserSAM
from lasersam.config import LaserSAMConfig
from lasersam.detection import STAGES
from lasersam.metrics import pointwise_metrics
from lasersam.synthetic import (
    Box,
    Cylinder,
    camera_poses,
    forest_scene,
    perturb_pose,
    sensor_pose,
    teach_map,
)
from lasersam.types import PointCloud, T_cam_vehicle

LIVE_POINTS = 128 * 1024
MAP_POINTS = 300_000


def bench_scene(seed: int = 0) -> dict[str, Any]:
    """The benchmark's map, live scan, camera poses and ground truth (deterministic)."""
    rng = np.random.default_rng(seed)
    scene = forest_scene(rng, n_trees=40, ring_radius=60.0)
    teach = [sensor_pose(x, 0.0) for x in np.arange(-3.0, 14.0, 3.5)]
    map_cloud = teach_map(scene, teach, rng, max_points=MAP_POINTS)
    live_scene = scene.with_new(
        Box((9.0, -0.6, 0.0), (9.6, 0.4, 0.9), 200, 70.0),
        Cylinder(13.0, 1.2, 0.25, 1.8, 201, 50.0),
        Box((16.0, -3.0, 0.0), (16.5, -2.4, 0.7), 202, 90.0),
    )
    T_ws = sensor_pose(4.0, 0.0)
    live = live_scene.scan(perturb_pose(T_ws, rng, 0.02, 0.1), rng)
    T_cam_map, T_cam_live = camera_poses(T_ws, T_cam_vehicle())
    return {
        "map": map_cloud,
        "live": live,
        "T_cam_map": T_cam_map,
        "T_cam_live": T_cam_live,
        "truth": live_scene.changed_mask(live),
    }


DEFAULT_REPEATS = 30


def run_benchmark(
    *,
    repeats: int | None = None,
    seed: int = 0,
    segmenter: str | None = None,
    checkpoint: str | None = None,
) -> dict[str, Any]:
    """Time LaserSAM on the bench scene; medians per stage [ms] and the point IoU.

    Args:
        repeats: timed detections after the warm-up (default :data:`DEFAULT_REPEATS`).
        seed: seed of the bench scene.
        segmenter: segmenter name (default ``geometric``).
        checkpoint: its checkpoint (default ``$LASERSAM_SAM_CHECKPOINT``).
    """
    repeats = repeats or DEFAULT_REPEATS
    segmenter = segmenter or "geometric"
    checkpoint = checkpoint or os.environ.get("LASERSAM_SAM_CHECKPOINT")
    scene = bench_scene(seed)
    map_cloud: PointCloud = scene["map"]
    live: PointCloud = scene["live"]
    cfg = LaserSAMConfig(segmenter=segmenter, checkpoint=checkpoint)
    det = LaserSAM(cfg)
    off = cfg.model_copy(update={"visibility": cfg.visibility.model_copy(
        update={"enabled": False, "removed": False})})
    det_off = LaserSAM(off, segmenter=det.segmenter)  # same segmenter object (one SAM model)
    args = (map_cloud, live, scene["T_cam_map"], scene["T_cam_live"])
    first = det.detect(*args)  # warm-up
    first_off = det_off.detect(*args)
    t_first = first.timings["total"]
    runs, cpu, runs_off, cpu_off = [], [], [], []
    for _ in range(repeats):
        c0 = time.process_time()
        runs.append(det.detect(*args).timings)
        c1 = time.process_time()
        runs_off.append(det_off.detect(*args).timings)
        cpu.append((c1 - c0) * 1e3)
        cpu_off.append((time.process_time() - c1) * 1e3)
    med = {f"{k}_ms": round(float(np.median([r[k] for r in runs])), 3) for k in STAGES}
    m = pointwise_metrics(first.changed, scene["truth"], first.in_view)
    m_off = pointwise_metrics(first_off.changed, scene["truth"], first_off.in_view)
    diff = [a["total"] - b["total"] for a, b in zip(runs, runs_off, strict=True)]
    return {
        "live_points": len(live),
        "map_points": len(map_cloud),
        **med,
        "total_min_ms": round(float(min(r["total"] for r in runs)), 3),
        # CPU time of this process per detection: on a shared, oversubscribed machine the
        # wall-clock figures above include waiting for a core
        "total_cpu_ms": round(float(np.median(cpu)), 3),
        "first_call_ms": round(t_first, 3),
        "segmenter": segmenter,
        "repeats": repeats,
        "instances": len(first.instances),
        "point_iou": round(m["iou"], 4),
        "total_ms_no_visibility": round(float(np.median([r["total"] for r in runs_off])), 3),
        "total_cpu_ms_no_visibility": round(float(np.median(cpu_off)), 3),
        "visibility_ms": round(float(np.median(diff)), 3),
        "point_iou_no_visibility": round(m_off["iou"], 4),
    }
