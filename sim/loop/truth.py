"""Ground truth and scoring of a repeat: an observer outside the robot.

:class:`TruthObserver` reads the simulator (the vehicle's true pose, its contacts, the changes'
positions, the scan's per-point ``changed`` flags) and feeds the episode's metrics
(:class:`~sim.loop.metrics.EpisodeMetrics`). Nothing in :mod:`sim.robot` reads it.

- pose: the true pose and its (p, q) on the teach path, sampled at the tracker rate.
- contacts: collision onsets between a vehicle geom and any non-ground geom, each classified
  (:meth:`TruthObserver.classify_collision`): a pedestrian walking into the standing robot; a
  change the obstacle memory held for at least the stopping time (``detected_object``: the
  safety monitor exists to make this impossible); any other change (``undetected_object``:
  never held, or held too briefly to stop); anything else (``other``: the taught world).
  The memory is read after each replan (:meth:`TruthObserver.observe_obstacles`).
- perception: the detector's output against the scan's ground truth, point-wise over the live
  points in the camera view, also restricted to the scoring corridor
  (:class:`lasersam.metrics.Corridor`: the teach path's ``q_max`` half-width over the planning
  window ahead of the robot's true arc length).
- removed objects: teach objects absent in the repeat (``removed`` instances) are no changes to
  avoid; :meth:`TruthObserver.removed_map_mask` marks the teach map points that belong to one
  (from the teach record's per-point instance labels), for scoring ``Detection.removed`` over
  the map points in the camera view (``perception.removed`` in the metrics).
- drivable changes (lower than the vehicle's ground clearance) are no changes to avoid, and a
  contact with one is no collision (they have no contacts in the world either).
- triggered pedestrians: the world's side of the loop; :meth:`TruthObserver.sample` fires a
  pedestrian's trigger the first time its condition holds for the robot's true pose.
- end reasons: see :mod:`sim.loop.session`.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from lasersam.metrics import Corridor, confusion
from lasersam.types import PinholeCamera
from planner.curvilinear import CurvilinearFrame
from sim.config import Scenario
from sim.loop.metrics import EpisodeMetrics
from sim.robot.perception import ChangeFrame
from sim.robot.pose import matrix_to_pose2d, wrap_angle
from sim.sensors.lidar import Scan
from sim.teach.record import TeachRecord
from sim.world.build import World

BLOCKED_STOP_S = 10.0  # standing this long with a blocked plan ends the episode
# (long enough for a crossing pedestrian to clear the corridor and the obstacle memory)
BLOCKED_MOVE_M = 0.25  # "standing": the vehicle stayed within this of where it is [m]
# (a robot that creeps a few cm at a time before a barrier is still stuck)
CORRIDOR_TOLERANCE_M = 0.5  # true |q| beyond q_max + this ends the episode ("left_corridor")
UNLABELLED_GEOM_ID = 1_000_000  # contact keys of geoms without an instance: this + geom id
HELD_TOL_M = 0.3  # the memory holds a change when a point lies within its radius + this [m]
STANDING_MPS = 0.1  # below this speed the robot is standing (a pedestrian walked into it)


class Standstill:
    """Whether the vehicle stayed within ``radius_m`` of where it is for the last ``window_s``.

    Fed with positions (:meth:`add`, times not decreasing); :meth:`held` answers for the
    newest one. A robot that creeps a few cm at a time stays within the radius: it is
    standing, whatever its speed samples say.
    """

    def __init__(self, window_s: float, radius_m: float) -> None:
        self.window_s = float(window_s)
        self.radius_m = float(radius_m)
        self._h: deque[tuple[float, float, float]] = deque()  # (t, x, y)

    def add(self, t: float, x: float, y: float) -> None:
        """One position (x, y) [m] at time ``t`` [s]."""
        self._h.append((float(t), float(x), float(y)))
        # keep one sample at or before the window's start
        while len(self._h) >= 2 and self._h[1][0] <= t - self.window_s:
            self._h.popleft()

    def held(self, t: float) -> bool:
        """True if the positions since ``t - window_s`` all lie within the radius of the last."""
        h = self._h
        if not h or h[0][0] > t - self.window_s + 1e-9:
            return False
        x, y = h[-1][1], h[-1][2]
        return all(math.hypot(hx - x, hy - y) <= self.radius_m for _, hx, hy in h)


class TruthObserver:
    """The true state of one repeat and its scoring.

    Args:
        scenario: the scenario (vehicle size, corridor, goal tolerance, timeout).
        world: the built repeat world (vehicle, instances, movers, labels).
        frame: curvilinear frame of the teach path.
        corridor: the scoring corridor.
        seed: the episode seed (reported in the metrics).
        teach: the teach record (its per-point instance labels give the removed map points);
            None: removals are not scored.
    """

    def __init__(self, scenario: Scenario, world: World, frame: CurvilinearFrame,
                 corridor: Corridor, seed: int, teach: TeachRecord | None = None) -> None:
        self.scenario = scenario
        self.vehicle = world.vehicle
        self.frame = frame
        self.corridor = corridor
        self.teach = teach
        self._labels_instance = world.info.labels.instance
        self.removed_ids = np.array([i.id for i in world.info.instances if i.removed], np.int64)
        self._drivable = {i.id for i in world.info.instances if i.drivable}
        self._triggered = [m for m in world.info.movers
                           if getattr(m, "waits_for_trigger", False)]
        cam = scenario.perception.camera
        self._camera = PinholeCamera(cam.width, cam.height, cam.fov_u_deg, cam.fov_v_deg)
        changes = [i for i in world.info.instances if i.changed and not i.drivable]
        self.change_ids = [c.id for c in changes]
        self._static_change_xy = np.array([c.xy for c in changes], np.float64).reshape(-1, 2)
        self._movers = {m.instance_id: m for m in world.info.movers if hasattr(m, "instance_id")}
        self._static_change_p = (frame.to_pq(self._static_change_xy)[:, 0]
                                 if len(self._static_change_xy) else np.zeros(0))
        self.metrics = EpisodeMetrics(
            scenario=scenario.name,
            seed=seed,
            change_ids=self.change_ids,
            change_radii=np.array([c.radius_m for c in changes], np.float64),
            change_moving=np.array([c.id in self._movers for c in changes], bool),
            vehicle_length_m=scenario.vehicle.length_m,
            vehicle_width_m=scenario.vehicle.width_m,
        )
        # per change: (time, vehicle speed) since when the obstacle memory holds it, or None
        self._held: list[tuple[float, float] | None] = [None] * len(changes)
        self._change_radii = np.array([c.radius_m for c in changes], np.float64)
        self.frame_counts: tuple[int, int, int] | None = None  # last perception frame's
        self.p = 0.0
        self.q = 0.0
        self._p_hint: float | None = None  # the projection searches near the last p
        self._mover_last: dict[int, tuple[bytes, float]] = {}  # change -> (its xy bytes, its p)
        self._standing = Standstill(BLOCKED_STOP_S, BLOCKED_MOVE_M)
        self.T_world_vehicle = self.vehicle.base_pose()
        self._observe()

    # ------------------------------------------------------------------ pose
    def _observe(self) -> None:
        """Read the true pose and project it onto the teach path."""
        self.T_world_vehicle = self.vehicle.base_pose()
        x, y, _ = matrix_to_pose2d(self.T_world_vehicle)
        p, q = self.frame.to_pq(np.array([[x, y]]), p_hint=self._p_hint)[0]
        self.p, self.q = float(p), float(q)
        self._p_hint = self.p

    def sample(self, t: float) -> None:
        """Sample the truth for the metrics at sim time ``t`` [s] (at the tracker rate)."""
        self._observe()
        pose = matrix_to_pose2d(self.T_world_vehicle)
        self._standing.add(t, pose[0], pose[1])
        self._fire_triggers(t, pose)
        cxy = self.change_positions(t)
        cp = self._static_change_p.copy()
        for j, cid in enumerate(self.change_ids):
            if cid in self._movers:
                cp[j] = self._mover_p(j, cxy[j])
        self.metrics.record_step(t, pose, self.p, self.q, self.vehicle.velocity()[0], None,
                                 cxy, cp)

    def _mover_p(self, j: int, xy: np.ndarray) -> float:
        """Arc length [m] of change ``j`` (a mover) at ``xy`` (2,): reused while it stands."""
        key = xy.tobytes()
        last = self._mover_last.get(j)
        if last is None or last[0] != key:
            last = self._mover_last[j] = (key, float(self.frame.to_pq(xy[None])[0, 0]))
        return last[1]

    def _fire_triggers(self, t: float, pose: tuple[float, float, float]) -> None:
        """Start each waiting pedestrian whose trigger holds for the true pose now."""
        if not self._triggered:
            return
        for m in self._triggered:
            if m.trigger_holds(np.asarray(pose[:2]), self.p):  # type: ignore[attr-defined]
                m.trigger(t)  # type: ignore[attr-defined]
        self._triggered = [m for m in self._triggered if m.waits_for_trigger]  # type: ignore

    def pose2d(self) -> tuple[float, float, float]:
        """True (x, y, yaw) [m, m, rad]."""
        return matrix_to_pose2d(self.T_world_vehicle)

    def heading_error(self) -> float:
        """True yaw minus the path heading at p, wrapped [rad]."""
        heading = float(self.frame.heading_at(min(max(self.p, 0.0), self.frame.length)))
        return wrap_angle(self.pose2d()[2] - heading)

    def is_finite(self) -> bool:
        """The true pose is finite."""
        return bool(np.all(np.isfinite(self.T_world_vehicle)))

    def change_positions(self, t: float) -> np.ndarray:
        """(C, 2) float64 positions of the changes at sim time ``t``, world frame [m]."""
        xy = self._static_change_xy.copy()
        for j, cid in enumerate(self.change_ids):
            mover = self._movers.get(cid)
            if mover is not None:
                xy[j] = mover.pose_at(np.array([t]))[0, :2, 3]
        return xy

    # ------------------------------------------------------------------ scoring
    def record_contacts(self, t: float | None = None) -> bool:
        """Record the vehicle's contacts at sim time ``t``; True when a collision started."""
        # a geom without an instance (id 0) is still an obstacle: key it by geom id
        inst = {int(self._labels_instance[g]) or UNLABELLED_GEOM_ID + g
                for g in self.vehicle.contact_geoms()} - self._drivable
        t = self.metrics.sim_time_s if t is None else float(t)
        for iid in sorted(inst - self.metrics.contacts_now):
            kind, held_s = self.classify_collision(iid, t)
            self.metrics.record_collision(t, iid, kind, float(self.vehicle.velocity()[0]), held_s)
        return self.metrics.record_contacts(inst)

    def observe_obstacles(self, t: float, obstacles_xy: np.ndarray) -> None:
        """Note which changes the obstacle memory (K, 2) [m] holds at sim time ``t`` [s]."""
        if not self.change_ids:
            return
        cxy = self.change_positions(t)
        pts = np.asarray(obstacles_xy, np.float64).reshape(-1, 2)
        speed = float(self.vehicle.velocity()[0])
        for j in range(len(self.change_ids)):
            held = len(pts) > 0 and bool(
                np.min(np.linalg.norm(pts - cxy[j], axis=1))
                <= self._change_radii[j] + HELD_TOL_M)
            if not held:
                self._held[j] = None
            elif self._held[j] is None:
                self._held[j] = (float(t), abs(speed))

    def classify_collision(self, instance: int, t: float) -> tuple[str, float | None]:
        """The kind of a collision with ``instance`` at sim time ``t`` and how long it was held.

        ``detected_object`` when the memory held the change from a time h at which the robot,
        at speed v, could stop in ``safety_latency_s + v / safety_decel_mps2`` before t.
        """
        if instance not in self.change_ids:
            return "other", None
        j = self.change_ids.index(instance)
        if instance in self._movers and abs(float(self.vehicle.velocity()[0])) < STANDING_MPS:
            return "pedestrian_into_stopped_robot", None
        held = self._held[j]
        if held is None:
            return "undetected_object", None
        pl = self.scenario.planner
        held_s = t - held[0]
        stop_s = pl.safety_latency_s + held[1] / pl.safety_decel_mps2
        return ("detected_object" if held_s >= stop_s else "undetected_object"), held_s

    def record_safety_stop(self) -> None:
        """Record a safety-monitor stop at the true vehicle position."""
        self.metrics.record_safety_stop(tuple(self.T_world_vehicle[:2, 3]))

    def score_localization(self, T_world_vehicle_est: np.ndarray, fallback: bool) -> None:
        """Record the estimate's position error against the true pose."""
        err = float(np.linalg.norm(T_world_vehicle_est[:2, 3] - self.T_world_vehicle[:2, 3]))
        self.metrics.record_localization(err, fallback)

    def score_perception(self, frame: ChangeFrame, scan: Scan, T_vehicle_sensor: np.ndarray,
                         at: tuple[np.ndarray, float] | None = None) -> None:
        """Score one perception frame against the scan's ground truth.

        Only points predicted or truly changed matter for TP/FP/FN, so only those are tested
        against the corridor, at their true world positions: through the true pose and arc
        length at the scan's end, ``at`` = :meth:`scan_truth` taken then (None: now).
        """
        T_world_vehicle, p = self.scan_truth() if at is None else at
        det, sub = frame.detection, frame.index
        T_true = T_world_vehicle @ T_vehicle_sensor
        xy_true = frame.xyz[:, :2] @ T_true[:2, :2].T + T_true[:2, 3]
        scored = det.in_view[sub] & (det.changed[sub] | scan.changed[sub])
        in_corridor = np.zeros(len(scan), bool)
        in_corridor[sub[scored]] = self.corridor.mask(xy_true[scored], robot_s=p)
        self.metrics.record_perception(det.changed, scan.changed, det.in_view, in_corridor)
        self.frame_counts = confusion(det.changed, scan.changed, det.in_view)
        if det.removed is not None and frame.vertex is not None and self.teach is not None:
            truth = self.removed_map_mask(frame.vertex)
            xyz = np.asarray(frame.map_cloud.xyz, np.float64)
            self.metrics.record_removed(np.asarray(det.removed, bool), truth,
                                        self.map_in_view(xyz, frame.T_cam_map))

    def scan_truth(self) -> tuple[np.ndarray, float]:
        """A copy of the true vehicle pose (4, 4) and arc length [m] now, to score a frame later."""
        return self.T_world_vehicle.copy(), float(self.p)

    def removed_map_mask(self, k: int) -> np.ndarray:
        """(M,) bool: which points of vertex k's submap belong to a removed teach object.

        The submap is the perception frame's map cloud (vertex frame), point for point.
        """
        if self.teach is None:
            raise ValueError("the observer has no teach record")
        return np.isin(self.teach.submap_instances(k), self.removed_ids)

    def map_in_view(self, xyz_map: np.ndarray, T_cam_map: np.ndarray) -> np.ndarray:
        """(M,) bool: map points (M,3) [m] that project into the virtual camera."""
        p = xyz_map @ T_cam_map[:3, :3].T + T_cam_map[:3, 3]
        front = p[:, 2] > self.scenario.perception.min_depth_m
        u, v = self._camera.project(np.where(front[:, None], p, 1.0))
        return front & (u >= 0) & (u < self._camera.width) & (v >= 0) & (v < self._camera.height)

    def end_reason(self, t: float, new_collision: bool, outside_corridor: bool,
                   blocked: bool, swamped: bool = False) -> str | None:
        """Why the episode ends now, or None.

        Args:
            t: sim time [s].
            new_collision: a collision started in this step.
            outside_corridor: the planner found the estimated pose outside its corridor.
            blocked: the plan has been blocked (not by a walker) for ``BLOCKED_STOP_S``.
            swamped: the robot's perception health says swamped (it stopped for it).
        """
        sc = self.scenario
        x, y, _ = self.pose2d()
        end = self.corridor.path_xy[-1]
        if new_collision:
            return "collision"
        if math.hypot(x - end[0], y - end[1]) <= sc.repeat.goal_tolerance_m:
            self.metrics.reached_goal = True
            return "goal"
        if abs(self.q) > sc.planner.q_max_m + CORRIDOR_TOLERANCE_M or outside_corridor:
            return "left_corridor"
        if (blocked or swamped) and self._standing.held(t):
            return "perception_swamped" if swamped else "blocked"
        if t >= sc.repeat.timeout_s:
            return "timeout"
        return None
