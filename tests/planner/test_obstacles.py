from __future__ import annotations

import numpy as np
import pytest

from planner.errors import PlannerInputError
from planner.obstacles import ObstacleMemory
from tests.planner.conftest import disc

CONE = disc((10.0, 0.0), radius=0.2, n=8)  # 8 points, all within 0.4 m of each other


def test_one_frame_does_not_survive_two_do() -> None:
    mem = ObstacleMemory()
    mem.add(CONE, 0.0, (0.0, 0.0))
    assert mem.points(0.0, (0.0, 0.0)).shape == (0, 2)
    mem.add(CONE + 0.01, 0.1, (0.0, 0.0))
    pts = mem.points(0.1, (0.0, 0.0))
    assert pts.shape[0] >= 4
    assert np.all(np.linalg.norm(pts - [10.0, 0.0], axis=1) <= 0.22)


def test_stray_points_of_one_frame_are_filtered() -> None:
    mem = ObstacleMemory()
    stray = disc((20.0, 5.0), radius=0.2, n=8)
    mem.add(CONE, 0.0, (0.0, 0.0))
    mem.add(np.vstack([CONE, stray]), 0.1, (0.0, 0.0))
    pts = mem.points(0.1, (0.0, 0.0))
    assert pts.shape[0] > 0 and np.all(pts[:, 0] < 11.0)
    # 5 supporting points are not enough: "more than 5"
    mem2 = ObstacleMemory()
    mem2.add(CONE[:5], 0.0, (0.0, 0.0))
    mem2.add(CONE[:5], 0.1, (0.0, 0.0))
    assert mem2.points(0.1, (0.0, 0.0)).shape == (0, 2)


def test_expiry_and_blind_spot() -> None:
    mem = ObstacleMemory(n_frames=6, max_age_s=3.0, blind_radius_m=3.0, blind_max_age_s=10.0)
    for k in range(3):
        mem.add(CONE, 0.1 * k, (5.0, 0.0))
    assert mem.points(0.2, (5.0, 0.0)).shape[0] > 0
    # the vehicle drives next to the cone, the LiDAR no longer sees it: empty frames
    for k in range(6):
        mem.add(np.zeros((0, 2)), 1.0 + 0.1 * k, (9.0, 1.0))
    assert mem.points(1.5, (9.0, 1.0)).shape[0] > 0  # blind-spot persistence
    # far from the vehicle the queue no longer supports it: expired
    assert mem.points(1.6, (20.0, 0.0)).shape == (0, 2)
    # near the vehicle but too old
    mem2 = ObstacleMemory(blind_max_age_s=10.0)
    for k in range(3):
        mem2.add(CONE, 0.1 * k, (9.0, 1.0))
    mem2.points(0.2, (9.0, 1.0))
    assert mem2.points(5.0, (9.0, 1.0)).shape[0] > 0
    assert mem2.points(10.5, (9.0, 1.0)).shape == (0, 2)


def test_bad_input() -> None:
    mem = ObstacleMemory()
    with pytest.raises(PlannerInputError, match="NaN"):
        mem.add(np.array([[1.0, np.nan]]), 0.0, (0.0, 0.0))
    with pytest.raises(PlannerInputError, match="shape"):
        mem.add(np.zeros((2, 3)), 0.0, (0.0, 0.0))
    mem.add(CONE, 1.0, (0.0, 0.0))
    with pytest.raises(PlannerInputError, match="backwards"):
        mem.add(CONE, 0.5, (0.0, 0.0))


def test_clear_free_forgets_points_in_observed_free_space() -> None:
    # a pedestrian's trail beside the vehicle (blind spot) and a cone further on
    mem = ObstacleMemory(blind_radius_m=3.0, blind_max_age_s=10.0)
    trail = disc((1.0, 1.5), radius=0.1, n=8)
    for k in range(3):
        mem.add(np.vstack([trail, CONE]), 0.1 * k, (0.0, 0.0))
    stored = mem.points(0.2, (0.0, 0.0))  # one point per 0.1 m voxel
    n_stored_trail = int(np.sum(np.linalg.norm(stored - [1.0, 1.5], axis=1) < 0.2))
    assert n_stored_trail > 0
    # a scan sees free ground where the trail was (cell centres 0.25 m apart, radius 0.125 m)
    g = np.arange(0.75, 1.3, 0.25)
    free = np.array([[x, y] for x in g for y in g + 0.5])
    dropped = mem.clear_free(free, 0.125)
    assert dropped == 3 * 8 + n_stored_trail  # three queued copies and the stored trail
    pts = mem.points(0.3, (0.0, 0.0))
    assert not np.any(np.linalg.norm(pts - [1.0, 1.5], axis=1) < 0.5)  # the trail is gone
    assert np.any(np.linalg.norm(pts - [10.0, 0.0], axis=1) < 0.3)  # the cone is not
    assert mem.clear_free(np.zeros((0, 2)), 0.125) == 0


def test_tall_objects_stay_out_of_the_blind_spot_store() -> None:
    # a pedestrian (points up to 1.7 m) and a cone (0.45 m) beside a standing vehicle, seen
    # in 3 frames, then not seen any more
    mem = ObstacleMemory(blind_radius_m=3.0, blind_max_age_s=10.0, max_age_s=3.0,
                         blind_height_m=1.2)
    ped = disc((1.5, 1.0), radius=0.15, n=8)
    cone = disc((1.5, -1.0), radius=0.15, n=8)
    heights = np.r_[np.linspace(0.2, 1.7, 8), np.linspace(0.05, 0.45, 8)]
    for k in range(3):
        mem.add(np.vstack([ped, cone]), 0.3 * k, (0.0, 0.0), heights)
        pts = mem.points(0.3 * k, (0.0, 0.0))
    assert np.any(np.linalg.norm(pts - [1.5, 1.0], axis=1) < 0.3)  # while seen: both
    for k in range(12):
        mem.add(np.zeros((0, 2)), 1.0 + 0.3 * k, (0.0, 0.0), np.zeros(0))
    pts = mem.points(4.5, (0.0, 0.0))  # the queue has forgotten both frames (3 s)
    assert not np.any(np.linalg.norm(pts - [1.5, 1.0], axis=1) < 0.3)  # the tall one is gone
    assert np.any(np.linalg.norm(pts - [1.5, -1.0], axis=1) < 0.3)  # the low one is kept
    with pytest.raises(PlannerInputError, match="heights_m"):
        mem.add(CONE, 5.0, (0.0, 0.0), np.zeros(3))


def test_moving_points_stay_out_of_the_blind_spot_store() -> None:
    # two low objects beside a standing vehicle (0.4 m tall, below blind_height_m); the caller
    # marks the first as moving (a pedestrian's legs, its head out of view)
    mem = ObstacleMemory(blind_radius_m=3.0, blind_max_age_s=10.0, max_age_s=3.0,
                         blind_height_m=1.2)
    legs = disc((1.5, 1.0), radius=0.15, n=8)
    cone = disc((1.5, -1.0), radius=0.15, n=8)
    heights = np.full(16, 0.4)
    moving = np.r_[np.ones(8, bool), np.zeros(8, bool)]
    for k in range(3):
        mem.add(np.vstack([legs, cone]), 0.3 * k, (0.0, 0.0), heights, moving)
        pts = mem.points(0.3 * k, (0.0, 0.0))
    assert np.any(np.linalg.norm(pts - [1.5, 1.0], axis=1) < 0.3)  # queued: both
    for k in range(12):
        mem.add(np.zeros((0, 2)), 1.0 + 0.3 * k, (0.0, 0.0), np.zeros(0))
    pts = mem.points(4.5, (0.0, 0.0))  # the queue has forgotten both (3 s)
    assert not np.any(np.linalg.norm(pts - [1.5, 1.0], axis=1) < 0.3)  # the moving one: gone
    assert np.any(np.linalg.norm(pts - [1.5, -1.0], axis=1) < 0.3)  # the static one: kept
    with pytest.raises(PlannerInputError, match="moving"):
        mem.add(CONE, 5.0, (0.0, 0.0), None, np.zeros(2, bool))
