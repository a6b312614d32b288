from __future__ import annotations

import numpy as np

from lasersam.tracking import Tracker, instances_from_points
from planner.config import PlannerConfig
from sim.robot.planning import Planning
from tests.planner.test_yielding import blob


def planning(**cfg: object) -> Planning:
    path = np.stack([np.linspace(0.0, 40.0, 161), np.zeros(161)], axis=1)
    return Planning(PlannerConfig(**cfg), path, rate_hz=2.0, start_t=0.0)


def feed(pl: Planning, n: int = 6) -> float:
    """A pedestrian walking +y at 1 m/s across the path at x = 4 (from y = -4) and a static
    box at (12, 3), seen at 3 Hz by a robot standing at the origin. Returns the last time."""
    T = np.eye(4)
    t = 0.0
    tracker = Tracker()  # perception's
    for i in range(n):
        t = i / 3.0
        pts = np.vstack([blob(4.0, -4.0 + t), blob(12.0, 3.0)])
        pl.add_obstacles(pts, t, T, t_capture=t,
                         tracks=tracker.update(instances_from_points(pts), t))
    return t


def test_crossing_pedestrian_is_yielded_to_not_avoided() -> None:
    pl = planning()
    t = feed(pl)
    pl.replan(t, np.eye(4))
    assert len(pl.crossing) == 1
    k = pl.crossing[0]
    assert abs(k.velocity[0]) < 1e-6 and 0.8 < k.velocity[1] < 1.2  # perception's filter
    # the memory holds the walk's trail; the planner and the monitor do not (the static box
    # stays)
    walk = (np.abs(pl.changes_xy[:, 0] - 4.0) < 0.5)
    assert walk.any()
    obs = pl.safety_obstacles
    assert not (np.abs(obs[:, 0] - 4.0) < 0.5).any()
    assert (np.hypot(obs[:, 0] - 12.0, obs[:, 1] - 3.0) < 0.5).any()
    # robot (tau, 0) at 1 m/s, pedestrian (4, -2.33 + tau): distance^2 = (4 - tau)^2 +
    # (tau - 2.33)^2, smallest at tau = 3.17: 1.39 -> 1.18 m, less than the 1.03 m robot +
    # 0.4 m clearance + 0.28 m pedestrian (the blob's half-diagonal): the command is slowed
    v, w = pl.command(np.eye(4), 1.0, t)
    assert pl.yielding and pl.yield_started
    assert 0.0 <= v < 0.9
    # a second command while still yielding is no new onset
    pl.command(np.eye(4), v, t + 0.01)
    assert pl.yielding and not pl.yield_started


def test_yielding_off_keeps_the_trail_as_obstacles() -> None:
    pl = planning(yield_enabled=False)
    t = feed(pl)
    pl.replan(t, np.eye(4))
    assert pl.crossing == [] and pl.moving is None
    assert (np.abs(pl.safety_obstacles[:, 0] - 4.0) < 0.5).any()
    pl.command(np.eye(4), 1.0, t)
    assert not pl.yielding


def test_a_held_detour_backs_off_after_safety_backoff_s() -> None:
    # a cone 0.1 m ahead of the bumper (inside the 0.25 m margin's reach of any forward move)
    # under a detour plan: the monitor holds every forward command; after 3 s held the robot
    # backs straight off at 0.2 m/s for 0.5 m (2.5 s), then follows its tracker again
    from planner.plan_result import PlanResult

    pl = planning(safety_backoff_s=3.0, safety_backoff_m=0.5)
    pl.safety_obstacles = blob(0.76 + 0.1 + 0.2, 0.0)
    pl.plan = PlanResult("avoid", pl.tracker.path_xy, None, 0.0, 0.0)
    T = np.eye(4)
    cmds = [(t, *pl.command(T, 0.0, t)) for t in np.arange(0.0, 6.0, 0.05)]
    held = [c for c in cmds if c[0] < 3.0]
    assert all(v == 0.0 for _, v, _ in held)  # held: forward blocked
    back = [c for c in cmds if 3.05 <= c[0] < 5.5]
    assert back and all(v == -0.2 and w == 0.0 for _, v, w in back)
    assert all(v >= 0.0 for t, v, _ in cmds if t >= 5.55)  # done: the tracker's again
    # a "blocked" plan is never backed off from
    pl = planning(safety_backoff_s=3.0)
    pl.safety_obstacles = blob(0.76 + 0.1 + 0.2, 0.0)
    pl.plan = PlanResult("blocked", pl.tracker.path_xy, 0.0, 0.0, 0.0)
    assert all(pl.command(T, 0.0, t)[0] >= 0.0 for t in np.arange(0.0, 6.0, 0.05))


def walk_and_stand(pl: Planning) -> float:
    """A walker crossing towards +y at x = 6 at 1 m/s, standing on the path (y = 0) from t = 2 s
    to 6 s, seen at 3 Hz by a robot standing at the origin. Returns the last time."""
    tracker, t = Tracker(), 0.0  # perception's
    for i in range(19):
        t = i / 3.0
        pts = blob(6.0, min(-2.0 + t, 0.0))
        pl.add_obstacles(pts, t, np.eye(4), t_capture=t,
                         tracks=tracker.update(instances_from_points(pts), t))
    return t


def test_a_walker_standing_on_the_path_is_not_passed_in_front_of() -> None:
    # a walker crosses towards +y at x = 6 and stops on the path (y = 0) for 3 s: the planner
    # and the monitor keep out of a disc 1 m wider than it and of the strip ahead of it (+y,
    # 3 m); the walker's own points alone would leave room to pass on its +y side
    pl = planning()
    t = walk_and_stand(pl)
    pl.replan(t, np.eye(4))
    (k,) = pl.moving.standing()
    obs = pl.safety_obstacles
    assert (np.hypot(obs[:, 0] - 6.0, obs[:, 1] - 1.2) < 0.1).any()  # within the disc
    assert (np.hypot(obs[:, 0] - 6.0, obs[:, 1] - 3.0) < 0.1).any()  # the strip, ahead
    assert not (obs[:, 1] < -1.4).any()  # behind it: only the disc's extent


def test_a_walker_standing_on_the_path_stops_the_blocked_clock() -> None:
    # the walker of the test above, standing on the path at x = 6 in a corridor 1.5 m wide: the
    # plan is blocked, by a walker ahead, and the robot waits for it: no blocked time counts
    pl = planning(q_max_m=1.5)
    t, T = walk_and_stand(pl), np.eye(4)
    plan = pl.replan(t, T)
    assert plan is not None and plan.status == "blocked"
    assert pl.blocked_by_walker and pl.blocked_for(t + 30.0) == 0.0
    # a barrier across the corridor that never moved (no tracks): blocked, and the clock runs
    wall = planning(q_max_m=1.5)
    for i in range(6):  # seen as often as the memory needs
        wall.add_obstacles(np.c_[np.full(41, 6.0), np.linspace(-2.0, 2.0, 41)], i / 3.0, T,
                           t_capture=i / 3.0, tracks=[])
    assert wall.replan(2.0, T).status == "blocked" and not wall.blocked_by_walker
    assert wall.blocked_for(12.0) == 10.0
