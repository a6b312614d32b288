"""Planner + tracker + obstacle-free unicycle, closed loop (the simulator's loop, kinematic)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.config import PlannerConfig
from planner.factory import make_obstacle_memory, make_planner, make_tracker
from planner.unicycle import Unicycle
from tests.planner.conftest import disc


def run_loop(obstacles: np.ndarray, t_max: float = 50.0) -> tuple[np.ndarray, list[str]]:
    teach = np.c_[np.linspace(0.0, 40.0, 161), np.zeros(161)]
    cfg = PlannerConfig()
    planner = make_planner(cfg, teach)
    tracker = make_tracker(cfg, teach)
    robot = Unicycle(0.0, 0.0, 0.0, yaw_rate_ratio=0.5)
    statuses: list[str] = []
    dt, replan_every = 0.05, 10  # tracker 20 Hz, planner 2 Hz
    for k in range(int(t_max / dt)):
        if k % replan_every == 0:
            res = planner.plan(robot.pose, obstacles, t=robot.t)
            statuses.append(res.status)
            tracker.set_path(res.path_xy)
        v, om = tracker.command(robot.x, robot.y, robot.yaw, robot.v, t=robot.t)
        if res.status != "blocked" and tracker.at_goal(robot.x, robot.y, 0.3) and v == 0.0:
            break
        robot.step(v, om, dt)
    return robot.trajectory(), statuses


def test_drives_around_a_cone_and_back() -> None:
    cone = disc((15.0, 0.2), radius=0.2)
    traj, statuses = run_loop(cone)
    clearance = cKDTree(cone).query(traj[:, :2])[0]
    assert clearance.min() >= 1.03  # the footprint's circumscribed disc never touches it
    assert "avoid" in statuses and statuses[-1] == "free"
    assert np.max(np.abs(traj[:, 1])) <= 2.5
    assert traj[-1, 0] == pytest.approx(40.0, abs=0.3) and abs(traj[-1, 1]) < 0.1


def test_stops_before_a_wall() -> None:
    wall = np.vstack([disc((15.0, q)) for q in (-2.0, 0.0, 2.0)])
    traj, statuses = run_loop(wall, t_max=30.0)
    assert set(statuses) == {"blocked"} or statuses[-1] == "blocked"
    assert traj[-1, 0] <= 15.0 - 0.2 - 1.03
    assert traj[-1, 0] >= 12.0  # it did drive up to the stop point


def test_config_and_memory_factory() -> None:
    with pytest.raises(ValueError, match="extra"):
        PlannerConfig(bogus=1)  # type: ignore[call-arg]
    with pytest.raises(ValueError):
        PlannerConfig(algorithm="prm")  # type: ignore[arg-type]
    mem = make_obstacle_memory(PlannerConfig(memory_frames=2))
    assert mem.n_frames == 2


def test_curved_route_with_memory_noise_and_slip() -> None:
    """Arc of radius 20 m, two cones seen through the obstacle memory, yaw slip 0.4."""
    from planner.bench import teach_path
    from planner.curvilinear import CurvilinearFrame

    teach = teach_path("arc")
    frame = CurvilinearFrame(teach)
    c1, c2 = frame.to_xy(np.array([[12.0, 0.3], [22.0, -1.0]]))
    cones = np.vstack([disc(tuple(c1)), disc(tuple(c2))])
    cfg = PlannerConfig()
    planner = make_planner(cfg, teach)
    tracker = make_tracker(cfg, teach, control_dt=0.05)
    memory = make_obstacle_memory(cfg)
    robot = Unicycle(*teach[0], 0.0, yaw_rate_ratio=0.4)
    rng = np.random.default_rng(0)
    statuses = []
    for k in range(1200):
        if k % 2 == 0:  # LiDAR at 10 Hz sees the cones within 15 m, 2 cm noise
            seen = cones[np.linalg.norm(cones - [robot.x, robot.y], axis=1) < 15.0]
            memory.add(seen + rng.normal(0.0, 0.02, seen.shape), robot.t, (robot.x, robot.y))
        if k % 10 == 0:
            obstacles = memory.points(robot.t, (robot.x, robot.y))
            res = planner.plan(robot.pose, obstacles, robot.t)
            statuses.append(res.status)
            tracker.set_path(res.path_xy)
        v, om = tracker.command(robot.x, robot.y, robot.yaw, robot.v)
        if res.status != "blocked" and v == 0.0 and tracker.at_goal(robot.x, robot.y, 0.3):
            break
        robot.step(v, om, 0.05)
    traj = robot.trajectory()
    assert cKDTree(cones).query(traj[:, :2])[0].min() >= 1.03
    assert np.abs(frame.to_pq(traj[:, :2])[:, 1]).max() <= 2.5
    assert np.linalg.norm(traj[-1, :2] - teach[-1]) <= 0.5
    assert "avoid" in statuses and "blocked" not in statuses
