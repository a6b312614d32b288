"""The closed-loop repeat: one LiDAR period per step, in simulated time and lockstep.

Each :meth:`RepeatSession.step` advances ``1 / lidar.rate_hz`` seconds and reads like the method:

    drive (tracker at its rate, physics at physics_hz) -> scan (columns over the period)
    -> localize (odometry prior, then the localization mode: GICP against the teach submap)
    -> detect changes (LaserSAM at perception_hz: the frame of this scan is computed now, or
       handed to a worker thread with ``repeat.perception_worker``)
    -> update obstacles (the frames whose latency is over, :mod:`sim.loop.pending`: their
       clutter health, then their gated obstacle points -> obstacle memory, world frame)
    -> plan (corridor planner at planner_hz) -> track (the tracker follows the plan next period)

The robot's side lives in :mod:`sim.robot` (localization, preprocessing, perception,
planning) and never reads ground truth; the simulator's side (physics, the LiDAR) and the
scoring observer (:class:`~sim.loop.truth.TruthObserver`: true pose, contacts, detector
against the scan's ground truth, end reasons) watch it from here. Stage wall times are
taken with a :class:`~sim.loop.timing.StageTimer`.

Determinism: one seed (``scenario.seed`` unless overridden) feeds a ``numpy.random.SeedSequence``
whose children drive the LiDAR noise, the odometry noise, the injected localization noise and the
planner's OMPL seed. With a fixed ``repeat.perception_latency_s`` (default) nothing depends on
wall time, with or without the perception worker (the same run bit for bit);
``"measured"`` latency uses the detector's wall time and is not deterministic.

End reasons (``end_reason``): ``"goal"`` (within ``goal_tolerance_m`` of the route end),
``"collision"`` (a new contact between a vehicle geom and any non-ground geom), ``"timeout"``
(``repeat.timeout_s``), ``"left_corridor"`` (true ``|q|`` beyond ``q_max + 0.5 m``, or the planner
finds the estimated pose outside its corridor), ``"non_finite"`` (physics state or pose NaN/inf),
``"blocked"`` (the plan has been blocked for :data:`~sim.loop.truth.BLOCKED_STOP_S` and the robot
has stayed within :data:`~sim.loop.truth.BLOCKED_MOVE_M` of where it is as long: creeping a few
cm at a time before a barrier is still being stuck; time blocked by a walker ahead, standing on
the path or crossing it, does not count: the robot waits for a person, up to the timeout),
``"perception_swamped"`` (perception health, :mod:`sim.robot.health`: the weather pre-filter
removed most of the near field for several frames in a row, the robot stopped and stood as
long as a blocked one),
``"detector_error"`` (the change detector raised, broke the detector contract or overran
``detector_timeout_s`` on a frame, or its factory or ``warm_up`` failed, which ends the episode
at reset: :attr:`RepeatSession.detector_error`, ``metrics.json``'s ``detector_error``), and
``"interrupted"`` / another reason given to :meth:`RepeatSession.stop` (set by
:func:`sim.loop.runner.run_episode` on Ctrl-C or SIGTERM).

The parts: the stages of a step are :class:`~sim.loop.stages.PeriodStages`; what
:meth:`RepeatSession.reset` builds (the simulator, the robot, the detector, the taught
obstacles) is :mod:`sim.loop.robot_setup`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lasersam.detectors import ChangeDetector, DetectorError, DetectorSpecError, warm_up
from lasersam.metrics import Corridor
from lasersam.temporal import TemporalLaserSAM
from lasersam.types import T_cam_vehicle
from planner.corridor_planner import PlanResult
from planner.curvilinear import CurvilinearFrame
from planner.tracker import PathTracker
from sim.config import Scenario
from sim.loop.pending import FrameResult
from sim.loop.robot_setup import (
    TAUGHT_HEADROOM_M,
    Robot,
    Simulator,
    build_robot,
    session_detector,
)
from sim.loop.stages import CONTACT_CHECK_STEPS, PeriodStages
from sim.loop.timing import StageTimer
from sim.loop.truth import BLOCKED_STOP_S, TruthObserver
from sim.robot.detectors import check_methods
from sim.robot.localization import PEER_MODES
from sim.robot.peers import PeerUnavailable, require_peer
from sim.robot.perception import ChangeFrame, PerceptionSetupError, make_detector
from sim.robot.pose import matrix_to_pose2d
from sim.sensors.lidar import Lidar, Scan
from sim.teach.cache import load_or_teach
from sim.teach.record import TeachRecord
from sim.world.build import World, build_world
from sim.world.stepping import Simulation

#: [s] the vehicle settles on the ground this long before a repeat's clock starts (the teach
#: settles as long before its first keyframe, sim.teach.drive.run_teach)
SETTLE_S = 0.3

__all__ = ["CONTACT_CHECK_STEPS", "TAUGHT_HEADROOM_M", "EpisodeError", "RepeatSession", "Robot",
           "Simulator", "StepInfo"]


class EpisodeError(ValueError):
    """A repeat cannot be set up (bad perception config, a teach that does not fit)."""


@dataclass
class StepInfo:
    """What one :meth:`RepeatSession.step` observed.

    Attributes:
        time: sim time at the end of the step [s].
        pose2d: true vehicle (x, y, yaw), world frame [m, m, rad].
        estimated_pose2d: localization estimate (x, y, yaw).
        p, q: true arc length / lateral offset on the teach path [m].
        heading_error: true yaw minus path heading at p, wrapped [rad].
        speed: measured forward speed [m/s].
        collision: a new contact started during this step.
        collisions: collision count so far.
        safety_stops: safety-monitor stop onsets so far (the tracker's or an outside command).
        changes_passed: changes the robot has passed so far.
        changed_points_xy: (K, 2) float64 obstacle points (world frame) of the perception
            frames released in this step (empty if none was or nothing changed).
        perception_ran: a perception frame was released in this step (its latency is over:
            the frame of this step's scan with no latency; :mod:`sim.loop.pending`).
        plan_status: "free" | "avoid" | "blocked" | None (no plan yet).
        end_reason: see the module docstring; None while running.
        timings: wall time of this step's stages [ms].
    """

    time: float
    pose2d: tuple[float, float, float]
    estimated_pose2d: tuple[float, float, float]
    p: float
    q: float
    heading_error: float
    speed: float
    collision: bool
    collisions: int
    safety_stops: int
    changes_passed: int
    changed_points_xy: np.ndarray
    perception_ran: bool
    plan_status: str | None
    end_reason: str | None
    timings: dict[str, float] = field(default_factory=dict)


class RepeatSession(PeriodStages):
    """One repeat of a scenario, stepped one LiDAR period at a time.

    Args:
        scenario: the scenario.
        teach: its teach record (taught, or loaded from the cache, when None).
        seed: overrides ``scenario.seed`` for every random generator of the repeat.
        cache_dir: teach cache folder (see :mod:`sim.teach.cache`).
        progress: show the teach progress bar if the teach runs.
        method: a detector's method spec (``dufomap``, ``pkg.mod:factory``; see
            :mod:`lasersam.detectors`) used instead of LaserSAM; None: LaserSAM as the
            ``[perception]`` section says.
        detector_timeout_s: stop waiting for a frame's ``detect`` after this long [s]; the
            episode then ends with ``"detector_error"`` (:mod:`lasersam.detectors.contract`).
            None: wait.

    The perception config is validated (segmenter built) and the method checked (its factory
    built once without a teach) before the teach runs: a bad one raises
    :class:`EpisodeError`. The method's detector is then built for the teach and warmed up; a
    failure there is the detector's (:attr:`detector_error`, a
    :class:`lasersam.detectors.DetectorError`): :meth:`reset` ends the episode at once with
    ``end_reason = "detector_error"``.

    Attributes (after :meth:`reset`): ``sim`` (:class:`Simulator`), ``robot``
    (:class:`Robot`), ``truth`` (:class:`~sim.loop.truth.TruthObserver`), ``timer``; the
    episode status ``done``, ``end_reason``, ``time`` [s], ``frame_index``, ``last_scan``,
    ``last_frame`` (the perception frame released in the step, None when none was) and
    ``last_frame_scan`` (the scan that frame was computed on: ``last_scan`` with no latency),
    ``detector_error`` (the detector's failure that ended the episode, else None).
    :meth:`close` stops the perception worker.
    """

    sim: Simulator  # these three are built by reset()
    robot: Robot
    truth: TruthObserver

    def __init__(
        self,
        scenario: Scenario,
        *,
        teach: TeachRecord | None = None,
        seed: int | None = None,
        cache_dir: str | Path | None = None,
        progress: bool = False,
        method: str | None = None,
        detector_timeout_s: float | None = None,
    ) -> None:
        self.scenario = scenario
        self.seed = int(scenario.seed if seed is None else seed)
        self.method = method
        if detector_timeout_s is not None and not (math.isfinite(detector_timeout_s)
                                                   and detector_timeout_s > 0):
            raise EpisodeError(f"detector_timeout_s must be > 0 s, got {detector_timeout_s}")
        self.detector_timeout_s = detector_timeout_s
        self.detector: ChangeDetector
        self.detector_error: DetectorError | None = None
        self._setup_error: DetectorError | None = None  # the factory's or warm_up's
        try:  # fail fast, before teaching
            if method is None:
                self.detector = make_detector(scenario.perception)
            else:  # the factory without a teach: a bad spec or option fails here
                check_methods([method], scenario.perception, self.seed)
        except (PerceptionSetupError, DetectorSpecError) as exc:
            raise EpisodeError(str(exc)) from None
        if scenario.localization.mode in PEER_MODES:
            try:  # fail fast, before teaching
                require_peer(scenario.localization.mode)
            except PeerUnavailable as exc:
                raise EpisodeError(str(exc)) from None
        if teach is None:
            teach, self.teach_from_cache = load_or_teach(
                scenario, cache_dir=cache_dir, progress=progress
            )
        else:
            self.teach_from_cache = True
        self.teach = teach
        if method is None:
            warm_up(self.detector)
        else:  # built for the teach, warmed up (DUFOMap's map); a failure ends the episode
            self.detector, self._setup_error = session_detector(method, scenario, self.seed,
                                                                teach)
        # The corridor is the smoothed taught route (the teach drove it within a few cm).
        self.teach_path_xy = np.asarray(teach.route_xy, dtype=np.float64)
        self.frame = CurvilinearFrame(self.teach_path_xy)
        self.corridor = Corridor(self.teach_path_xy, scenario.planner.q_max_m,
                                 scenario.planner.window_m)
        self.T_cam_sensor = T_cam_vehicle()
        self.timer = StageTimer()
        self.done = True
        self.end_reason: str | None = None
        self.time = 0.0
        self.frame_index = 0
        self.last_scan: Scan | None = None
        self.last_frame: ChangeFrame | None = None
        self.last_frame_scan: Scan | None = None
        self.wall_s = 0.0
        self._wall_start = time.perf_counter()

    # ----------------------------------------------------------------- views
    @property
    def world(self) -> World:
        """The repeat world."""
        return self.sim.world

    @property
    def lidar(self) -> Lidar:
        """The repeat LiDAR."""
        return self.sim.lidar

    @property
    def plan(self) -> PlanResult | None:
        """The current plan (None before the first)."""
        return self.robot.planning.plan if hasattr(self, "robot") else None

    @property
    def tracker(self) -> PathTracker:
        """The robot's path tracker."""
        return self.robot.planning.tracker

    # ----------------------------------------------------------------- setup
    def reset(self) -> StepInfo:
        """Build the repeat world, put the vehicle at the route start, clear memory and plan."""
        sc = self.scenario  # the LiDAR applies the repeat's lighting (repeat.time_of_day)
        ss = np.random.SeedSequence(self.seed)
        rng_lidar, rng_odo, rng_loc, rng_plan = (np.random.default_rng(s) for s in ss.spawn(4))
        self.close()  # the previous episode's perception worker
        if isinstance(self.detector, TemporalLaserSAM):
            self.detector.reset()  # a new sequence: the previous episode's tracks go
        world = build_world(sc, "repeat")
        physics = Simulation(world)
        physics.settle(SETTLE_S)  # at rest on its wheels before the clock starts (slopes)
        self.sim = Simulator(world, physics, Lidar(world, sc.lidar, rng_lidar))
        self.time = self.sim.physics.time
        self.robot = build_robot(sc, self.teach, world, self.detector, self.method,
                                 self.T_cam_sensor, self.time, self.teach_path_xy,
                                 (rng_odo, rng_loc, rng_plan), self.detector_timeout_s)
        self.truth = TruthObserver(sc, world, self.frame, self.corridor, self.seed,
                                   teach=self.teach)
        self.timer = StageTimer(self.truth.metrics.record_timing)
        self.done, self.end_reason, self.frame_index = False, None, 0
        self.last_scan, self.last_frame, self.last_frame_scan = None, None, None
        self._wall_start, self.wall_s = time.perf_counter(), 0.0
        self.detector_error = self._setup_error
        if self.detector_error is not None:  # the factory or warm_up failed: no frame runs
            self.stop("detector_error")
            return self._info(False, np.zeros((0, 2)))
        self._plan(force=True)
        return self._info(False, np.zeros((0, 2)))

    # ----------------------------------------------------------------- one period
    def step(self, command: tuple[float, float] | None = None) -> StepInfo:
        """Advance one LiDAR period; ``command`` (v [m/s], omega [rad/s]) overrides the tracker."""
        command = self._checked(command)
        released: list[FrameResult] = []
        self.timer.new_step()
        with self.timer("step"):
            T_ws_start, t_start = self._sensor_pose(), self.time
            collision = self._drive(command)                  # tracker + physics
            scan = self._scan(T_ws_start, t_start)            # None: the physics broke down
            if scan is not None:
                estimate = self._localize(scan)               # odometry, then the mode (GICP)
                try:
                    self._detect_changes(scan, estimate)      # LaserSAM at its rate
                    released = self._update_obstacles()       # frames due -> health, memory
                except DetectorError as exc:                  # the episode ends this step
                    self.detector_error = exc
                else:
                    self._plan()                              # corridor planner at its rate
                # track: the tracker follows the plan during the next period's drive
        return self._end_step(scan, released, collision)

    def close(self) -> None:
        """Stop the perception worker (waits for its current frame); idempotent."""
        robot = getattr(self, "robot", None)
        if robot is not None:
            robot.results.close()

    def _end_step(self, scan: Scan | None, released: list[FrameResult],
                  collision: bool) -> StepInfo:
        """Count the frame, decide whether the episode ends, report the step."""
        last = released[-1] if released else None
        self.last_frame = None if last is None else last.frame
        self.last_frame_scan = None if last is None else last.scan
        obstacles_xy = (np.vstack([r.points for r in released]) if released
                        else np.zeros((0, 2)))
        if scan is None:
            reason: str | None = "non_finite"
        else:
            self.frame_index += 1
            self.truth.metrics.frames = self.frame_index
            planning = self.robot.planning
            health = self.robot.health
            reason = "detector_error" if self.detector_error is not None else \
                self.truth.end_reason(self.time, collision, planning.outside_corridor,
                                      planning.blocked_for(self.time) >= BLOCKED_STOP_S,
                                      health is not None and health.swamped)
        if reason is not None and reason != "detector_error":
            try:
                self._score_unreleased()
            except DetectorError as exc:  # a frame still on the worker failed
                self.detector_error, reason = exc, "detector_error"
        if reason is not None:
            self.stop(reason)
            self.sim.world.vehicle.set_command(0.0, 0.0)
        self.wall_s = time.perf_counter() - self._wall_start
        return self._info(collision, obstacles_xy)

    def stop(self, end_reason: str) -> None:
        """End the episode with ``end_reason`` (also from outside: Ctrl-C, SIGTERM)."""
        self.done = True
        self.end_reason = end_reason

    def _checked(self, command: tuple[float, float] | None) -> tuple[float, float] | None:
        if self.done:
            raise EpisodeError("the episode has ended; call reset()")
        if command is None:
            return None
        v, w = (float(c) for c in command)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise EpisodeError(f"command must be finite, got {command}")
        return v, w

    # ----------------------------------------------------------------- bookkeeping
    def _info(self, collision: bool, changed_xy: np.ndarray) -> StepInfo:
        truth, robot = self.truth, self.robot
        return StepInfo(
            time=self.time,
            pose2d=truth.pose2d(),
            estimated_pose2d=matrix_to_pose2d(robot.T_est),
            p=truth.p,
            q=truth.q,
            heading_error=truth.heading_error(),
            speed=self.sim.world.vehicle.velocity()[0],
            collision=bool(collision),
            collisions=truth.metrics.collisions,
            safety_stops=truth.metrics.safety_stops,
            changes_passed=len(truth.metrics.passed),
            changed_points_xy=np.asarray(changed_xy, np.float64).reshape(-1, 2),
            perception_ran=self.last_frame is not None,
            plan_status=None if self.plan is None else str(self.plan.status),
            end_reason=self.end_reason,
            timings=dict(self.timer.ms),
        )

    def metrics(self, complete: bool = True) -> dict:
        """Metrics of the episode so far (see :mod:`sim.loop.metrics`).

        After a detector failure they hold ``detector_error``
        (:meth:`lasersam.detectors.DetectorError.to_json`: method, frame, message, reason).
        """
        out = self.truth.metrics.result(complete=complete, end_reason=self.end_reason,
                                         wall_time_s=self.wall_s)
        if self.detector_error is not None:
            out["detector_error"] = self.detector_error.to_json()
        return out
