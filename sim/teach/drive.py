"""Teach pass: drive the route once in the unchanged world and record keyframes and submaps.

Reads like VT&R's teach: build the teach world -> follow the smoothed route with the path
tracker -> every ``keyframe_spacing_m`` of travel record (pose, scan) as a vertex -> build a
submap per vertex from the scans of its neighbours, in the vertex frame, voxel-downsampled.
A full scan is taken only at keyframes, so the teach runs faster than real time.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable

import mujoco
import numpy as np

from sim.config import Scenario
from sim.sensors.lidar import Lidar
from sim.sensors.scan import Scan
from sim.teach.record import TeachRecord
from sim.world.build import World, build_world
from sim.world.stepping import Simulation, SimulationError

ScanFn = Callable[[Simulation], Scan]


class TeachError(RuntimeError):
    """The teach pass could not complete (physics diverged, or no keyframes were recorded)."""


def voxel_downsample(xyz: np.ndarray, intensity: np.ndarray, voxel_m: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Mean xyz and mean intensity per occupied voxel of edge ``voxel_m`` [m].

    xyz: (n,3) any frame [m]; intensity: (n,). Returns (m,3) float32 and (m,) float32, in
    the order of sorted voxel keys (deterministic).
    """
    if voxel_m <= 0:
        raise ValueError(f"voxel_m must be > 0, got {voxel_m}")
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    intensity = np.asarray(intensity, dtype=np.float64).reshape(-1)
    if len(xyz) != len(intensity):
        raise ValueError(f"xyz has {len(xyz)} points but intensity has {len(intensity)}")
    if len(xyz) == 0:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    keys = np.floor(xyz / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(np.float64))) >= 2.0**62:
        raise ValueError(f"voxel grid {span.tolist()} too large for voxel_m={voxel_m}")
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int64 per voxel
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    vals = np.column_stack([xyz, intensity])
    sums = np.stack([np.bincount(inv, weights=vals[:, j], minlength=len(counts))
                     for j in range(4)], axis=1)
    means = sums / counts[:, None]
    return means[:, :3].astype(np.float32), means[:, 3].astype(np.float32)


def build_submaps(vertex_poses: np.ndarray, T_vehicle_sensor: np.ndarray,
                  scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]], neighbours: int,
                  voxel_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Submap per vertex k: scans k-n..k+n in vertex k's vehicle frame, voxel-downsampled.

    vertex_poses: (K,4,4) T_world_vehicle; scans: per vertex (xyz (n,3) sensor frame,
    intensity (n,), instance (n,)). Returns per vertex ((m,3) float32, (m,) float32).
    """
    K = len(vertex_poses)
    # Each scan is voxel-filtered once in its own frame (as VT&R preprocesses scans), then
    # moved to the world frame; the merged neighbours are filtered again in the vertex frame.
    world_pts, world_int = [], []
    for k in range(K):
        T = vertex_poses[k] @ T_vehicle_sensor
        p, i = voxel_downsample(scans[k][0], scans[k][1], voxel_m)
        world_pts.append(p.astype(np.float64) @ T[:3, :3].T + T[:3, 3])
        world_int.append(i.astype(np.float64))
    out = []
    for k in range(K):
        lo, hi = max(0, k - neighbours), min(K, k + neighbours + 1)
        pts = np.concatenate([world_pts[j] for j in range(lo, hi)])
        inten = np.concatenate([world_int[j] for j in range(lo, hi)])
        T_inv = np.linalg.inv(vertex_poses[k])
        local = pts @ T_inv[:3, :3].T + T_inv[:3, 3]
        out.append(voxel_downsample(local, inten, voxel_m))
    return out


def _default_scan_fn(scenario: Scenario, world: World) -> ScanFn:
    lidar = Lidar(world, scenario.lidar, np.random.default_rng([scenario.seed, 2]))
    # a snapshot at the keyframe pose (no ego-motion during the sweep): the teach map is clean
    return lambda sim: lidar.scan_now(sim.time)


def _scan_arrays(scan: Scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xyz = np.asarray(scan.xyz, dtype=np.float32).reshape(-1, 3)
    inten = np.asarray(scan.intensity, dtype=np.float32).reshape(-1)
    inst = getattr(scan, "instance", None)
    inst = np.zeros(len(xyz), np.int32) if inst is None else np.asarray(inst, np.int32)
    if not (len(xyz) == len(inten) == len(inst)):
        raise TeachError(f"scan arrays disagree: {len(xyz)} xyz, {len(inten)} intensity, "
                         f"{len(inst)} instance")
    return xyz, inten, inst


def run_teach(scenario: Scenario, *, progress: bool = True, scan_fn: ScanFn | None = None,
              settle_s: float = 0.3) -> TeachRecord:
    """Drive the scenario's route in the teach world and return the :class:`TeachRecord`.

    ``scan_fn(sim) -> scan`` (with ``.xyz`` (n,3) sensor frame and ``.intensity`` (n,)) defaults
    to the scenario's LiDAR (:class:`sim.sensors.lidar.Lidar`). ``progress`` shows a tqdm bar
    over route distance. Keyframes: the first at the start, then one per ``keyframe_spacing_m``
    travelled.
    """
    from planner.tracker import PathTracker

    wall0 = time.perf_counter()
    tc = scenario.teach
    world = build_world(scenario, "teach")
    sim = Simulation(world)
    vehicle = world.vehicle
    if scan_fn is None:
        scan_fn = _default_scan_fn(scenario, world)
    sim.advance_to(settle_s)  # let the suspension settle before the first keyframe
    tracker = PathTracker(world.route.xy, target_speed=tc.speed_mps,
                          max_speed=max(1.5, tc.speed_mps), max_omega=0.85)
    steps = max(1, int(round(scenario.repeat.physics_hz / scenario.repeat.tracker_hz)))
    tol = scenario.repeat.goal_tolerance_m

    poses: list[np.ndarray] = []
    scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    path_xy: list[tuple[float, float]] = []
    travelled_since_kf = np.inf
    last_xy = np.asarray(vehicle.pose2d()[:2])
    reached = False
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(world.route.length, 1), unit="m", desc="teach", leave=False)
    try:
        while sim.time < tc.timeout_s:
            x, y, yaw = vehicle.pose2d()
            path_xy.append((x, y))
            if travelled_since_kf >= tc.keyframe_spacing_m:
                poses.append(vehicle.base_pose())
                scans.append(_scan_arrays(scan_fn(sim)))
                # keep the overshoot so that the mean spacing is the configured one
                travelled_since_kf = (0.0 if not np.isfinite(travelled_since_kf)
                                      else travelled_since_kf - tc.keyframe_spacing_m)
            if tracker.at_goal(x, y, tol):
                reached = True
                break
            v_meas, _ = vehicle.velocity()
            vehicle.set_command(*tracker.command(x, y, yaw, v_meas, t=sim.time))
            sim.step(steps)
            if not sim.is_finite():
                raise SimulationError(f"physics diverged at t={sim.time:.2f} s")
            xy = np.asarray(vehicle.pose2d()[:2])
            travelled_since_kf += float(np.linalg.norm(xy - last_xy))
            last_xy = xy
            if bar is not None:
                bar.update(max(0.0, round(tracker.progress_s, 1) - bar.n))
    finally:
        if bar is not None:
            bar.close()
    if not poses:
        raise TeachError("no keyframes were recorded")
    vertex_poses = np.stack(poses)
    submaps = build_submaps(vertex_poses, vehicle.T_vehicle_sensor, scans, tc.submap_neighbours,
                            tc.submap_voxel_m)
    wall = time.perf_counter() - wall0
    manifest = {
        "scenario": scenario.name,
        "teach_hash": scenario.teach_hash(),
        "seed": scenario.seed,
        "sim_time_s": sim.time,
        "wall_time_s": wall,
        "reached_goal": reached,
        "num_vertices": len(poses),
        "keyframe_spacing_m": tc.keyframe_spacing_m,
        "versions": {"python": platform.python_version(), "mujoco": mujoco.__version__,
                     "numpy": np.__version__},
    }
    return TeachRecord.from_parts(vertex_poses, vehicle.T_vehicle_sensor, scans, submaps,
                                  np.asarray(path_xy), world.route.xy, manifest)
