from __future__ import annotations

import numpy as np
import pytest

from planner.curvilinear import CurvilinearFrame
from planner.errors import PlannerInputError
from planner.tracker import PathTracker
from planner.unicycle import Unicycle, drive
from tests.planner.conftest import s_curve


def test_unicycle_hand_computed() -> None:
    r = Unicycle()
    for _ in range(10):
        r.step(1.0, 0.0, 0.1)
    assert r.x == pytest.approx(1.0) and r.y == pytest.approx(0.0)
    # a quarter circle of radius 2: v = 1, omega = 0.5 for pi s
    r = Unicycle()
    for _ in range(100):
        r.step(1.0, 0.5, np.pi / 100)
    assert (r.x, r.y, r.yaw) == pytest.approx((2.0, 2.0, np.pi / 2), abs=1e-9)


@pytest.mark.parametrize(
    ("yaw_rate_ratio", "clock"), [(1.0, "t"), (0.35, "t"), (0.35, "control_dt")]
)
def test_follows_curved_path_at_1mps(yaw_rate_ratio: float, clock: str) -> None:
    path = s_curve()
    dt = 0.05
    tracker = PathTracker(path, target_speed=1.0, control_dt=dt if clock == "control_dt" else None)
    robot = Unicycle(0.0, 0.0, 0.0, yaw_rate_ratio=yaw_rate_ratio)
    vs, oms = [], []
    for _ in range(1200):
        t = robot.t if clock == "t" else None
        v, om = tracker.command(robot.x, robot.y, robot.yaw, robot.v, t=t)
        vs.append(v)
        oms.append(om)
        if v == 0.0 and om == 0.0:
            break
        robot.step(v, om, dt)
    traj = robot.trajectory()
    q = CurvilinearFrame(path).to_pq(traj[:, :2])[:, 1]
    assert np.max(np.abs(q)) <= 0.15
    assert tracker.at_goal(robot.x, robot.y, tol=0.2)
    assert max(vs) <= 1.5 and max(abs(o) for o in oms) <= 0.85
    # 33.85 m of path at ~1 m/s (braking at the end adds a few seconds)
    assert 33.0 <= robot.t <= 40.0
    assert np.median(vs) == pytest.approx(1.0, abs=0.02)
    assert tracker.yaw_rate_ratio == pytest.approx(yaw_rate_ratio, abs=0.02)  # slip estimate


def test_stops_at_path_end_and_follows_new_path() -> None:
    tracker = PathTracker(np.array([[0.0, 0.0], [5.0, 0.0]]))
    robot = Unicycle()
    drive(tracker, robot, dt=0.05, t_max=30.0)
    assert robot.x == pytest.approx(5.0, abs=0.1) and abs(robot.y) < 0.01
    assert tracker.command(robot.x, robot.y, robot.yaw, 0.0) == (0.0, 0.0)
    assert tracker.progress_s == pytest.approx(robot.x, abs=1e-6)
    # a new plan: 3 m to the left of the current position, parallel
    tracker.set_path(np.array([[robot.x, 3.0], [robot.x + 20.0, 3.0]]))
    drive(tracker, robot, dt=0.05, t_max=60.0)
    assert robot.y == pytest.approx(3.0, abs=0.05) and robot.x == pytest.approx(25.0, abs=0.3)


def test_bad_input() -> None:
    with pytest.raises(PlannerInputError):
        PathTracker(np.array([[0.0, 0.0]]))
    with pytest.raises(PlannerInputError, match="max_speed"):
        PathTracker(np.array([[0.0, 0.0], [1.0, 0.0]]), max_speed=-1.0)
    tracker = PathTracker(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(PlannerInputError, match="finite"):
        tracker.command(np.nan, 0.0, 0.0, 0.0)


def test_brakes_in_time_for_a_curve_not_long_before_it() -> None:
    # 10 m straight then a quarter circle of radius 0.5 m (curvature 2 1/m): there the speed
    # may be at most v_k = min(0.7 * 0.85 / 2, sqrt(0.5 / 2)) = 0.2975 m/s
    s = np.linspace(0.0, 10.0, 201)
    th = np.linspace(0.0, np.pi / 2, 40)[1:]
    path = np.vstack([np.c_[s, 0 * s], np.c_[10 + 0.5 * np.sin(th), 0.5 - 0.5 * np.cos(th)],
                      np.c_[np.full(20, 10.5), 0.5 + np.linspace(0.1, 5.0, 20)]])
    tracker = PathTracker(path, target_speed=1.0, max_accel=0.5, preview_m=3.0)
    v_k = min(0.7 * 0.85 / 2.0, np.sqrt(0.5 / 2.0))
    far, _ = tracker.command(5.0, 0.0, 0.0, 1.0)  # 5 m before the curve: cruise
    assert far == pytest.approx(1.0)
    tracker.set_path(path)
    # 2 m before it: sqrt(v_k^2 + 2 a d) > 1.4 with d >= 1.5 m (the curvature estimate looks
    # 0.5 m either side): still cruising (a cap on the largest curvature ahead would crawl)
    assert tracker.command(8.0, 0.0, 0.0, 1.0)[0] == pytest.approx(1.0)
    # 0.4 m before it: braking (0.5 m/s^2 from 1 m/s to the curve's speed takes ~0.9 m), but
    # not yet down to the curve's own speed
    near, _ = tracker.command(9.6, 0.0, 0.0, 1.0)
    assert v_k < near < 1.0


def test_slows_where_the_path_passes_close_to_an_obstacle() -> None:
    # clearance profile: 3 m everywhere except 1.23 m (the planner's inflation) from 6 m to 8 m.
    # There the speed is near_speed = 0.5 m/s; at 1.63 m it would be 0.5 + 0.5 x 0.4 / 0.8 =
    # 0.75 m/s; the robot brakes to it in time: 2 m before, sqrt(0.5^2 + 2 x 0.5 x 2) = 1.5 > 1
    s = np.linspace(0.0, 20.0, 81)
    path = np.c_[s, 0 * s]
    tracker = PathTracker(path, target_speed=1.0, max_accel=0.5, preview_m=3.0, near_speed=0.5,
                          slow_clearance_m=1.23, near_gap_m=0.8)
    np.testing.assert_allclose(tracker.clearance_speed(np.array([1.0, 1.23, 1.63, 2.03, 3.0])),
                               [0.5, 0.5, 0.75, 1.0, 1.0])
    clear = np.where((s >= 6.0) & (s <= 8.0), 1.23, 3.0)
    tracker.set_clearance(clear)
    assert tracker.command(3.0, 0.0, 0.0, 1.0)[0] == pytest.approx(1.0)  # 3 m before: cruise
    tracker.set_path(path)
    tracker.set_clearance(clear)
    assert tracker.command(7.0, 0.0, 0.0, 0.5)[0] == pytest.approx(0.5)  # beside it
    # 0.5 m before it: sqrt(0.25 + 2 x 0.5 x 0.5) = 0.866 m/s
    tracker.set_path(path)
    tracker.set_clearance(clear)
    assert tracker.command(5.5, 0.0, 0.0, 1.0)[0] == pytest.approx(np.sqrt(0.75), abs=1e-6)
    # a new path drops the profile; a profile of the wrong length is refused
    tracker.set_path(path)
    assert tracker.command(7.0, 0.0, 0.0, 1.0)[0] == pytest.approx(1.0)
    with pytest.raises(PlannerInputError):
        tracker.set_clearance(np.ones(5))
