"""``lasersam bench lidar``: Embree vs MuJoCo ray casting of one OS1-128 scan in the forest.

Builds ``scenarios/forest.toml`` (repeat phase: pedestrian included) with the vehicle at its
start pose, and times (all single-threaded: embreex casts rays one by one on the calling
thread; ``*_cpu_ms`` is process CPU time, less inflated than wall time on a shared machine):

- ``scan_ms``: median over ``repeats`` (default 20, after 3 warm-ups) of
  :meth:`sim.sensors.lidar.Lidar.cast_rays` with the Embree backend: all B x W rays of a scan (pose
  interpolation, ray generation, static scene, movers, struts; Python overhead included);
- ``reference_scan_ms``: the same call with the MuJoCo backend (``mj_multiRay``), median of 3;
- ``lidar_scan_ms``: the complete :meth:`sim.sensors.lidar.Lidar.scan` (noise, intensity, dropouts,
  ambient, labels) with Embree;
- ``embree_traversal_cpu_ms``: Embree alone on all B x W rays of the static scene (the floor);
- ``agreement``: fraction of rays where both backends miss or agree within 1 cm.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import load_scenario
from sim.sensors.lidar import Lidar
from sim.sensors.raycast import agreement_mask
from sim.world.build import build_world

FOREST = Path(__file__).resolve().parents[2] / "scenarios" / "forest.toml"
AGREE_TOL_M = 0.01


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int) -> tuple[float, float]:
    """Median wall and CPU time [ms] of ``fn()`` over ``repeats`` calls after ``warmup``."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall) * 1e3), float(np.median(cpu) * 1e3)


DEFAULT_REPEATS = 20


def run_benchmark(*, repeats: int | None = None, seed: int = 0) -> dict[str, Any]:
    """Run the LiDAR benchmark; returns a flat dict of figures (see the module docstring).

    ``repeats``: timed Embree scans (default :data:`DEFAULT_REPEATS`); ``seed``: LiDAR noise.
    """
    repeats = repeats or DEFAULT_REPEATS
    sc = load_scenario(FOREST)
    world = build_world(sc, "repeat")
    t0 = time.perf_counter()
    lidar = Lidar(world, sc.lidar, np.random.default_rng(seed))
    build_ms = (time.perf_counter() - t0) * 1e3
    ref = Lidar(world, sc.lidar.model_copy(update={"backend": "mujoco"}),
                np.random.default_rng(seed))
    T = lidar.T_world_sensor_now()
    t_start = float(world.data.time)

    scan_ms, scan_cpu_ms = _median_ms(lambda: lidar.cast_rays(T, T, t_start), repeats, 3)
    full_ms, full_cpu_ms = _median_ms(lambda: lidar.scan(T, T, t_start), repeats, 1)
    d_world = lidar.pattern.dirs.reshape(-1, 3) @ T[:3, :3].T
    d32 = np.ascontiguousarray(d_world, np.float32)
    o32 = np.ascontiguousarray(np.broadcast_to(T[:3, 3], d32.shape), np.float32)
    _, traverse_cpu_ms = _median_ms(lambda: lidar.caster.trace_static(o32, d32, 121.0),
                                    repeats, 1)
    reference_ms, reference_cpu_ms = _median_ms(lambda: ref.cast_rays(T, T, t_start), 3, 0)
    hits = lidar.cast_rays(T, T, t_start)
    ref_hits = ref.cast_rays(T, T, t_start)
    n_points = len(lidar.scan(T, T, t_start))
    rays = sc.lidar.beams * sc.lidar.columns
    return {
        "scenario": "forest",
        "rays": rays,
        "scan_ms": round(scan_ms, 2),
        "reference_scan_ms": round(reference_ms, 2),
        "speedup": round(reference_ms / scan_ms, 1),
        "agreement": round(float(agreement_mask(hits, ref_hits, AGREE_TOL_M).mean()), 5),
        "scan_cpu_ms": round(scan_cpu_ms, 2),
        "speedup_cpu": round(reference_cpu_ms / scan_cpu_ms, 1),
        "reference_cpu_ms": round(reference_cpu_ms, 2),
        "embree_traversal_cpu_ms": round(traverse_cpu_ms, 2),
        "lidar_scan_ms": round(full_ms, 2),
        "lidar_scan_cpu_ms": round(full_cpu_ms, 2),
        "points": n_points,
        "hit_fraction": round(float(np.mean(ref_hits.geom >= 0)), 4),
        "triangles": int(lidar.caster.triangles),
        "movers": len(world.info.movers),
        "scene_build_ms": round(build_ms, 1),
        "repeats": repeats,
    }
