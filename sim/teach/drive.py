"""Teach pass: drive the route once in the unchanged world and record keyframes and submaps.

Reads like VT&R's teach: build the teach world -> follow the smoothed route with the path
tracker -> every ``keyframe_spacing_m`` of travel record (pose, scan) as a vertex -> build a
submap per vertex from the scans of its neighbours, in the vertex frame, voxel-downsampled.
A full scan is taken only at keyframes, so the teach runs faster than real time; each is
voxel-filtered at once (:mod:`sim.teach.submap`) and encoded (:mod:`sim.teach.keyframes`, on
the ``record_quantum_m`` grid), and the record keeps only those blobs.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from planner.tracker import PathTracker
from sim.config import Scenario
from sim.progress import progress_bar
from sim.sensors.lidar import Lidar
from sim.sensors.scan import Scan
from sim.teach.keyframes import encode
from sim.teach.record import TeachRecord
from sim.teach.submap import voxel_downsample_labelled
from sim.world.build import World, build_world
from sim.world.stepping import Simulation, SimulationError

ScanFn = Callable[[Simulation], Scan]


class TeachError(RuntimeError):
    """The teach pass could not complete (physics diverged, or no keyframes were recorded)."""


def _default_scan_fn(scenario: Scenario, world: World) -> ScanFn:
    lidar = Lidar(world, scenario.lidar, np.random.default_rng([scenario.seed, 2]))
    # a snapshot at the keyframe pose (no ego-motion during the sweep): the teach map is clean
    return lambda sim: lidar.scan_now(sim.time)


def _keyframe(scan: Scan, voxel_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scan's points voxel-filtered in the sensor frame, with their instance labels.

    Returns xyz (n,3) float32, intensity (n,) float32 and (n,) int32 ground-truth instance
    labels (zeros when the scan has none).
    """
    xyz = np.asarray(scan.xyz, dtype=np.float32).reshape(-1, 3)
    inten = np.asarray(scan.intensity, dtype=np.float32).reshape(-1)
    if len(xyz) != len(inten):
        raise TeachError(f"scan arrays disagree: {len(xyz)} xyz, {len(inten)} intensity")
    inst = getattr(scan, "instance", None)
    labels = np.zeros(len(xyz), np.int64) if inst is None else np.asarray(inst).reshape(-1)
    if len(labels) != len(xyz):
        raise TeachError(f"scan arrays disagree: {len(xyz)} xyz, {len(labels)} instances")
    p, i, lab = voxel_downsample_labelled(xyz, inten, labels, voxel_m)
    assert lab is not None
    return p, i, lab


def run_teach(scenario: Scenario, *, progress: bool = True, scan_fn: ScanFn | None = None,
              settle_s: float = 0.3) -> TeachRecord:
    """Drive the scenario's route in the teach world and return the :class:`TeachRecord`.

    ``scan_fn(sim) -> scan`` (with ``.xyz`` (n,3) sensor frame and ``.intensity`` (n,)) defaults
    to the scenario's LiDAR (:class:`sim.sensors.lidar.Lidar`). ``progress`` shows a progress bar
    over route distance. Keyframes: the first at the start, then one per ``keyframe_spacing_m``
    travelled.
    """
    wall0 = time.perf_counter()
    world = build_world(scenario, "teach")
    sim = Simulation(world)
    if scan_fn is None:
        scan_fn = _default_scan_fn(scenario, world)
    sim.advance_to(settle_s)  # let the suspension settle before the first keyframe
    drive = _drive_route(scenario, sim, scan_fn, progress)
    if not drive.poses:
        raise TeachError("no keyframes were recorded")
    tc = scenario.teach
    manifest = {
        "scenario": scenario.name,
        "teach_hash": scenario.teach_hash(),
        "seed": scenario.seed,
        "sim_time_s": sim.time,
        "wall_time_s": time.perf_counter() - wall0,
        "reached_goal": drive.reached,
        "num_vertices": len(drive.poses),
        "keyframe_spacing_m": tc.keyframe_spacing_m,
        "submap_neighbours": tc.submap_neighbours,
        "submap_voxel_m": tc.submap_voxel_m,
        "record_quantum_m": tc.record_quantum_m,
        "versions": {"python": platform.python_version(), "mujoco": mujoco.__version__,
                     "numpy": np.__version__},
    }
    return TeachRecord.from_blobs(np.stack(drive.poses), world.vehicle.T_vehicle_sensor,
                                  drive.blobs, drive.sizes, np.asarray(drive.path_xy),
                                  world.route.xy, manifest)


@dataclass
class _Drive:
    """What the teach drive recorded: vertex poses, keyframes (encoded), the driven path."""

    poses: list[np.ndarray] = field(default_factory=list)
    blobs: list[bytes] = field(default_factory=list)  # sim.teach.keyframes.encode, per vertex
    sizes: list[int] = field(default_factory=list)  # points per keyframe
    path_xy: list[tuple[float, float]] = field(default_factory=list)
    reached: bool = False


def _drive_route(scenario: Scenario, sim: Simulation, scan_fn: ScanFn,
                 progress: bool) -> _Drive:
    """Follow the route with the path tracker; a keyframe every ``keyframe_spacing_m``."""
    tc, world = scenario.teach, sim.world
    vehicle = world.vehicle
    tracker = PathTracker(world.route.xy, target_speed=tc.speed_mps,
                          max_speed=max(1.5, tc.speed_mps), max_omega=0.85)
    steps = max(1, int(round(scenario.repeat.physics_hz / scenario.repeat.tracker_hz)))
    tol = scenario.repeat.goal_tolerance_m
    out = _Drive()
    travelled_since_kf = np.inf
    last_xy = np.asarray(vehicle.pose2d()[:2])
    bar = progress_bar(total=round(world.route.length, 1), unit="m", desc="teach",
                       leave=False) if progress else None
    try:
        while sim.time < tc.timeout_s:
            x, y, yaw = vehicle.pose2d()
            out.path_xy.append((x, y))
            if travelled_since_kf >= tc.keyframe_spacing_m:
                out.poses.append(vehicle.base_pose())
                xyz, inten, inst = _keyframe(scan_fn(sim), tc.submap_voxel_m)
                # encoded at once: the teach holds ~3 bytes a point, not 20
                out.blobs.append(encode(xyz, inten, inst, quantum_m=tc.record_quantum_m,
                                        voxel_m=tc.submap_voxel_m))
                out.sizes.append(len(xyz))
                # keep the overshoot so that the mean spacing is the configured one
                travelled_since_kf = (0.0 if not np.isfinite(travelled_since_kf)
                                      else travelled_since_kf - tc.keyframe_spacing_m)
            if tracker.at_goal(x, y, tol):
                out.reached = True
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
    return out
