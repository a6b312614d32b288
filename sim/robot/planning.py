"""Planning on the robot: obstacle memory -> corridor planner -> path tracker -> safety monitor.

The planner and the monitor avoid the memory's changes and the taught world's obstacles in the
corridor (:mod:`sim.robot.taught_obstacles`: a rock beside the taught path).

The memory takes each perception frame's obstacle points and forgets what it remembered in the
cells the same scan observed free (only taught ground there: a pedestrian's trail).

The planner replans every ``1 / rate_hz`` s of sim time from the estimated pose over the
obstacle memory's points; a new path goes to the tracker unless both the old and the new plan
follow the teach path (``"free"``), so the tracker keeps its progress along it. Every tracker
command then passes the safety monitor (:mod:`planner.safety`): the footprint swept over the
stopping distance is checked against the obstacles of the last replan; the command is kept,
slowed or stopped, and an intervention brings the next replan forward.

Moving obstacles (:mod:`planner.yielding`): perception's tracks (:mod:`lasersam.tracking`)
come with each frame's points. The cells a moving track covered are left out of what the
planner avoids; a track walking along the path is avoided where it is now (its newest points,
moved on), one crossing the path is yielded to: the tracker's speed is lowered so that it
passes clear, and the safety monitor checks its newest points, moved on to the command's time.
A walker who stands (a track that has moved, still now) is a walker still: the planner and the
safety monitor keep out of a wider disc about it and of the strip in front of it along its
heading (:func:`planner.yielding.standing_hazard`), so the robot passes behind it or waits.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from planner.config import PlannerConfig
from planner.corridor_planner import PlanResult
from planner.errors import OutsideCorridorError
from planner.factory import (
    make_moving_obstacles,
    make_obstacle_memory,
    make_planner,
    make_safety_monitor,
    make_tracker,
)
from planner.yielding import Track, crossing, standing_hazard, yield_speed
from sim.robot.free_space import FREE_CELL_M
from sim.robot.pose import matrix_to_pose2d

SCHEDULE_TOL_S = 1e-9  # a replan due at t runs at t despite float rounding
BACKOFF_SPEED_MPS = 0.2  # deadlock recovery: reverse speed [m/s]
CLEARANCE_CAP_M = 10.0  # path points farther than this from every obstacle get this clearance


def clearance_along(path_xy: np.ndarray, obstacles_xy: np.ndarray) -> np.ndarray:
    """``(N,)`` distance [m] of each path point to the nearest obstacle point (capped)."""
    if len(obstacles_xy) == 0:
        return np.full(len(path_xy), CLEARANCE_CAP_M)
    d, _ = cKDTree(obstacles_xy).query(path_xy, k=1, distance_upper_bound=CLEARANCE_CAP_M)
    return np.minimum(d, CLEARANCE_CAP_M)


class Planning:
    """Obstacle memory, corridor planner and tracker over the teach path.

    Args:
        config: the ``[planner]`` section (its ``seed`` seeds OMPL).
        teach_path_xy: (N, 2) float64 teach path, world frame [m].
        rate_hz: replanning rate [Hz]; the first replan is due at ``start_t`` [s].
        taught_xy: (S, 2) obstacles of the taught world in the corridor, world frame [m]: the
            planner and the safety monitor avoid them beside the memory's changes.
    """

    def __init__(self, config: PlannerConfig, teach_path_xy: np.ndarray, rate_hz: float,
                 start_t: float, taught_xy: np.ndarray | None = None) -> None:
        self.memory = make_obstacle_memory(config)
        # obstacles of the taught world in the corridor (sim.robot.taught_obstacles), always on
        self.taught_xy = (np.zeros((0, 2)) if taught_xy is None
                          else np.asarray(taught_xy, np.float64).reshape(-1, 2))
        self.planner = make_planner(config, teach_path_xy)
        self.tracker = make_tracker(config, teach_path_xy)
        self.rate_hz = float(rate_hz)
        self.next_t = float(start_t)
        self.plan: PlanResult | None = None
        self.outside_corridor = False  # the last replan found the robot outside the corridor
        # sim time the plan became blocked [s] (not while a walker blocks it: the robot waits)
        self.blocked_since: float | None = None
        self.blocked_by_walker = False  # the last plan is blocked with a walker ahead
        self.safety = make_safety_monitor(config)  # None when disabled
        self.safety_obstacles = np.zeros((0, 2))  # memory + taught obstacles at the last replan
        self.changes_xy = np.zeros((0, 2))  # the obstacle memory at the last replan
        self.safety_stop_started = False  # the last command started a hold (a stop onset)
        self.moving = make_moving_obstacles(config)  # None when yielding is off
        self.crossing: list[Track] = []  # moving tracks crossing the path, at the last replan
        self.yielding = False  # the last command was slowed for crossing traffic
        self.yield_started = False  # ... and the one before it was not (a yield onset)
        self.speed_scale = 1.0  # perception health's factor on every command (sim.robot.health)
        self.held_since: float | None = None  # the monitor has held a detour since [s]
        self.backoff_until: float | None = None  # backing off (deadlock recovery) until [s]
        self._config = config

    @property
    def window_m(self) -> float:
        """The planning window ahead of the robot [m]."""
        return float(self.planner.window_m)

    def add_obstacles(self, points_xy: np.ndarray, t: float, T_world_vehicle: np.ndarray,
                      free_xy: np.ndarray | None = None,
                      heights_m: np.ndarray | None = None,
                      t_capture: float | None = None,
                      tracks: Sequence[object] = ()) -> None:
        """Hand changed points (K, 2) world frame [m] seen at sim time ``t`` to the memory.

        ``free_xy``: (F, 2) centres of ``FREE_CELL_M`` cells the same scan observed free
        (:mod:`sim.robot.free_space`); the memory forgets what lies within half a cell of one.
        ``heights_m``: (K,) each point's height above the vehicle's ground [m] (tall objects
        stay out of the memory's blind-spot store). ``t_capture``: when the scan was taken [s]
        (default ``t``): moving tracks are predicted from it. ``tracks``: perception's tracks
        after this frame (:meth:`sim.robot.perception.ChangeDetection.track`).
        """
        moving = None
        if self.moving is not None:
            self.moving.update(points_xy, t if t_capture is None else t_capture, tracks)
            moving = self.moving.trail_mask(points_xy)  # out of the blind-spot store
        self.memory.add(points_xy, t, T_world_vehicle[:2, 3].copy(), heights_m, moving)
        if free_xy is not None and len(free_xy):
            self.memory.clear_free(free_xy, FREE_CELL_M / 2)

    def due(self, t: float) -> bool:
        """A replan is due at sim time ``t`` [s]."""
        return t + SCHEDULE_TOL_S >= self.next_t

    def replan(self, t: float, T_world_vehicle: np.ndarray) -> PlanResult | None:
        """Plan from the estimated pose over the remembered obstacles; hand the path on.

        Returns the plan, or None when the pose is outside the corridor (the previous plan is
        kept and :attr:`outside_corridor` set).
        """
        self.next_t = max(self.next_t, t) + 1.0 / self.rate_hz
        changes = self.memory.points(t, T_world_vehicle[:2, 3].copy())
        self.changes_xy = changes  # the memory's points at this replan
        changes = self._without_traffic(changes, t)
        obstacles = np.vstack([changes, self.taught_xy]) if len(self.taught_xy) else changes
        self.safety_obstacles = obstacles  # what the safety monitor checks (+ crossing traffic)
        try:
            plan = self.planner.plan(matrix_to_pose2d(T_world_vehicle), obstacles, t)
        except OutsideCorridorError:
            self.outside_corridor = True
            return None
        self.outside_corridor = False
        prev, self.plan = self.plan, plan
        if prev is None or plan.status != "free" or prev.status != "free":
            self.tracker.set_path(plan.path_xy)
        # the path's clearance to what it passes: the tracker slows where it is tight
        self.tracker.set_clearance(clearance_along(self.tracker.path_xy, obstacles))
        self.blocked_by_walker = plan.status == "blocked" and \
            self._walker_ahead(T_world_vehicle[:2, 3])
        if plan.status != "blocked" or self.blocked_by_walker:
            self.blocked_since = None
        elif self.blocked_since is None:
            self.blocked_since = t
        return plan

    def blocked_for(self, t: float) -> float:
        """How long the plan has been blocked at sim time ``t`` [s] (0: it is not).

        Time blocked by a walker ahead does not count (:attr:`blocked_by_walker`): the robot
        waits behind a person standing on the path, or one walking across it, as long as it
        takes; the clock starts when the walker no longer blocks it.
        """
        return 0.0 if self.blocked_since is None else max(0.0, t - self.blocked_since)

    def _walker_ahead(self, xy: np.ndarray) -> bool:
        """A walker (a moving track, or one that has moved and stands) blocks the corridor ahead.

        Its newest centroid within the planning window ahead of the robot (from 1 m behind
        it) and laterally within the corridor's half-width plus the vehicle's half-width, the
        standing clearance and its own radius.
        """
        if self.moving is None:
            return False
        walkers = self.moving.moving() + self.moving.standing()
        if not walkers:
            return False
        cfg, frame = self._config, self.planner.frame
        p0 = float(frame.to_pq(np.asarray(xy, np.float64).reshape(1, 2))[0, 0])
        for k in walkers:
            p, q = frame.to_pq(np.asarray(k.centroids[-1], np.float64).reshape(1, 2),
                               p_hint=p0)[0]
            reach = cfg.q_max_m + 0.5 * cfg.footprint_width_m + \
                cfg.yield_standing_clearance_m + k.radius_m
            if -1.0 <= p - p0 <= self.window_m and abs(q) <= reach:
                return True
        return False

    def _without_traffic(self, changes: np.ndarray, t: float) -> np.ndarray:
        """The memory's points less moving tracks' cells; along-path tracks where they are now.

        Sets :attr:`crossing` (the tracks to yield to); adds the keep-out of standing walkers.
        """
        self.crossing = []
        if self.moving is None:
            return changes
        cfg = self._config
        hazards = [standing_hazard(k, cfg.yield_standing_clearance_m, cfg.yield_standing_reach_m)
                   for k in self.moving.standing()]
        tracks = self.moving.moving()
        if not tracks:
            return np.vstack([changes, *hazards])
        path = self.planner.frame.points  # the teach path
        along = []
        for k in tracks:
            if crossing(k, path, self._config.yield_crossing_deg):
                self.crossing.append(k)
            else:
                along.append(self._now(k, t))
        static = changes[~self.moving.trail_mask(changes)]
        return np.vstack([static, *along, *hazards])

    @staticmethod
    def _now(track: Track, t: float) -> np.ndarray:
        """A track's newest points, moved on at its velocity to time ``t`` [s]."""
        return track.points + track.velocity * (t - track.times[-1])

    def command(self, T_world_vehicle: np.ndarray, speed_mps: float, t: float
                ) -> tuple[float, float]:
        """The (v [m/s], omega [rad/s]) command for the wheels at sim time ``t`` [s].

        The tracker's command from the estimated pose and measured speed, through the safety
        monitor (:meth:`guard`).
        """
        if self.backoff_until is not None:
            if t < self.backoff_until:  # deadlock recovery: straight back, through the monitor
                return self.guard(T_world_vehicle, -BACKOFF_SPEED_MPS, 0.0, speed_mps, t)
            self.backoff_until = None
            self.next_t = min(self.next_t, t)  # replan from where it backed off to
        x, y, yaw = matrix_to_pose2d(T_world_vehicle)
        v, w = self.tracker.command(x, y, yaw, speed_mps, t=t)
        v, w = self._yield(v, w, speed_mps, t)
        out = self.guard(T_world_vehicle, v, w, speed_mps, t)
        self._watch_deadlock(v, t)
        return out

    def _watch_deadlock(self, v: float, t: float) -> None:
        """Start a back-off when the monitor has held a detour for ``safety_backoff_s``.

        Only for a forward command held on static obstacles (no moving track: a robot waits for
        a pedestrian, it does not back away from one) under an "avoid" plan (a "blocked" one
        stops for good).
        """
        cfg = self._config
        held = (self.safety is not None and self.safety.holding and v > 0.0
                and self.plan is not None and self.plan.status == "avoid" and not self.crossing
                and not (self.moving is not None and self.moving.moving())
                and cfg.safety_backoff_s > 0.0)
        if not held:
            self.held_since = None
            return
        if self.held_since is None:
            self.held_since = t
        elif t - self.held_since >= cfg.safety_backoff_s:
            self.held_since = None
            self.backoff_until = t + cfg.safety_backoff_m / BACKOFF_SPEED_MPS

    def _yield(self, v: float, w: float, speed_mps: float, t: float) -> tuple[float, float]:
        """Lower a forward command so that crossing traffic passes clear (planner.yielding)."""
        was = self.yielding
        self.yielding = False
        if self.crossing and v > 0.0:
            cfg = self._config
            tr = self.tracker
            ahead = tr.progress_s + np.arange(0.0, cfg.yield_horizon_s * cfg.max_speed_mps
                                              + 0.1, 0.1)
            ahead = np.clip(ahead, 0.0, tr.frame.length)
            path = tr.frame.to_xy(np.c_[ahead, np.zeros_like(ahead)])
            v_y = yield_speed(path, v, speed_mps, self.crossing, t,
                              self.planner.footprint.radius_m,
                              cfg.yield_clearance_m, cfg.safety_decel_mps2,
                              horizon_s=cfg.yield_horizon_s)
            if v_y < v:
                self.yielding = True
                w, v = w * v_y / v, v_y
        self.yield_started = self.yielding and not was
        return v, w

    def guard(self, T_world_vehicle: np.ndarray, v: float, w: float, speed_mps: float,
              t: float) -> tuple[float, float]:
        """Pass a (v, omega) command through the safety monitor; the command it lets through.

        Any command goes through here: the tracker's, or an outside one (a gymnasium agent's).
        Sets :attr:`safety_stop_started` when this command starts a safety stop; an
        intervention brings the next replan forward. The command is then scaled by
        :attr:`speed_scale` (perception health: slow in heavy clutter, 0 when swamped).
        """
        self.safety_stop_started = False
        k = self.speed_scale
        if self.safety is None:
            return v * k, w * k
        # one stop per hold of the monitor (a stop, held until released), not per zeroed command
        was_holding = self.safety.holding
        obstacles = self.safety_obstacles
        if self.crossing:  # crossing traffic where it is now
            obstacles = np.vstack([obstacles, *(self._now(k, t) for k in self.crossing)])
        dec = self.safety.check(matrix_to_pose2d(T_world_vehicle), v, w, speed_mps,
                                obstacles, self.tracker.yaw_rate_ratio)
        self.safety_stop_started = self.safety.holding and not was_holding
        if dec.replan:
            self.next_t = min(self.next_t, t)
        return dec.v * k, dec.omega * k
