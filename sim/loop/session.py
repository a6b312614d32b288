"""The closed-loop repeat: one LiDAR period per step, in simulated time and lockstep.

Each :meth:`RepeatSession.step` advances ``1 / lidar.rate_hz`` seconds and reads like the method:

    drive (tracker at its rate, physics at physics_hz) -> scan (columns over the period)
    -> localize (GICP against the nearest teach submap, odometry prior)
    -> detect changes (LaserSAM at perception_hz; results released after the latency)
    -> update obstacles (memory of changed points, world frame)
    -> plan (corridor planner at planner_hz) -> (the tracker follows the plan next period)

Details of the perception stage: the scan is deskewed to the end-of-scan sensor frame with the
estimated motion (planar, linear in time); isolated near-range returns (precipitation) are
dropped (:func:`isolated_returns`); only points inside the virtual camera's frustum go to the
detector (the others cannot be in view; its answers are scattered back to the whole scan). The
map cloud is the submap of the localizer's current vertex (in the vertex frame), with
``T_cam_map = T_cam_sensor @ inv(T_world_sensor_est) @ T_world_vertex``. Metrics score the
detector's output against ground truth; the points handed to the obstacle memory are the
changed points that also lie off the map (farther than the detector's 3D threshold): a mask
that leaked into the ground does not become an obstacle.

Determinism: one seed (``scenario.seed`` unless overridden) feeds a ``numpy.random.SeedSequence``
whose children drive the LiDAR noise, the odometry noise, the injected localization noise and the
planner's OMPL seed. With a fixed ``repeat.perception_latency_s`` (default) nothing depends on
wall time; ``"measured"`` latency uses the detector's wall time and is not deterministic.

End reasons (``end_reason``): ``"goal"`` (within ``goal_tolerance_m`` of the route end),
``"collision"`` (a new contact between a vehicle geom and any non-ground geom), ``"timeout"``
(``repeat.timeout_s``), ``"left_corridor"`` (true ``|q|`` beyond ``q_max + 0.5 m``, or the planner
finds the estimated pose outside its corridor), ``"non_finite"`` (physics state or pose NaN/inf),
``"blocked"`` (the plan is blocked and the robot has stood still for ``BLOCKED_STOP_S``), and
``"interrupted"`` (set by :func:`run_episode` on Ctrl-C).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import Scenario
from sim.loop.metrics import EpisodeMetrics
from sim.robot.localization import Localizer, Odometry, matrix_to_pose2d, pose2d_to_matrix

BLOCKED_STOP_S = 10.0  # standing still this long with a blocked plan ends the episode
# (long enough for a crossing pedestrian to clear the corridor and the obstacle memory)
CORRIDOR_TOLERANCE_M = 0.5  # true |q| beyond q_max + this ends the episode ("left_corridor")
FRUSTUM_MOTION_MARGIN = 0.15  # > the yaw a scan can turn (0.1 s at <= 1 rad/s), in tan units
CONTACT_CHECK_STEPS = 5  # contacts are sampled every 5 physics steps (100 Hz at 500 Hz)
METRICS_EVERY_FRAMES = 20  # metrics.json rewritten (complete: false) this often
MAX_PANELS = 6
PANEL_SPACING_S = 2.0
MAX_DETECTED_POINTS = 20000  # kept for the trajectory figure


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
        changes_passed: changes the robot has passed so far.
        changed_points_xy: (K, 2) float64 changed points (world frame) detected by the
            perception frame run in this step (empty if none ran or nothing changed).
        perception_ran: a perception frame ran in this step.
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
    changes_passed: int
    changed_points_xy: np.ndarray
    perception_ran: bool
    plan_status: str | None
    end_reason: str | None
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class _Pending:
    """A perception result waiting for its latency to elapse."""

    release_t: float
    points_xy: np.ndarray


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def deskew_to_end(
    xyz: np.ndarray, times: np.ndarray, t_start: float, period: float, T_end_start: np.ndarray
) -> np.ndarray:
    """Move scan points into the sensor frame at the end of the scan (planar motion model).

    Args:
        xyz: (N, 3) points, each in the sensor frame at its own time [m].
        times: (N,) point times [s].
        t_start: scan start time [s].
        period: scan duration [s].
        T_end_start: (4, 4) sensor pose at the scan start in the end-of-scan sensor frame
            (from odometry or the estimate): the motion is interpolated linearly in (x, y, yaw).

    Returns:
        (N, 3) float32 points in the end-of-scan sensor frame.
    """
    dx, dy, dyaw = matrix_to_pose2d(T_end_start)
    # 1 at the scan start, 0 at its end (float32: the motion within a scan is small)
    w = (1.0 - np.clip((np.asarray(times) - t_start) / period, 0.0, 1.0)).astype(np.float32)
    a = w * np.float32(dyaw)
    c, s = np.cos(a), np.sin(a)
    x, y = xyz[:, 0], xyz[:, 1]
    out = np.empty((len(xyz), 3), np.float32)
    out[:, 0] = c * x - s * y + w * np.float32(dx)
    out[:, 1] = s * x + c * y + w * np.float32(dy)
    out[:, 2] = xyz[:, 2]
    return out


def isolated_returns(
    ring: np.ndarray,
    column: np.ndarray,
    range_m: np.ndarray,
    beams: int,
    columns: int,
    *,
    max_range_m: float = 10.0,
    abs_tol_m: float = 0.25,
    rel_tol: float = 0.05,
) -> np.ndarray:
    """Near-range returns with no consistent neighbour in the range image (snow, rain).

    A return at range r (< ``max_range_m``) is isolated when none of its 8 neighbours in the
    (ring, column) image (columns wrap around) holds a return within ``max(abs_tol_m,
    rel_tol * r)`` of r. Surfaces and objects, even one column wide, have neighbours along the
    ring or the column; a flake does not.

    Args:
        ring: (N,) int ring per return.
        column: (N,) int column per return.
        range_m: (N,) range per return [m].
        beams: image rows.
        columns: image columns.
        max_range_m: returns farther than this are never flagged [m].
        abs_tol_m: absolute range tolerance [m].
        rel_tol: relative range tolerance.

    Returns:
        (N,) bool, True for isolated near-range returns.
    """
    ring = np.asarray(ring, np.int64)
    column = np.asarray(column, np.int64)
    r = np.asarray(range_m, np.float32)
    # image padded by one empty row above and below and one wrapped column on each side
    img = np.zeros((beams + 2, columns + 2), np.float32)
    img[ring + 1, column + 1] = r
    img[:, 0], img[:, -1] = img[:, -2], img[:, 1]
    centre = img[1:-1, 1:-1]
    tol = np.maximum(np.float32(abs_tol_m), np.float32(rel_tol) * centre)
    lo, hi = centre - tol, centre + tol
    support = np.zeros((beams, columns), bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                nb = img[1 + dr:beams + 1 + dr, 1 + dc:columns + 1 + dc]  # a view, no copy
                support |= (nb >= lo) & (nb <= hi)  # empty cells (0) fail: lo > 0 for r > tol
    return (r < max_range_m) & ~support[ring, column]


def make_detector(perception: Any) -> Any:
    """Build the LaserSAM detector (and its segmenter) from the ``[perception]`` section.

    Raises :class:`EpisodeError` with the library's one-line message when the segmenter is
    unknown or its checkpoint is missing, so that this fails before the teach starts.
    """
    from lasersam import LaserSAM

    try:
        detector = LaserSAM(perception)
        _ = detector.segmenter  # built lazily by the library: build it now
        return detector
    except (ValueError, ImportError, OSError) as exc:
        raise EpisodeError(f"perception: {exc}") from None


class RepeatSession:
    """One repeat of a scenario, stepped one LiDAR period at a time.

    Args:
        scenario: the scenario.
        teach: its teach record (taught, or loaded from the cache, when None).
        seed: overrides ``scenario.seed`` for every random generator of the repeat.
        cache_dir: teach cache folder (see :mod:`sim.teach.cache`).
        progress: show the teach progress bar if the teach runs.

    The perception config is validated (segmenter built) before the teach runs.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        teach: Any | None = None,
        seed: int | None = None,
        cache_dir: str | Path | None = None,
        progress: bool = False,
    ) -> None:
        self.scenario = scenario
        self.seed = int(scenario.seed if seed is None else seed)
        self.detector = make_detector(scenario.perception)  # fail fast, before teaching
        if teach is None:
            from sim.teach.cache import load_or_teach

            teach, self.teach_from_cache = load_or_teach(
                scenario, cache_dir=cache_dir, progress=progress
            )
        else:
            self.teach_from_cache = True
        self.teach = teach
        from lasersam.types import T_cam_vehicle
        from planner.curvilinear import CurvilinearFrame

        # The corridor is the smoothed taught route (the teach drove it within a few cm).
        self.teach_path_xy = np.asarray(teach.route_xy, dtype=np.float64)
        self.frame = CurvilinearFrame(self.teach_path_xy)
        self.T_cam_sensor = T_cam_vehicle()
        self.done = True
        self.end_reason: str | None = None
        self.time = 0.0
        self.last_scan: Any = None
        self.last_detection: Any = None
        self.plan: Any = None

    # ----------------------------------------------------------------- setup
    def reset(self) -> StepInfo:
        """Build the repeat world, put the vehicle at the route start, clear memory and plan."""
        from planner.factory import (
            make_obstacle_memory,
            make_planner,
            make_safety_monitor,
            make_tracker,
        )
        from sim.sensors.lidar import Lidar
        from sim.world.build import build_world
        from sim.world.physics import Simulation

        sc = self.scenario  # the LiDAR applies the repeat's lighting (repeat.time_of_day)
        ss = np.random.SeedSequence(self.seed)
        rng_lidar, rng_odo, rng_loc, rng_plan = (np.random.default_rng(s) for s in ss.spawn(4))
        self.world = build_world(sc, "repeat")
        self.route = self.world.route
        self.vehicle = self.world.vehicle
        self.sim = Simulation(self.world)
        self.lidar = Lidar(self.world, sc.lidar, rng_lidar)
        self.period = 1.0 / sc.lidar.rate_hz
        self.physics_dt = self.sim.dt
        self.tracker_dt = 1.0 / sc.repeat.tracker_hz
        teach = self.teach
        self.localizer = Localizer(
            teach.vertex_poses,
            lambda k: teach.submap(k)[0],
            teach.T_vehicle_sensor,
            voxel_m=sc.localization.voxel_m,
            max_correspondence_m=sc.localization.max_correspondence_m,
        )
        self.odometry = Odometry(rng_odo)
        self.rng_loc = rng_loc
        pc = sc.planner.model_copy(update={"seed": int(rng_plan.integers(0, 2**31 - 1))})
        self.memory = make_obstacle_memory(pc)
        self.planner = make_planner(pc, self.teach_path_xy)
        self.tracker = make_tracker(pc, self.teach_path_xy)
        # issue 16: safety monitor between tracker and wheels (see _safety_check)
        self.safety = make_safety_monitor(pc)
        self._safety_obstacles = np.zeros((0, 2))  # the obstacle memory at the last replan
        self._safety_stopped = False
        self.plan = None
        self.last_scan = None
        self.last_detection = None
        self._pending: deque[_Pending] = deque()
        self.detected_xy: list[np.ndarray] = []
        self.T_truth = self.vehicle.base_pose()
        self.T_est = self.T_truth.copy()  # the repeat starts localized at the first vertex
        self._T_truth_prev = self.T_truth.copy()
        self._T_est_scan_start = self.T_est.copy()
        self._T_truth_scan_start = self.T_truth.copy()
        self._T_end_start = np.eye(4)
        self._last_loc = None
        self._outside = False
        self._map_clouds: dict[int, Any] = {}
        self.time = self.sim.time
        self._next_perception = self.time
        self._next_plan = self.time
        self._p_hint: float | None = None
        self._pq_cache: tuple[float, tuple[float, float]] | None = None
        self._blocked_since: float | None = None
        changes = [i for i in self.world.info.instances if i.changed]
        self._change_ids = [c.id for c in changes]
        self._static_change_xy = np.array([c.xy for c in changes], np.float64).reshape(-1, 2)
        self._movers = {m.instance_id: m for m in self.world.info.movers
                        if hasattr(m, "instance_id")}
        self._static_change_p = (self.frame.to_pq(self._static_change_xy)[:, 0]
                                 if len(self._static_change_xy) else np.zeros(0))
        self.metrics_acc = EpisodeMetrics(
            scenario=sc.name,
            seed=self.seed,
            change_ids=self._change_ids,
            change_radii=np.array([c.radius_m for c in changes], np.float64),
            vehicle_length_m=sc.vehicle.length_m,
            vehicle_width_m=sc.vehicle.width_m,
        )
        self._labels_instance = self.world.info.labels.instance
        self.done = False
        self.end_reason = None
        self.frame_index = 0
        self.frame_record: dict[str, Any] = {}
        self._wall_start = time.perf_counter()
        self._wall_s = 0.0
        self._plan_step(force=True)
        return self._info(False, np.zeros((0, 2)), False, {})

    # ----------------------------------------------------------------- one period
    def step(self, command: tuple[float, float] | None = None) -> StepInfo:
        """Advance one LiDAR period; ``command`` (v [m/s], omega [rad/s]) overrides the tracker."""
        if self.done:
            raise EpisodeError("the episode has ended; call reset()")
        if command is not None:
            v, w = (float(c) for c in command)
            if not (math.isfinite(v) and math.isfinite(w)):
                raise EpisodeError(f"command must be finite, got {command}")
            command = (v, w)
        w0 = time.perf_counter()
        timings: dict[str, float] = {}
        t0 = self.sim.time
        T_ws_start = self.vehicle.sensor_pose()

        new_collision = self._drive(command, timings)                 # tracker + physics
        T_ws_end = self.vehicle.sensor_pose()
        self.time = self.sim.time
        self.T_truth = self.vehicle.base_pose()
        if not self.sim.is_finite() or not np.all(np.isfinite(self.T_truth)):
            return self._finish("non_finite", new_collision, timings, w0)

        t = time.perf_counter()
        scan = self.lidar.scan(T_ws_start, T_ws_end, t0)               # columns over the period
        timings["lidar"] = _ms(t)
        self.last_scan = scan

        self._localize(scan, timings)                                 # GICP vs teach submap
        changed_xy, ran = self._detect_changes(scan, timings)         # LaserSAM at its rate
        self._update_obstacles()                                      # release after latency
        self._planner_ms = None
        self._plan_step()                                             # corridor planner
        if self._planner_ms is not None:
            timings["planner"] = self._planner_ms
        self.frame_index += 1
        self.metrics_acc.frames = self.frame_index
        reason = self._end_reason(new_collision)
        if reason is not None:
            return self._finish(reason, new_collision, timings, w0, changed_xy, ran)
        timings["step"] = _ms(w0)
        for k in ("lidar", "localization", "physics", "step"):
            if k in timings:
                self.metrics_acc.record_timing(k, timings[k])
        info = self._info(new_collision, changed_xy, ran, timings)
        self._record_frame(info, timings)
        self._wall_s = time.perf_counter() - self._wall_start
        return info

    # ----------------------------------------------------------------- stages
    def _drive(self, command: tuple[float, float] | None, timings: dict[str, float]) -> bool:
        """Tracker ticks and physics steps over one LiDAR period; returns a new collision."""
        t_wall = time.perf_counter()
        n_track = max(1, int(round(self.period / self.tracker_dt)))
        n_phys = max(1, int(round(self.tracker_dt / self.physics_dt)))
        t_end = self.sim.time + self.period
        new_collision = False
        for i in range(n_track):
            if command is None:
                self._propagate_estimate()
                x, y, yaw = matrix_to_pose2d(self.T_est)
                v_meas = self.vehicle.velocity()[0]
                v, w = self.tracker.command(x, y, yaw, v_meas, t=self.sim.time)
                v, w = self._safety_check((x, y, yaw), v, w, v_meas)  # issue 16
            else:
                self._propagate_estimate()
                v, w = command
            self.vehicle.set_command(v, w)
            steps = n_phys if i < n_track - 1 else \
                max(0, int(round((t_end - self.sim.time) / self.physics_dt)))
            while steps > 0:
                n = min(CONTACT_CHECK_STEPS, steps)
                self.sim.step(n)
                steps -= n
                contacts = self.vehicle.contact_geoms()
                # a geom without an instance (id 0) is still an obstacle: key it by geom id
                inst = {int(self._labels_instance[g]) or 1_000_000 + g for g in contacts}
                new_collision |= self.metrics_acc.record_contacts(inst)
            self._record_state()
        timings["physics"] = _ms(t_wall)
        return new_collision

    def _safety_check(self, pose: tuple[float, float, float], v: float, w: float,
                      v_meas: float) -> tuple[float, float]:
        """Issue 16: slow or stop before known obstacles; count stops, ask for a replan."""
        if self.safety is None:
            return v, w
        dec = self.safety.check(pose, v, w, v_meas, self._safety_obstacles,
                                self.tracker.yaw_rate_ratio)
        stopped = dec.action == "stop"
        if stopped and not self._safety_stopped:
            self.metrics_acc.record_safety_stop(pose[:2])
        self._safety_stopped = stopped
        if dec.replan:
            self._next_plan = min(self._next_plan, self.sim.time)
        return dec.v, dec.omega

    def _change_positions(self, t: float) -> np.ndarray:
        xy = self._static_change_xy.copy()
        for j, cid in enumerate(self._change_ids):
            mover = self._movers.get(cid)
            if mover is not None:
                xy[j] = mover.pose_at(np.array([t]))[0, :2, 3]
        return xy

    def _true_pq(self) -> tuple[float, float]:
        """(p, q) of the true pose, computed once per sim time."""
        t = self.sim.time
        if self._pq_cache is not None and self._pq_cache[0] == t:
            return self._pq_cache[1]
        x, y, _ = matrix_to_pose2d(self.T_truth)
        p, q = self.frame.to_pq(np.array([[x, y]]), p_hint=self._p_hint)[0]
        self._p_hint = float(p)
        self._pq_cache = (t, (float(p), float(q)))
        return float(p), float(q)

    def _record_state(self) -> None:
        """Sample the truth for the metrics (at the tracker rate)."""
        self.T_truth = self.vehicle.base_pose()
        pose = matrix_to_pose2d(self.T_truth)
        p, q = self._true_pq()
        t = self.sim.time
        cxy = self._change_positions(t)
        cp = self._static_change_p.copy()
        for j, cid in enumerate(self._change_ids):
            if cid in self._movers:
                cp[j] = self.frame.to_pq(cxy[j:j + 1])[0, 0]
        self.metrics_acc.record_step(t, pose, p, q, self.vehicle.velocity()[0], None, cxy, cp)

    def _propagate_estimate(self) -> None:
        """Dead-reckon the estimate with noisy odometry since the last call."""
        T_now = self.vehicle.base_pose()
        self.T_est = self.odometry.predict(self.T_est, self._T_truth_prev, T_now)
        self._T_truth_prev = T_now

    def _deskew(self, scan: Any, index: np.ndarray | slice) -> np.ndarray:
        """Scan points ``index`` moved into the end-of-scan sensor frame (this scan's motion)."""
        return deskew_to_end(scan.xyz[index], scan.time[index], scan.stamp, self.period,
                             self._T_end_start)

    def _localize(self, scan: Any, timings: dict[str, float]) -> None:
        """Update ``T_est`` from the scan (GICP on a deskewed fixed-stride subset of it)."""
        t = time.perf_counter()
        self._propagate_estimate()
        mode = self.scenario.localization.mode
        T_vs = self.teach.T_vehicle_sensor
        prior = self.T_est
        # sensor motion over the scan from the estimate (odometry) or the truth
        if mode == "icp":
            T_start, T_end = self._T_est_scan_start, prior
        else:
            T_start, T_end = self._T_truth_scan_start, self.T_truth
        self._T_end_start = np.linalg.inv(T_end @ T_vs) @ (T_start @ T_vs)
        fallback = False
        if mode == "icp":
            stride = max(1, len(scan) // self.localizer.max_source_points)
            res = self.localizer.localize(self._deskew(scan, slice(None, None, stride)), prior)
            self.T_est = res.T_world_vehicle
            fallback = res.fallback
            self._last_loc = res
        elif mode == "truth":
            self.T_est = self.T_truth.copy()
        else:  # truth_noisy: white noise per frame
            lc = self.scenario.localization
            n = self.rng_loc.normal(0.0, 1.0, 3)
            noise = pose2d_to_matrix(n[0] * lc.noise_xy_m, n[1] * lc.noise_xy_m,
                                     np.deg2rad(lc.noise_yaw_deg) * n[2])
            self.T_est = self.T_truth @ noise
        self._T_est_scan_start = self.T_est.copy()
        self._T_truth_scan_start = self.T_truth.copy()
        err = float(np.linalg.norm(self.T_est[:2, 3] - self.T_truth[:2, 3]))
        self.metrics_acc.record_localization(err, fallback)
        timings["localization"] = _ms(t)

    def _detect_changes(self, scan: Any, timings: dict[str, float]) -> tuple[np.ndarray, bool]:
        """Run LaserSAM when due; queue its changed points (world frame) for release."""
        if self.time + 1e-9 < self._next_perception:
            self.last_detection = None
            return np.zeros((0, 2)), False
        self._next_perception += 1.0 / self.scenario.repeat.perception_hz
        from lasersam import PointCloud

        t = time.perf_counter()
        k = self.localizer.nearest_vertex((self.T_est[0, 3], self.T_est[1, 3]))
        map_cloud = self._map_clouds.get(k)
        if map_cloud is None:  # one object per vertex: the detector caches its NN index on it
            map_xyz, map_int = self.teach.submap(k)
            map_cloud = PointCloud(np.asarray(map_xyz, np.float64),
                                   np.asarray(map_int, np.float32))
            self._map_clouds = {k: map_cloud}
        T_world_sensor_est = self.T_est @ self.teach.T_vehicle_sensor
        T_cam_map = self.T_cam_sensor @ np.linalg.inv(T_world_sensor_est) @ \
            self.teach.vertex_poses[k]
        # Only points inside the camera frustum can be in view: deskew and hand only those to
        # the detector (the same result, ~4x fewer points), then scatter its answers back.
        clutter = isolated_returns(scan.ring, scan.column, scan.range, scan.beams, scan.columns)
        cand = self._frustum(scan.xyz, margin=FRUSTUM_MOTION_MARGIN)
        cand = cand[~clutter[cand]]  # isolated near-range returns (snow, rain) are not objects
        xyz_c = self._deskew(scan, cand)
        keep = self._frustum(xyz_c)
        sub, xyz = cand[keep], xyz_c[keep]
        n = len(scan)
        det = self.detector.detect(
            map_cloud,
            PointCloud(xyz.astype(np.float64), scan.intensity[sub]),
            T_cam_map,
            self.T_cam_sensor,
        )
        changed_sub, in_view_sub = det.changed, det.in_view
        det.changed, det.in_view = _scatter(changed_sub, sub, n), _scatter(in_view_sub, sub, n)
        self._det_subset = sub
        wall_ms = _ms(t)
        timings["perception"] = wall_ms
        self.metrics_acc.record_timing("perception", wall_ms)
        self.last_detection = det
        # ground truth: point-wise over live points in view; corridor = near the teach path
        # ahead (only points predicted or truly changed matter for TP/FP/FN)
        truth_sub = scan.changed[sub]
        T_true = self.T_truth @ self.teach.T_vehicle_sensor
        xy_true = xyz[:, :2] @ T_true[:2, :2].T + T_true[:2, 3]
        in_corr = _scatter(self._corridor_mask(xy_true, in_view_sub & (changed_sub | truth_sub)),
                           sub, n)
        self.metrics_acc.record_perception(det.changed, scan.changed, det.in_view, in_corr)
        idx = np.flatnonzero(changed_sub)
        if len(idx):
            # Obstacle gate: a changed point that lies on the taught map (within the detector's
            # 3D threshold, e.g. ground a mask leaked into) is not an obstacle for the planner.
            # The perception metrics above score the detector's own output, ungated.
            T_map_live = np.linalg.inv(T_cam_map) @ self.T_cam_sensor
            xyz_map = xyz[idx] @ T_map_live[:3, :3].T + T_map_live[:3, 3]
            index = self.detector.map_index(map_cloud)
            idx = idx[index.distance(xyz_map) > index.threshold_m]
        # obstacles go to the map through the estimated pose, as on the robot
        pts = xyz[idx, :2] @ T_world_sensor_est[:2, :2].T + T_world_sensor_est[:2, 3]
        lat = self.scenario.repeat.perception_latency_s
        latency = wall_ms / 1e3 if lat == "measured" else float(lat)
        self._pending.append(_Pending(self.time + latency, pts))
        if len(pts):
            self.detected_xy.append(pts[:: max(1, len(pts) // 200)])
        self._frame_counts = (int(np.count_nonzero(det.changed & scan.changed & det.in_view)),
                              int(np.count_nonzero(det.changed & ~scan.changed & det.in_view)),
                              int(np.count_nonzero(~det.changed & scan.changed & det.in_view)))
        return pts, True

    def _frustum(self, xyz: np.ndarray, margin: float = 0.01) -> np.ndarray:
        """(M,) int64 indices of sensor-frame points inside the virtual camera's frustum.

        ``margin`` widens the half-angle tangents (to pre-select before deskewing).
        """
        cam = self.scenario.perception.camera
        tu = math.tan(math.radians(cam.fov_u_deg) / 2) * 1.02 + margin
        tv = math.tan(math.radians(cam.fov_v_deg) / 2) * 1.02 + margin
        x = xyz[:, 0]  # camera z = sensor x, camera x = -sensor y, camera y = -sensor z
        keep = (x > self.scenario.perception.min_depth_m * 0.9) & (np.abs(xyz[:, 1]) <= tu * x) \
            & (np.abs(xyz[:, 2]) <= tv * x)
        return np.flatnonzero(keep)

    def _corridor_mask(self, xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(N,) bool: ``valid`` points within the corridor half-width and the planning horizon.

        The teach path ahead is sampled every 5 cm; a point's (p, |q|) is that of its nearest
        sample (KD-tree), exact to a few mm inside the corridor.
        """
        out = np.zeros(len(xy), bool)
        p_r = self._p_hint if self._p_hint is not None else 0.0
        horizon = float(getattr(self.planner, "window_m", 14.0))
        q_max = self.scenario.planner.q_max_m
        cand = np.flatnonzero(valid)
        if not len(cand):
            return out
        d = np.linalg.norm(xy[cand] - self.T_truth[:2, 3], axis=1)
        cand = cand[d < horizon + q_max + 1.0]
        if not len(cand):
            return out
        from scipy.spatial import cKDTree

        s = np.arange(max(p_r - q_max, 0.0), min(p_r + horizon + q_max, self.frame.length), 0.05)
        samples = self.frame.to_xy(np.stack([s, np.zeros_like(s)], 1))
        dist, j = cKDTree(samples).query(xy[cand])
        out[cand] = (dist <= q_max) & (s[j] >= p_r) & (s[j] <= p_r + horizon)
        return out

    def _update_obstacles(self) -> None:
        """Release perception results whose latency elapsed into the obstacle memory."""
        robot_xy = self.T_est[:2, 3].copy()
        while self._pending and self._pending[0].release_t <= self.time + 1e-9:
            item = self._pending.popleft()
            self.memory.add(item.points_xy, self.time, robot_xy)

    def _plan_step(self, force: bool = False) -> None:
        """Replan when due; hand the path to the tracker."""
        if not force and self.time + 1e-9 < self._next_plan:
            return
        self._next_plan = max(self._next_plan, self.time) + 1.0 / self.scenario.repeat.planner_hz
        from planner.errors import OutsideCorridorError

        t = time.perf_counter()
        robot_xy = self.T_est[:2, 3].copy()
        obstacles = self.memory.points(self.time, robot_xy)
        self._safety_obstacles = obstacles  # issue 16: what the safety monitor checks against
        pose = matrix_to_pose2d(self.T_est)
        try:
            plan = self.planner.plan(pose, obstacles, self.time)
        except OutsideCorridorError:
            self._outside = True  # ends the episode ("left_corridor")
            return
        self._outside = False
        ms = _ms(t)
        self._planner_ms = ms
        self.metrics_acc.record_timing("planner", ms)
        self.metrics_acc.plan_status_counts[plan.status] += 1
        prev = self.plan
        self.plan = plan
        if prev is None or plan.status != "free" or prev.status != "free":
            self.tracker.set_path(plan.path_xy)
        if plan.status == "blocked":
            self._blocked_since = self._blocked_since if self._blocked_since is not None \
                else self.time
        else:
            self._blocked_since = None

    # ----------------------------------------------------------------- bookkeeping
    def _end_reason(self, new_collision: bool) -> str | None:
        sc = self.scenario
        x, y, _ = matrix_to_pose2d(self.T_truth)
        end = self.teach_path_xy[-1]
        if new_collision:
            return "collision"
        if math.hypot(x - end[0], y - end[1]) <= sc.repeat.goal_tolerance_m:
            self.metrics_acc.reached_goal = True
            return "goal"
        _, q = self._true_pq()
        if abs(q) > sc.planner.q_max_m + CORRIDOR_TOLERANCE_M or self._outside:
            return "left_corridor"
        if self._blocked_since is not None and \
                self.metrics_acc.stopped_for(self.time) >= BLOCKED_STOP_S:
            return "blocked"
        if self.time >= sc.repeat.timeout_s:
            return "timeout"
        return None

    def _finish(self, reason: str, new_collision: bool, timings: dict[str, float], w0: float,
                changed_xy: np.ndarray | None = None, ran: bool = False) -> StepInfo:
        self.done = True
        self.end_reason = reason
        self.vehicle.set_command(0.0, 0.0)
        timings["step"] = _ms(w0)
        self._wall_s = time.perf_counter() - self._wall_start
        info = self._info(new_collision, np.zeros((0, 2)) if changed_xy is None else changed_xy,
                          ran, timings)
        self._record_frame(info, timings)
        return info

    def _info(self, collision: bool, changed_xy: np.ndarray, ran: bool,
              timings: dict[str, float]) -> StepInfo:
        pose = matrix_to_pose2d(self.T_truth)
        p, q = self._true_pq()
        heading = float(self.frame.heading_at(min(max(p, 0.0), self.frame.length)))
        return StepInfo(
            time=self.time,
            pose2d=pose,
            estimated_pose2d=matrix_to_pose2d(self.T_est),
            p=p,
            q=q,
            heading_error=wrap_angle(pose[2] - heading),
            speed=self.vehicle.velocity()[0],
            collision=bool(collision),
            collisions=self.metrics_acc.collisions,
            changes_passed=len(self.metrics_acc.passed),
            changed_points_xy=np.asarray(changed_xy, np.float64).reshape(-1, 2),
            perception_ran=ran,
            plan_status=None if self.plan is None else str(self.plan.status),
            end_reason=self.end_reason,
            timings=dict(timings),
        )

    def _record_frame(self, info: StepInfo, timings: dict[str, float]) -> None:
        rec: dict[str, Any] = {
            "frame": self.frame_index,
            "t": round(info.time, 6),
            "pose": [round(v, 5) for v in info.pose2d],
            "est": [round(v, 5) for v in info.estimated_pose2d],
            "p": round(info.p, 4),
            "q": round(info.q, 4),
            "speed": round(info.speed, 4),
            "cmd": [round(c, 4) for c in self.vehicle.command],
            "plan": info.plan_status,
            "collisions": info.collisions,
            "scan_points": 0 if self.last_scan is None else len(self.last_scan),
            "perception": info.perception_ran,
            "end_reason": info.end_reason,
            "timing_ms": {k: round(v, 3) for k, v in timings.items()},
        }
        if info.perception_ran and hasattr(self, "_frame_counts"):
            tp, fp, fn = self._frame_counts
            rec.update(changed_points=len(info.changed_points_xy), tp=tp, fp=fp, fn=fn)
        loc = self._last_loc
        if loc is not None and self.scenario.localization.mode == "icp":
            rec["loc"] = {"fallback": loc.fallback, "inliers": round(loc.inlier_ratio, 3),
                          "corr_m": round(loc.correction_m, 4)}
        self.frame_record = rec

    def metrics(self, complete: bool = True) -> dict:
        """Metrics of the episode so far (see :mod:`sim.loop.metrics`)."""
        return self.metrics_acc.result(complete=complete, end_reason=self.end_reason,
                                       wall_time_s=self._wall_s)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def _scatter(values: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool array with ``values`` at ``index`` and False elsewhere."""
    out = np.zeros(n, bool)
    out[index] = values
    return out


# --------------------------------------------------------------------------- whole episode
def run_episode(
    scenario: Scenario,
    *,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    progress: bool = True,
    frame_panels: bool = True,
    cache_dir: str | Path | None = None,
    teach: Any | None = None,
) -> dict:
    """Teach (cached) and repeat ``scenario`` once; return the metrics dict.

    With ``out_dir`` it writes, as it goes: ``config.json`` (resolved scenario), ``frames.jsonl``
    (one line per LiDAR frame, flushed), ``metrics.json`` (rewritten every
    ``METRICS_EVERY_FRAMES`` frames with ``complete: false``, and at the end), and at the end
    ``trajectory.png`` and up to ``MAX_PANELS`` frame panels under ``panels/``. On Ctrl-C the
    partial metrics are written with ``complete: false`` and ``end_reason: "interrupted"`` and
    the ``KeyboardInterrupt`` propagates.
    """
    from sim.io.results import JsonlWriter, write_json_atomic

    out = Path(out_dir) if out_dir is not None else None
    if seed is not None:
        scenario = scenario.model_copy(update={"seed": int(seed)})
    session = RepeatSession(scenario, teach=teach, cache_dir=cache_dir, progress=progress)
    writer = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", scenario.model_dump(mode="json"))
        writer = JsonlWriter(out / "frames.jsonl")
    bar = None
    panels: list[dict[str, Any]] = []
    last_panel_t = -1e9
    try:
        session.reset()
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=round(session.frame.length, 1), unit="m", desc=scenario.name,
                       leave=False)
        while not session.done:
            info = session.step()
            if writer is not None:
                writer.write(session.frame_record)
                if session.frame_index % METRICS_EVERY_FRAMES == 0:
                    write_json_atomic(out / "metrics.json", session.metrics(complete=False))
                if frame_panels and info.perception_ran and len(panels) < MAX_PANELS and \
                        info.time - last_panel_t >= PANEL_SPACING_S and _panel_worthy(session):
                    panels.append(_panel_data(session))  # drawn after the loop
                    last_panel_t = info.time
            if bar is not None:
                bar.n = round(min(max(info.p, 0.0), session.frame.length), 1)
                bar.set_postfix_str(f"t={info.time:.1f}s {info.plan_status}", refresh=False)
                bar.refresh()
    except KeyboardInterrupt:
        session.end_reason = "interrupted"
        session.done = True
        if out is not None:
            write_json_atomic(out / "metrics.json", session.metrics(complete=False))
        raise
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    metrics = session.metrics(complete=True)
    metrics["teach_from_cache"] = bool(session.teach_from_cache)
    if out is not None:
        write_json_atomic(out / "metrics.json", metrics)
        _write_trajectory(session, out / "trajectory.png", metrics)
        for data in panels:
            _write_panel(data, out / "panels")
    return metrics


def _panel_worthy(session: RepeatSession) -> bool:
    det, scan = session.last_detection, session.last_scan
    if det is None or det.live_view is None:
        return False
    return bool(len(det.instances) or np.count_nonzero(scan.changed & det.in_view) > 20)


def _panel_data(session: RepeatSession) -> dict[str, Any]:
    """Copy what a frame panel needs from the current detection (drawn after the loop)."""
    det, scan = session.last_detection, session.last_scan
    view = det.live_view
    h, w = view.valid.shape
    truth = np.zeros(h * w, bool)
    found = np.zeros(h * w, bool)
    px = view.point_pixel  # per point of the frustum subset handed to the detector
    sub = session._det_subset
    ok = px >= 0
    truth[px[ok & scan.changed[sub]]] = True
    found[px[ok & det.changed[sub]]] = True
    k = len(det.prompts)
    masks = np.zeros((k, 2, h, w), bool)
    if k and det.map_masks is not None and det.live_masks is not None:
        masks[:, 0], masks[:, 1] = det.map_masks, det.live_masks
    map_rgb = det.map_image if det.map_image is not None else np.zeros((h, w, 3), np.uint8)
    return {
        "name": f"frame_{session.frame_index:05d}.png",
        "map_rgb": map_rgb.copy(),
        "live_rgb": det.live_image.copy(),
        "prompts_uv": det.prompts.copy(),
        "masks": masks,
        "mask_changed": det.mask_changed.copy(),
        "truth_image": truth.reshape(h, w),
        "detected_image": found.reshape(h, w),
        "title": f"{session.scenario.name}  t={session.time:.1f} s  frame {session.frame_index}",
    }


def _write_panel(data: dict[str, Any], folder: Path) -> Path:
    from sim.viz.figures import plot_frame_panel

    data = dict(data)
    return plot_frame_panel(folder / data.pop("name"), **data)


def _write_trajectory(session: RepeatSession, path: Path, metrics: dict) -> None:
    from sim.io.results import read_jsonl
    from sim.viz.figures import ChangeMarker, plot_trajectory

    frames = read_jsonl(path.parent / "frames.jsonl")
    repeat_xy = np.array([f["pose"][:2] for f in frames], np.float64).reshape(-1, 2)
    acc = session.metrics_acc
    changes = []
    for inst in session.world.info.instances:
        if inst.changed:
            xy = session._change_positions(session.time)[session._change_ids.index(inst.id)]
            changes.append(ChangeMarker((float(xy[0]), float(xy[1])), inst.radius_m, inst.cls,
                                        inst.id in acc.passed and inst.id not in acc.collided_with))
    det = np.vstack(session.detected_xy) if session.detected_xy else np.zeros((0, 2))
    plot_trajectory(
        path,
        teach_xy=session.teach_path_xy,
        repeat_xy=repeat_xy,
        changes=changes,
        detected_xy=det[:MAX_DETECTED_POINTS],
        corridor_half_width_m=session.scenario.planner.q_max_m,
        safety_stops_xy=np.array(acc.safety_stop_xy).reshape(-1, 2),  # issue 16
        title=(f"{metrics['scenario']}: {metrics['end_reason']}, "
               f"{metrics['changes']['avoided']}/{metrics['changes']['total']} avoided, "
               f"{metrics['collisions']} collisions"),
    )
