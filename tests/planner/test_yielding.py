from __future__ import annotations

import numpy as np
import pytest

from lasersam.tracking import Tracker, instances_from_points
from planner.errors import PlannerInputError
from planner.yielding import MovingObstacles, Track, crossing, standing_hazard, yield_speed


def blob(cx: float, cy: float, half: float = 0.2, step: float = 0.05) -> np.ndarray:
    """Points filling a square of side ``2 half`` centred on (cx, cy) [m]."""
    g = np.arange(-half, half + 1e-9, step)
    xs, ys = np.meshgrid(cx + g, cy + g)
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def track(xy: tuple[float, float], v: tuple[float, float], t: float = 0.0,
          radius: float = 0.0) -> Track:
    k = Track(times=[t], centroids=[np.array(xy, float)], cells=[np.zeros((0, 2), np.int64)])
    k.velocity, k.radius_m, k.moving = np.array(v, float), radius, True
    return k


class Perceived:
    """MovingObstacles fed through perception's real tracker, as the loop does."""

    def __init__(self, mo: MovingObstacles) -> None:
        self.mo, self.tracker = mo, Tracker()

    def update(self, pts: np.ndarray, t: float) -> None:
        self.mo.update(pts, t, self.tracker.update(instances_from_points(pts), t))


def test_walking_blob_is_tracked_with_its_velocity() -> None:
    mo = MovingObstacles()
    feed = Perceived(mo)
    for i in range(5):  # 1 m/s along +y, frames at 3 Hz: exact linear centroids
        t = i / 3.0
        feed.update(blob(4.0, -2.0 + t), t)
    (k,) = mo.tracks
    # perception's Kalman filter's velocity, its id
    (p,) = feed.tracker.tracks
    np.testing.assert_allclose(k.velocity, p.velocity, atol=1e-12)
    assert k.id == p.id and abs(k.velocity[0]) < 1e-9 and 0.8 < k.velocity[1] < 1.2
    assert k.moving and mo.moving() == [k]
    # predicted 0.5 s after the last frame from the newest centroid (y = -2 + 4/3)
    np.testing.assert_allclose(k.predict(4 / 3 + 0.5),
                               [4.0, -2.0 + 4 / 3 + 0.5 * k.velocity[1]], atol=1e-9)
    # the cells it covered are its trail; a point far from them is not
    mask = mo.trail_mask(np.array([[4.0, -1.0], [4.0, -0.6], [8.0, 0.0]]))
    assert mask.tolist() == [True, True, False]


def test_static_object_coming_into_view_is_not_moving() -> None:
    # the visible part grows towards +x at 0.6 m/s of centroid drift: its old cells stay
    # occupied, so it is not moving
    mo = MovingObstacles()
    feed = Perceived(mo)
    for i in range(5):
        t = i / 3.0
        pts = np.vstack([blob(0.2 * j, 0.0) for j in range(i + 1)])
        feed.update(pts, t)
    (k,) = mo.tracks
    assert k.speed >= 0.3  # the centroid did drift
    assert not k.moving and mo.moving() == []
    assert not mo.trail_mask(blob(0.0, 0.0)).any()


def test_a_cone_a_pedestrian_walks_past_is_never_trail() -> None:
    # a cone at (4, 0), seen at 3 Hz for 2 s (static: occupied >= 1 s); then a pedestrian
    # walks along +y at 1.2 m/s and brushes past it at x = 4.35 (one cluster with the cone
    # while it passes). The pedestrian's old cells are trail; the cone's, and those next to
    # them, are not; the cone stays static while the LiDAR no longer sees it (blind spot)
    mo = MovingObstacles()
    feed = Perceived(mo)
    cone = blob(4.0, 0.0, half=0.15)
    t = 0.0
    for _ in range(7):
        feed.update(cone, t)
        t += 1 / 3
    for i in range(9):
        feed.update(np.vstack([cone, blob(4.35, -2.0 + 1.2 * (i / 3))]), t)
        t += 1 / 3
    assert mo.moving(), "the pedestrian is tracked as moving"
    assert mo.trail_mask(np.array([[4.35, -1.6], [4.35, -1.2]])).all()
    assert not mo.trail_mask(cone).any()
    for _ in range(12):  # 4 s unseen (next to the vehicle), the pedestrian still passing
        feed.update(blob(4.35, -2.0 + 1.2 * (i / 3)), t)
        t += 1 / 3
        i += 1
    assert not mo.trail_mask(cone).any()
    # a cell seen only while a pedestrian covers it is not static
    assert not mo.static_mask(np.array([[4.35, -1.6]])).any()


def test_small_and_huge_clusters_are_not_tracked() -> None:
    mo = MovingObstacles(min_points=10, max_extent_m=2.5)
    small, huge = np.array([[0.0, 0.0], [0.05, 0.0]]), blob(0.0, 0.0, half=2.0, step=0.2)
    tracker = Tracker()  # a tracker that took them (another detector's instances)
    mo.update(small, 0.0, tracker.update([small], 0.0))  # 2 points
    mo.update(huge, 0.1, tracker.update([huge], 0.1))  # 4 m x 4 m
    assert mo.tracks == []


def test_track_expires_and_time_must_not_go_back() -> None:
    mo = MovingObstacles(max_age_s=1.0)
    feed = Perceived(mo)
    feed.update(blob(0.0, 0.0), 0.0)
    feed.update(blob(0.0, 0.0), 0.1)
    assert len(mo.tracks) == 1
    feed.update(np.zeros((0, 2)), 1.5)  # perception keeps it (ttl 2 s); not seen for 1.4 s
    assert mo.tracks == [] and len(feed.tracker.tracks) == 1
    with pytest.raises(PlannerInputError, match="backwards"):
        mo.update(blob(0.0, 0.0), 1.0)
    with pytest.raises(PlannerInputError, match="max_overlap"):
        MovingObstacles(max_overlap=2.0)


def test_a_walker_who_stops_is_standing_with_a_keep_out_ahead() -> None:
    mo = MovingObstacles()
    feed = Perceived(mo)
    for i in range(7):  # walks 2 m along +y at 1 m/s
        feed.update(blob(4.0, -2.0 + i / 3), i / 3)
    assert mo.moving() and mo.standing() == []
    for i in range(1, 10):  # stands for 3 s
        feed.update(blob(4.0, 0.0), 2.0 + i / 3)
    (k,) = mo.standing()
    assert not k.moving and k.moved and k.heading[1] > 0.9
    # a standing track that never moved is not standing
    feed.update(np.vstack([blob(4.0, 0.0), blob(-3.0, 0.0)]), 5.5)
    feed.update(np.vstack([blob(4.0, 0.0), blob(-3.0, 0.0)]), 5.8)
    assert mo.standing() == [k]


def test_standing_hazard_hand_computed() -> None:
    # centre (0, 0), radius 0.2 + clearance 0.3 = 0.5, step 0.5: the disc keeps (0, 0) and
    # (+-0.5, 0), (0, +-0.5) (the corners lie 0.71 away); heading +y, reach 1: the strip
    # x in {-0.5, 0, 0.5} x y in {0, 0.5, 1}
    k = track((0.0, 0.0), (0.0, 0.0), radius=0.2)
    k.heading = np.array([0.0, 2.0])  # normalised
    got = {tuple(np.round(p, 9) + 0.0) for p in standing_hazard(k, 0.3, 1.0, step_m=0.5)}
    disc = {(0.0, 0.0), (0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5)}
    strip = {(x, y) for x in (-0.5, 0.0, 0.5) for y in (0.0, 0.5, 1.0)}
    assert got == disc | strip
    k.heading = np.zeros(2)  # no heading: the disc only
    assert len(standing_hazard(k, 0.3, 1.0, step_m=0.5)) == 5


def test_crossing_is_the_angle_to_the_path() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert crossing(track((5.0, -3.0), (0.0, 1.0)), path, 30.0)  # 90 deg
    assert crossing(track((5.0, -3.0), (1.0, 1.0)), path, 30.0)  # 45 deg
    assert not crossing(track((5.0, 2.0), (-1.0, 0.2)), path, 30.0)  # 11 deg: along
    assert not crossing(track((5.0, 2.0), (0.0, 0.0)), path, 30.0)  # standing


def test_yield_speed_hand_computed() -> None:
    path = np.stack([np.linspace(0, 20, 201), np.zeros(201)], axis=1)
    # a pedestrian at (3, -3) walking +y at 1 m/s; reach = robot 1 m (+0 clearance, radius 0)
    ped = [track((3.0, -3.0), (0.0, 1.0))]
    kw = dict(robot_radius_m=1.0, clearance_m=0.0, decel_mps2=1e6, horizon_s=6.0, dt_s=0.01)
    # at 1 m/s robot and pedestrian meet at (3, 0) at t = 3 s: conflict. At 0.5 m/s the
    # squared distance (3 - 0.5 t)^2 + (t - 3)^2 is smallest at t = 3.6: 1.8 -> 1.34 m > 1 m
    assert yield_speed(path, 1.0, 1.0, ped, 0.0, levels=3, **kw) == pytest.approx(0.5)
    # only 1 or 0 to choose from: 0 (3 m from the walk at the least)
    assert yield_speed(path, 1.0, 1.0, ped, 0.0, levels=2, **kw) == 0.0
    # the same walk last seen 1 s ago, predicted on: at (3, -2) now; a 1 m/s robot:
    # distance^2 = (3 - t)^2 + (t - 2)^2, smallest at t = 2.5: 0.5 -> 0.71 m < 1 m: conflict
    assert yield_speed(path, 1.0, 1.0, [track((3.0, -3.0), (0.0, 1.0), t=-1.0)], 0.0,
                       levels=2, **kw) == 0.0
    # walking the other way (away from the path): nothing to yield to
    away = [track((3.0, -3.0), (0.0, -1.0))]
    assert yield_speed(path, 1.0, 1.0, away, 0.0, levels=3, **kw) == 1.0
    # reversing or standing commands are returned as they are
    assert yield_speed(path, -0.5, 0.0, ped, 0.0, **kw) == -0.5
    assert yield_speed(path, 1.0, 1.0, [], 0.0, **kw) == 1.0


def test_a_standing_walker_out_of_view_stays_while_perception_keeps_it() -> None:
    mo = MovingObstacles(max_age_s=1.0)
    feed = Perceived(mo)
    for i in range(7):  # walks 2 m along +y at 1 m/s, then stands 2 s
        feed.update(blob(4.0, -2.0 + i / 3), i / 3)
    for i in range(1, 7):
        feed.update(blob(4.0, 0.0), 2.0 + i / 3)
    (k,) = mo.standing()
    # 3 s unseen (beside the vehicle, out of the camera's view): still standing where it stood
    feed.update(np.zeros((0, 2)), 7.0)
    assert mo.standing() == [k] and np.allclose(k.centroids[-1], [4.0, 0.0], atol=0.05)
    # perception's moved_ttl_s (8 s) after its last hit at 4 s: gone
    feed.update(np.zeros((0, 2)), 12.1)
    assert feed.tracker.tracks == [] and mo.tracks == []
