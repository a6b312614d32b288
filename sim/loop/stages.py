"""The stages of one repeat step, in the order :meth:`RepeatSession.step` runs them.

drive (tracker + physics over the LiDAR period) -> scan -> localize -> detect changes (when
due) -> update obstacles (the frames whose latency is over) -> plan (when due). They are the
methods of :class:`PeriodStages`, which :class:`sim.loop.session.RepeatSession` inherits: they
read and write the session's simulator (``sim``), robot (``robot``), observer (``truth``),
timer and clock, and nothing else.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from sim.loop.pending import FrameResult
from sim.robot.localization import PoseEstimate
from sim.sensors.lidar import Scan

if TYPE_CHECKING:
    from sim.config import Scenario
    from sim.loop.robot_setup import Robot, Simulator
    from sim.loop.timing import StageTimer
    from sim.loop.truth import TruthObserver
    from sim.teach.record import TeachRecord

log = logging.getLogger("sim.loop.session")

CONTACT_CHECK_STEPS = 5  # contacts are sampled every 5 physics steps (100 Hz at 500 Hz)


def told_pose_cov(scenario: Scenario, estimate: PoseEstimate) -> np.ndarray | None:
    """The pose covariance told to the detector: ``[perception] pose_uncertainty``.

    None (nothing told) by default (``"none"``) and wherever the estimate has no covariance;
    with ``"localization"`` the estimate's world (x, y, yaw) covariance (the detector gets it
    in its sensor's frame: :meth:`~sim.robot.perception.ChangeDetection.detect`).
    """
    if scenario.perception.pose_uncertainty != "localization" or estimate.cov_xy_yaw is None:
        return None
    return np.asarray(estimate.cov_xy_yaw, np.float64)


class PeriodStages:
    """The stages of one LiDAR period (module docstring); a base of ``RepeatSession``."""

    scenario: Scenario
    seed: int
    teach: TeachRecord
    sim: Simulator
    robot: Robot
    truth: TruthObserver
    timer: StageTimer
    time: float
    frame_index: int
    last_scan: Scan | None

    def _drive(self, command: tuple[float, float] | None) -> bool:
        """Tracker ticks and physics steps over one LiDAR period; True if a collision started."""
        with self.timer("physics"):
            collision = self._drive_period(command)
        self.time = self.sim.physics.time
        return collision

    def _drive_period(self, command: tuple[float, float] | None) -> bool:
        physics, vehicle, robot = self.sim.physics, self.sim.world.vehicle, self.robot
        period = 1.0 / self.scenario.lidar.rate_hz
        tracker_dt = 1.0 / self.scenario.repeat.tracker_hz
        n_track = max(1, int(round(period / tracker_dt)))
        n_phys = max(1, int(round(tracker_dt / physics.dt)))
        t_end = physics.time + period
        collision = False
        for i in range(n_track):
            robot.T_est = robot.odometry.propagate(robot.T_est)   # dead-reckon since last tick
            speed = vehicle.velocity()[0]
            if command is None:   # the tracker's command, through the safety monitor
                v, w = robot.planning.command(robot.T_est, speed, physics.time)
            else:                 # an outside command (gymnasium), through the monitor too
                v, w = robot.planning.guard(robot.T_est, *command, speed, physics.time)
            if robot.planning.safety_stop_started:
                self.truth.record_safety_stop()
            if robot.planning.yield_started:
                self.truth.metrics.record_yield()
            vehicle.set_command(v, w)
            steps = n_phys if i < n_track - 1 else \
                max(0, int(round((t_end - physics.time) / physics.dt)))
            while steps > 0:
                n = min(CONTACT_CHECK_STEPS, steps)
                physics.step(n)
                steps -= n
                collision |= self.truth.record_contacts(physics.time)
            self.truth.sample(physics.time)
        return collision

    def _scan(self, T_world_sensor_start: np.ndarray, t_start: float) -> Scan | None:
        """The LiDAR's columns over the period just driven (None when the physics went NaN)."""
        if not (self.sim.physics.is_finite() and self.truth.is_finite()):
            return None
        with self.timer("lidar"):
            self.last_scan = self.sim.lidar.scan(T_world_sensor_start, self._sensor_pose(),
                                                 t_start)
        return self.last_scan

    def _localize(self, scan: Scan) -> PoseEstimate:
        """Update the estimate: odometry prior, then the localization mode (scored by truth)."""
        robot = self.robot
        prior = robot.odometry.propagate(robot.T_est)
        with self.timer("localization"):
            robot.estimate = robot.localization.localize(scan, prior)
        robot.T_est = robot.estimate.T_world_vehicle
        self.truth.score_localization(robot.T_est, robot.estimate.fallback)
        reg = robot.estimate.registration
        if reg is not None and math.isfinite(reg.health):  # peers report no Hessian
            first = self.truth.metrics.record_registration(reg.health, reg.degenerate_dims,
                                                           reg.remapped)
            if first:  # loudly, once per episode; frames.jsonl and metrics.json count them all
                log.warning("%s seed %d t=%.1f s: the scan leaves %d direction(s) unconstrained "
                            "(health %.2f/m^2); %s", self.scenario.name, self.seed, self.time,
                            reg.degenerate_dims, reg.health,
                            "odometry kept there" if reg.remapped else "not remapped")
        return robot.estimate

    def _detect_changes(self, scan: Scan, estimate: PoseEstimate) -> None:
        """Take the scan's perception frame when due: computed now, or on the worker.

        The frame, its obstacle gate and its free space (:mod:`sim.loop.pending`); the
        observer's truth at the scan's end goes with it, to score it when it is released.
        The frame is numbered as this step's line of ``frames.jsonl`` (for a detector's error).
        """
        robot = self.robot
        if robot.perception.due(self.time):
            robot.results.submit(self.time, scan, estimate.T_world_vehicle,
                                 estimate.T_end_start, self.truth.scan_truth(),
                                 frame=self.frame_index + 1,
                                 pose_cov=told_pose_cov(self.scenario, estimate))

    def _update_obstacles(self) -> list[FrameResult]:
        """Release the frames whose latency is over (waiting for the worker if need be).

        Each one, oldest first: the perception health (slow, or stop when swamped), its scoring
        against its scan's ground truth, its obstacle points to perception's tracker, then they,
        its free space and the tracks to the planning. ``timing_ms``: ``perception`` is the
        frame's detector wall time, ``perception_wait`` the time this step waited for the worker.
        """
        robot = self.robot
        released = robot.results.release(self.time)
        if released and robot.results.worker:
            self.timer.record("perception_wait", robot.results.wait_s * 1e3)
        for r in released:
            self.timer.record("perception", r.detect_s * 1e3)
            frame = r.frame
            if robot.health is not None:
                robot.health.update(frame.clutter_fraction)
                robot.planning.speed_scale = robot.health.speed_scale
                self.truth.metrics.record_health(frame.clutter_fraction, robot.health.swamped,
                                                 robot.health.swamp_started)
            self.truth.score_perception(frame, r.scan, self.teach.T_vehicle_sensor, at=r.context)
            tracks = robot.perception.track(r.points, r.t, frame.detection.tracks, r.instance)
            robot.planning.add_obstacles(r.points, self.time, robot.T_est, r.free, r.heights,
                                         t_capture=r.t, tracks=tracks)
        return released

    def _score_unreleased(self) -> None:
        """Score the frames still on their way when the episode ends (the robot never sees them).

        The detector's score covers every frame it computed, whatever the latency.
        """
        counts = self.truth.frame_counts  # the step's own (frames.jsonl)
        for r in self.robot.results.drain():
            self.truth.score_perception(r.frame, r.scan, self.teach.T_vehicle_sensor, at=r.context)
        self.truth.frame_counts = counts

    def _plan(self, force: bool = False) -> None:
        """Replan when due (the tracker gets the new path)."""
        planning = self.robot.planning
        if not (force or planning.due(self.time)):
            return
        with self.timer("planner"):
            plan = planning.replan(self.time, self.robot.T_est)
        self.truth.observe_obstacles(self.time, planning.safety_obstacles)
        if plan is not None:
            self.truth.metrics.plan_status_counts[plan.status] += 1

    def _sensor_pose(self) -> np.ndarray:
        """The LiDAR's true pose (the simulator hands it to the LiDAR model)."""
        return self.sim.world.vehicle.sensor_pose()
