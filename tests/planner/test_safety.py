from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import PlannerInputError
from planner.obstacles import ObstacleMemory
from planner.safety import SafetyMonitor, safe_speed, stopping_distance
from planner.tracker import PathTracker
from planner.unicycle import Unicycle

HALF_LENGTH = 0.76  # Warthog 1.52 m / 2


def box(x0: float, x1: float, y0: float, y1: float, step: float = 0.05) -> np.ndarray:
    """Obstacle points filling an axis-aligned box [m]."""
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def footprint_clearance(pose: tuple[float, float, float], pts: np.ndarray) -> float:
    """Distance [m] from the 1.52 x 1.38 m rectangle at ``pose`` to the nearest point."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    d = pts - (x, y)
    lx = np.abs(c * d[:, 0] + s * d[:, 1]) - HALF_LENGTH
    ly = np.abs(-s * d[:, 0] + c * d[:, 1]) - 0.69
    inside = (lx < 0) & (ly < 0)
    if np.any(inside):
        return -1.0
    return float(np.min(np.hypot(np.maximum(lx, 0), np.maximum(ly, 0))))


def test_stopping_distance_hand_computed() -> None:
    # 1 m/s, 1 m/s^2, 0.15 s: 0.15 + 0.5 = 0.65 m; 1.5 m/s: 0.225 + 1.125 = 1.35 m
    assert stopping_distance(1.0, 1.0, 0.15) == pytest.approx(0.65)
    assert stopping_distance(1.5, 1.0, 0.15) == pytest.approx(1.35)
    assert stopping_distance(-1.0, 2.0, 0.0) == pytest.approx(0.25)
    # safe_speed inverts it
    assert safe_speed(0.65, 1.0, 0.15) == pytest.approx(1.0)
    assert safe_speed(0.5, 1.0, 0.15) == pytest.approx(math.sqrt(0.0225 + 1.0) - 0.15)
    assert safe_speed(0.0, 1.0, 0.15) == 0.0


def test_decisions_ahead_of_a_box() -> None:
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    pts = box(6.0, 6.5, -0.5, 0.5)
    # the margin boundary is at x = 5.9; the front bumper at x + 0.76
    far = mon.check((0.0, 0.0, 0.0), 1.0, 0.0, 1.0, pts)
    assert far.action == "ok" and (far.v, far.omega) == (1.0, 0.0) and not far.replan
    assert far.stop_distance_m == pytest.approx(0.65)
    # 0.52 m to the margin: the last clear sample (5 cm spacing) is at 0.50 m -> slow down
    slow = mon.check((5.9 - 0.52 - HALF_LENGTH, 0.0, 0.0), 1.0, 0.0, 1.0, pts)
    assert slow.action == "slow" and slow.replan
    assert slow.hit_distance_m == pytest.approx(0.5)
    assert slow.v == pytest.approx(math.sqrt(0.0225 + 1.0) - 0.15)
    turning = mon.check((5.9 - 0.52 - HALF_LENGTH, 0.0, 0.0), 1.0, 0.1, 1.0, pts)
    assert turning.action == "slow" and turning.omega == pytest.approx(0.1 * turning.v)  # same arc
    # 2 cm to the margin: stop
    stop = mon.check((5.9 - 0.02 - HALF_LENGTH, 0.0, 0.0), 1.0, 0.0, 1.0, pts)
    assert stop.action == "stop" and (stop.v, stop.omega) == (0.0, 0.0)
    # reversing away from it is allowed
    back = mon.check((5.9 - 0.02 - HALF_LENGTH, 0.0, 0.0), -0.5, 0.0, 0.0, pts)
    assert back.action == "ok"


def test_turn_in_place_while_coasting_brakes() -> None:
    # the tracker asks to turn in place (v = 0) while the vehicle still moves at 0.5 m/s with
    # the box 0.1 m beyond the margin: d_stop(0.5) = 0.075 + 0.125 = 0.2 m > 0.1 m: brake
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    pts = box(6.0, 6.5, -0.5, 0.5)
    pose = (5.9 - 0.1 - HALF_LENGTH, 0.0, 0.0)
    dec = mon.check(pose, 0.0, 1.5, 0.5, pts, yaw_rate_ratio=0.1)
    assert dec.action == "stop" and (dec.v, dec.omega) == (0.0, 0.0)
    assert dec.stop_distance_m == pytest.approx(0.2)
    # standing still, the turn on the spot is swept too: 1.5 rad/s x 0.15 s + 0.05 = 0.275 rad
    # swings the front-right corner (0.76, -0.69) forward to x = 0.76 cos + 0.69 sin = 0.919 m,
    # 0.04 m from the box (< 0.1 m margin): stopped, even at rest
    turn = mon.check(pose, 0.0, 1.5, 0.0, pts)
    assert turn.action == "stop" and (turn.v, turn.omega) == (0.0, 0.0)
    # 0.3 m from the bumper the swing leaves 0.3 - 0.16 = 0.14 m > 0.1 m: allowed
    assert mon.check((6.0 - 0.3 - HALF_LENGTH, 0.0, 0.0), 0.0, 1.5, 0.0, pts).action == "ok"


def test_standing_robot_may_turn_away_but_not_towards() -> None:
    # a post 2 cm ahead of the bumper, 0.6 m left of the centre line: driving on is stopped;
    # turning left on the spot moves the bumper away from it (allowed), turning right towards it
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    post = np.array([[HALF_LENGTH + 0.02, 0.6]])
    left = mon.check((0.0, 0.0, 0.0), 0.3, 0.5, 0.0, post)
    assert left.action == "stop" and (left.v, left.omega) == (0.0, 0.5)
    right = mon.check((0.0, 0.0, 0.0), 0.3, -0.5, 0.0, post)
    assert right.action == "stop" and (right.v, right.omega) == (0.0, 0.0)


def test_arc_and_side_points() -> None:
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    # a post 1.0 m ahead of the bumper, 1.2 m to the left of the centre line: a straight
    # command passes it (0.51 m beside the 0.69 m half width), a sharp left turn hits it
    post = np.array([[HALF_LENGTH + 1.0, 1.2]])
    mon_far = SafetyMonitor(margin_m=0.1, decel_mps2=0.25, latency_s=0.15)  # d_stop = 2.15 m
    assert mon_far.check((0.0, 0.0, 0.0), 1.0, 0.0, 1.0, post).action == "ok"
    assert mon_far.check((0.0, 0.0, 0.0), 1.0, 0.8, 1.0, post).action != "ok"
    # the same turn under yaw slip (ratio 0.1: realised curvature 0.08 1/m) misses it
    assert mon_far.check((0.0, 0.0, 0.0), 1.0, 0.8, 1.0, post, yaw_rate_ratio=0.1).action == "ok"
    # driving parallel to a wall already inside the margin (5 cm beside) is allowed
    wall = box(-2.0, 4.0, 0.74, 0.76)
    assert mon.check((0.0, 0.0, 0.0), 1.0, 0.0, 1.0, wall).action == "ok"
    with pytest.raises(PlannerInputError, match="decel_mps2"):
        SafetyMonitor(decel_mps2=-1.0)


def test_stops_before_a_box_the_planner_never_saw() -> None:
    """A stale straight plan drives at a box; the monitor stops the robot short of it.

    The unicycle reacts 0.1 s after each command and brakes at 1 m/s^2 at most; the monitor
    assumes the same deceleration and 0.1 s + one 0.05 s control period of latency.
    """
    dt = 0.05
    pts = box(6.0, 6.5, -0.5, 0.5)
    memory = ObstacleMemory(n_frames=3, min_support=2)
    memory.add(pts, 0.0, (0.0, 0.0))
    memory.add(pts, 0.1, (0.0, 0.0))
    known = memory.points(0.1, (0.0, 0.0))
    assert known.shape[0] >= 50  # 10 cm voxels of the box, known long before the stop
    path = np.array([[0.0, 0.0], [20.0, 0.0]])

    def run(monitor: SafetyMonitor | None) -> tuple[Unicycle, int]:
        tracker = PathTracker(path, target_speed=1.0, max_accel=0.5)
        robot = Unicycle(0.0, 0.0, 0.0, v=1.0, delay_s=0.1, max_accel=1.0)
        stops = 0
        for _ in range(400):
            v, om = tracker.command(robot.x, robot.y, robot.yaw, robot.v, t=robot.t)
            if monitor is not None:
                dec = monitor.check(robot.pose, v, om, robot.v, known)
                stops += dec.action == "stop"
                v, om = dec.v, dec.omega
            robot.step(v, om, dt)
            if footprint_clearance(robot.pose, pts) < 0:
                break
        return robot, stops

    blind, _ = run(None)
    assert footprint_clearance(blind.pose, pts) < 0  # without the monitor: contact
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    robot, stops = run(mon)
    assert stops > 0 and robot.v == pytest.approx(0.0, abs=1e-9)
    clearance = footprint_clearance(robot.pose, pts)
    assert clearance > 0.0
    # it got close: within the margin plus the stopping distance at the trigger speed
    assert clearance <= 0.1 + mon.stopping_distance(1.0)


def test_a_stop_is_held_until_the_way_is_clear_at_release_speed() -> None:
    pose = (0.0, 0.0, 0.0)
    front = HALF_LENGTH + 0.1  # the margin boundary ahead of the centre (margin 0.1 m)

    def ped(gap: float) -> np.ndarray:  # a pedestrian ``gap`` m beyond the margin boundary
        return box(front + gap, front + gap + 0.4, -0.2, 0.2)

    for release, creeps in ((0.0, True), (1.0, False)):
        mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15,
                            release_speed_mps=release)
        assert mon.check(pose, 1.0, 0.0, 1.0, ped(0.02)).action == "stop" and mon.holding
        # standing, the tracker asks for 0.2 m/s; 0.3 m ahead is clear for 0.2 m/s
        # (0.03 + 0.02 = 0.05 m) but not for 1 m/s (0.65 m)
        creep = mon.check(pose, 0.2, 0.0, 0.0, ped(0.3))
        assert (creep.action == "ok") is creeps and (creep.v > 0) is creeps
    # held: the pedestrian walks on; once 0.7 m are clear (> 0.65 m) the command passes
    assert mon.check(pose, 0.2, 0.0, 0.0, ped(0.6)).action == "stop" and mon.holding
    go = mon.check(pose, 0.2, 0.0, 0.0, ped(0.75))
    assert go.action == "ok" and go.v == pytest.approx(0.2) and not mon.holding
    # reversing away is let through while holding
    mon.check(pose, 1.0, 0.0, 1.0, ped(0.02))
    assert mon.check(pose, -0.5, 0.0, 0.0, ped(0.02)).action == "ok"


def test_a_turn_in_place_does_not_release_the_hold() -> None:
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15, release_speed_mps=1.0)
    pts = box(HALF_LENGTH + 0.12, HALF_LENGTH + 0.5, -0.2, 0.2)
    assert mon.check((0.0, 0.0, 0.0), 1.0, 0.0, 1.0, pts).action == "stop"
    # 0.2 m from the box a 0.5 x 0.15 + 0.05 = 0.125 rad turn on the spot brings the bumper
    # 0.2 sin(0.125) = 0.025 m nearer its corner (0.167 m > 0.1 m): allowed, the hold stays
    back = (-0.08, 0.0, 0.0)
    turn = mon.check(back, 0.0, 0.5, 0.0, pts)  # standing: may turn on the spot
    assert turn.action == "ok" and mon.holding
    assert mon.check(back, 0.3, 0.0, 0.0, pts).action == "stop"


def test_turn_on_the_spot_into_a_known_cone_is_stopped() -> None:
    # a cone point beside the left side near the front: robot frame (0.5, 0.84), 0.15 m from the
    # side (margin 0.1). Turning left on the spot at 1 rad/s sweeps 1 x 0.15 + 0.05 = 0.2 rad
    # (the commanded rate: a skid steer realises no more): in the robot frame the point moves to
    # (0.5 cos 0.2 + 0.84 sin 0.2, -0.5 sin 0.2 + 0.84 cos 0.2) = (0.66, 0.72), 0.03 m from the
    # side: stopped. Turning right moves it to (0.32, 0.92), 0.23 m off: allowed
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    pts = np.array([[0.5, 0.84]])
    left = mon.check((0.0, 0.0, 0.0), 0.0, 1.0, 0.0, pts, yaw_rate_ratio=0.45)
    assert left.action == "stop" and (left.v, left.omega) == (0.0, 0.0)
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    assert mon.check((0.0, 0.0, 0.0), 0.0, -1.0, 0.0, pts, yaw_rate_ratio=0.45).action == "ok"


def test_creeping_turn_inside_the_margin_is_swept_straight_too() -> None:
    # the contact: the robot stands 0.16 m from a cone point beside its front-left
    # corner, robot frame (0.76 + 0.05, 0.69 + 0.15), inside the 0.25 m margin, and is commanded
    # 0.29 m/s with a hard right turn (-0.92 rad/s, ratio 0.45: curvature -1.43 1/m). On that
    # arc the corner swings away; but a skid steer starting from rest goes nearly straight at
    # first, and straight on the corner closes in on the point (0.05 m on: 0.15 m). The straight
    # line is swept beside the estimated arc, so the command is stopped (it used to pass)
    mon = SafetyMonitor(margin_m=0.25, decel_mps2=1.0, latency_s=0.15)
    pts = np.array([[0.81, 0.84]])
    assert footprint_clearance((0.05, 0.0, 0.0), pts) < footprint_clearance((0.0, 0.0, 0.0), pts)
    dec = mon.check((0.0, 0.0, 0.0), 0.29, -0.92, 0.0, pts, yaw_rate_ratio=0.45)
    assert dec.action == "stop" and dec.v == 0.0


def test_never_touches_a_known_point_while_creeping_and_turning() -> None:
    # a unicycle whose realised yaw rate is 0.3 of the command (the monitor assumes 0.45) takes
    # random slow commands (creeping, turning on the spot) among known cone points for 40 s:
    # with every command through the monitor the footprint never touches a point
    rng = np.random.default_rng(3)
    pts = np.vstack([box(1.3, 1.5, 0.6, 0.8), box(-0.2, 0.0, 1.15, 1.35),
                     box(0.6, 0.8, -1.3, -1.1)])
    mon = SafetyMonitor(margin_m=0.1, decel_mps2=1.0, latency_s=0.15)
    robot = Unicycle(0.0, 0.0, 0.0, yaw_rate_ratio=0.3, delay_s=0.05, max_accel=2.0)
    dt = 0.05
    for _ in range(800):
        v = float(rng.choice([0.0, 0.02, 0.1, 0.3, 0.5]))
        w = float(rng.uniform(-1.9, 1.9))
        dec = mon.check((robot.x, robot.y, robot.yaw), v, w, robot.v, pts, 0.45)
        robot.step(dec.v, dec.omega, dt)
        assert footprint_clearance((robot.x, robot.y, robot.yaw), pts) > 0.0


def test_a_point_already_inside_the_footprint_is_not_driven_deeper() -> None:
    # a point 0.05 m inside the front bumper (a cone seen late): clearance -0.05 m. Driving on
    # would take it deeper (-0.1 m after 0.05 m): stopped; backing off is allowed
    mon = SafetyMonitor(margin_m=0.25, decel_mps2=1.0, latency_s=0.15)
    pts = np.array([[HALF_LENGTH - 0.05, 0.0]])
    assert mon.check((0.0, 0.0, 0.0), 0.3, 0.0, 0.0, pts).action == "stop"
    mon = SafetyMonitor(margin_m=0.25, decel_mps2=1.0, latency_s=0.15)
    assert mon.check((0.0, 0.0, 0.0), -0.2, 0.0, 0.0, pts).action == "ok"
