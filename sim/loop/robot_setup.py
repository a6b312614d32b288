"""What a repeat builds before its first step: the simulated side, the robot, its detector.

- :class:`Simulator`: the MuJoCo world, its physics and the LiDAR;
- :class:`Robot` (:func:`build_robot`): odometry, localization, change detection, the
  pending perception frames and the planner, seeded from the episode's generators;
- :func:`session_detector`: the change detector of a repeat (LaserSAM, or a ``--method``
  detector built by its factory for the teach and warmed up, failures as a
  :class:`lasersam.detectors.DetectorError`);
- :func:`corridor_taught_obstacles`: the teach map's obstacles the planner starts with.

Used by :class:`sim.loop.session.RepeatSession` (:meth:`~sim.loop.session.RepeatSession.reset`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lasersam.detectors import (
    ChangeDetector,
    DetectorError,
    build_checked,
    warm_up_checked,
)
from sim.config import Scenario
from sim.geometry.vehicle import drive_over_height_m
from sim.loop.pending import PendingFrames, use_worker
from sim.robot.declutter import make_declutter
from sim.robot.detectors import make_method_detector
from sim.robot.health import PerceptionHealth
from sim.robot.localization import (
    Localization,
    Odometry,
    PoseEstimate,
    WheelOdometry,
    make_localization,
    make_registration,
)
from sim.robot.perception import ChangeDetection
from sim.robot.planning import Planning
from sim.robot.taught_obstacles import taught_obstacles
from sim.sensors.lidar import Lidar
from sim.teach.record import TeachRecord
from sim.world.build import World
from sim.world.stepping import Simulation

TAUGHT_HEADROOM_M = 0.3  # taught points higher than the LiDAR plus this are above the vehicle


@dataclass
class Simulator:
    """The simulated side: the MuJoCo world and physics, and the LiDAR."""

    world: World
    physics: Simulation
    lidar: Lidar


@dataclass
class Robot:
    """What runs on the robot (:mod:`sim.robot`): it sees sensor readings, never the truth.

    T_est: (4, 4) float64 current pose estimate; estimate: the last localization; results:
    the perception frames not yet released (computed, or running on the worker).
    """

    odometry: WheelOdometry
    localization: Localization
    perception: ChangeDetection
    results: PendingFrames
    planning: Planning
    T_est: np.ndarray
    estimate: PoseEstimate | None = None
    health: PerceptionHealth | None = None


class FailedDetector:
    """Stands in for a detector whose factory or ``warm_up`` failed: the episode ends at reset.

    Its ``detect`` raises the failure again (it is never reached: the session ends the
    episode with ``end_reason = "detector_error"`` before the first step).
    """

    def __init__(self, error: DetectorError) -> None:
        self.error = error

    def detect(self, *args: object, **kwargs: object) -> None:
        """Raise the factory's or warm_up's :class:`DetectorError`."""
        raise self.error


def session_detector(method: str, scenario: Scenario, seed: int,
                     teach: TeachRecord) -> tuple[ChangeDetector, DetectorError | None]:
    """The ``--method`` detector built for ``teach`` and warmed up, or the failure.

    Returns ``(detector, None)``, or ``(FailedDetector, error)`` when the factory or
    ``warm_up`` raised (:func:`lasersam.detectors.build_checked`,
    :func:`~lasersam.detectors.warm_up_checked`).
    """
    try:
        detector = build_checked(
            lambda: make_method_detector(method, scenario.perception, seed, teach), method)
        warm_up_checked(detector, method)  # once-per-teach work (DUFOMap's map)
    except DetectorError as exc:
        return FailedDetector(exc), exc  # type: ignore[return-value]
    return detector, None


def corridor_taught_obstacles(scenario: Scenario, teach: TeachRecord,
                              path_xy: np.ndarray) -> np.ndarray:
    """The teach map's obstacles within reach of a vehicle in the corridor (world frame)."""
    pl = scenario.planner
    reach = pl.q_max_m + 0.5 * math.hypot(pl.footprint_length_m, pl.footprint_width_m)
    top = float(teach.T_vehicle_sensor[2, 3]) + TAUGHT_HEADROOM_M
    return taught_obstacles(teach, path_xy, reach, drive_over_height_m(scenario.vehicle), top)


def build_robot(scenario: Scenario, teach: TeachRecord, world: World, detector: ChangeDetector,
                method: str | None, T_cam_sensor: np.ndarray, t: float, path_xy: np.ndarray,
                rngs: tuple[np.random.Generator, np.random.Generator, np.random.Generator],
                detector_timeout_s: float | None = None) -> Robot:
    """The robot of a repeat at sim time ``t`` [s], localized at the route start.

    ``rngs``: the odometry, localization and planner generators (the episode's seed
    sequence); ``method``: the detector's ``--method`` spec (None: LaserSAM);
    ``detector_timeout_s``: see :class:`~sim.robot.perception.ChangeDetection`.
    """
    sc = scenario
    rng_odo, rng_loc, rng_plan = rngs
    period = 1.0 / sc.lidar.rate_hz
    registration = make_registration(sc.localization, teach.vertex_poses,
                                     lambda k: teach.submap(k)[0], teach.T_vehicle_sensor)
    true_pose = world.vehicle.base_pose  # read by the sensor models only (odometry, oracles)
    planner_config = sc.planner.model_copy(
        update={"seed": int(rng_plan.integers(0, 2**31 - 1))})
    perception = ChangeDetection(detector, teach, registration.nearest_vertex,
                                 T_cam_sensor, period, sc.repeat.perception_hz,
                                 t, drive_over_height_m(sc.vehicle),
                                 perception=sc.perception, declutter=make_declutter(sc),
                                 method=method or "lasersam", timeout_s=detector_timeout_s)
    odometry = WheelOdometry(Odometry(rng_odo), true_pose)
    localization = make_localization(sc.localization, registration, true_pose, period, rng_loc,
                                     odometry=odometry.odometry)
    # the estimate's covariance follows the odometry's steps (sim.robot.covariance)
    odometry.covariance = getattr(localization, "covariance", None)
    return Robot(
        odometry=odometry,
        localization=localization,
        perception=perception,
        results=PendingFrames(perception, sc.repeat.perception_latency_s,
                              use_worker(sc.repeat.perception_worker,
                                         sc.perception.segmenter, method)),
        planning=Planning(planner_config, path_xy, sc.repeat.planner_hz, t,
                          corridor_taught_obstacles(sc, teach, path_xy)),
        T_est=true_pose(),  # the repeat starts localized at the first vertex
        health=PerceptionHealth(sc.declutter.swamped_fraction, sc.declutter.swamped_frames),
    )
