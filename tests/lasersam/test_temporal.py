from __future__ import annotations

import numpy as np
import pytest

from lasersam import LaserSAM, LaserSAMConfig
from lasersam.detectors.contract import contract_problem
from lasersam.temporal import TemporalLaserSAM


@pytest.fixture(scope="module")
def box_and_person(forest, new_box, person):
    scene = forest.static.with_new(new_box, person)
    return scene, forest.live(scene, seed=11)


def labels_found(det, live) -> list[int]:
    return sorted({int(np.bincount(live.labels[i.points]).argmax()) for i in det.instances})


def test_a_track_prompt_finds_what_the_difference_prompts_left_out(forest, box_and_person):
    # one difference prompt: only the larger component (the box, 100) is asked about; a
    # track's predicted centroid at the person (world (11, 1.2), 0.9 m up; the live sensor
    # stands at (2, 0), 0.843 m up) adds the person (101)
    scene, live = box_and_person
    det = LaserSAM(LaserSAMConfig(num_prompts=1))
    alone = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert labels_found(alone, live) == [100]
    at_person = np.array([[9.0, 1.2, 0.9 - 0.843]])
    both = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live,
                      track_points=at_person)
    assert labels_found(both, live) == [100, 101]
    assert len(both.prompts) == 2
    # a track point behind the camera or far outside the view adds no prompt
    none = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live,
                      track_points=np.array([[-5.0, 0.0, 0.0], [5.0, 60.0, 0.0]]))
    assert len(none.prompts) == 1


def test_temporal_detector_reports_confirmed_tracks_with_stable_ids(forest, box_and_person):
    scene, live = box_and_person
    det = TemporalLaserSAM(LaserSAMConfig(num_prompts=1), period_s=1 / 3)
    first = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert first.tracks == []  # tentative after one frame
    assert labels_found(first, live) == [100]
    ids = None
    for _ in range(3):
        d = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
        assert contract_problem(d, len(live), len(forest.map)) is None
        got = sorted(k.id for k in d.tracks)
        assert ids is None or got == ids
        ids = got
    assert len(ids) == 1 and d.tracks[0].instance == 0 and d.tracks[0].hits == 4
    np.testing.assert_allclose(d.tracks[0].velocity, 0.0, atol=1e-6)  # the same scan
    det.reset()
    assert det.tracker.tracks == []


def test_the_contract_checks_the_optional_track_output(forest, box_and_person):
    scene, live = box_and_person
    det = TemporalLaserSAM(LaserSAMConfig(num_prompts=1))
    for _ in range(2):
        d = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    n, m = len(live), len(forest.map)
    assert contract_problem(d, n, m) is None
    d.tracks = [d.tracks[0], d.tracks[0]]
    assert "unique" in contract_problem(d, n, m)
    d.tracks = "tracks"
    assert "expected None" in contract_problem(d, n, m)


def test_a_track_prompt_repeating_a_difference_prompt_is_dropped() -> None:
    from lasersam.detection import ChangeInstance, Detection
    from lasersam.temporal import drop_track_duplicates

    changed = np.zeros(40, bool)
    changed[0:15] = changed[20:30] = True
    det = Detection("lasersam", changed, np.ones(40, bool),
                    [ChangeInstance(np.arange(10), prompt=np.array([1, 1])),
                     ChangeInstance(np.arange(5, 15), prompt=np.array([9, 9])),  # 5 of 10 shared
                     ChangeInstance(np.arange(20, 30), prompt=np.array([7, 7]))],
                    prompts=np.array([[1, 1], [7, 7], [9, 9]]), track_prompts=2)
    # prompts [7, 7] and [9, 9] came from tracks: [9, 9]'s instance repeats the first one's
    # (its points 10-14 are no longer changed); [7, 7]'s is new (kept, found by a track)
    assert drop_track_duplicates(det) == [False, True]
    assert [len(i.points) for i in det.instances] == [10, 10]
    assert np.flatnonzero(det.changed).tolist() == list(range(10)) + list(range(20, 30))


def test_a_track_prompt_mask_that_fits_no_asking_track_is_dropped() -> None:
    from lasersam.detection import ChangeInstance, Detection
    from lasersam.temporal import consistent_with_tracks, drop_instances

    def square(cx: float, cy: float, side: float) -> np.ndarray:
        g = np.linspace(-side / 2, side / 2, 5)
        xs, ys = np.meshgrid(cx + g, cy + g)
        return np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)

    # two tracks asked: a cone at (10, 0) (extent 0.4 m) and a walker at (0, 5) (extent 0.6).
    # Instances found by track prompts: (a) 0.3 m square at (10.2, 0): near the cone, extent
    # 0.42 <= 3 x 0.4: kept; (b) a 4 m square of ground at (10, 0.5): near, but 5.66 m > 1.2 m:
    # dropped; (c) a 0.5 m square at (3, 5): 3 m from the walker > gate 1 m: dropped; a
    # difference prompt's 4 m wall stays whatever its size
    world = [square(10.2, 0.0, 0.3), square(10.0, 0.5, 4.0), square(3.0, 5.0, 0.5),
             square(-5.0, -5.0, 4.0)]
    pred = np.array([[10.0, 0.0], [0.0, 5.0]])
    keep = consistent_with_tracks(world, [True, True, True, False], pred,
                                  np.array([0.4, 0.6]), gate_m=1.0, max_size_ratio=3.0)
    assert keep == [True, False, False, True]
    # an extent below the floor is compared with 0.3 m: a 0.1 m track allows masks to 0.9 m
    assert consistent_with_tracks([square(10.0, 0.0, 0.6)], [True], pred[:1], np.array([0.1]),
                                  1.0, 3.0) == [True]
    changed = np.zeros(20, bool)
    changed[:15] = True
    det = Detection("lasersam", changed, np.ones(20, bool),
                    [ChangeInstance(np.arange(5)), ChangeInstance(np.arange(3, 10)),
                     ChangeInstance(np.arange(10, 15))])
    # the second goes: its points 5-9 are no longer changed, 3-4 stay (the first holds them)
    assert drop_instances(det, [True, False, True], [False, True, True]) == [False, True]
    assert np.flatnonzero(det.changed).tolist() == list(range(5)) + list(range(10, 15))


def test_the_first_place_is_seen_empty_only_when_the_rays_pass_through_it() -> None:
    from lasersam import PinholeCamera, render_virtual_view
    from lasersam.temporal import place_seen_empty
    from lasersam.tracking import Tracker
    from lasersam.types import PointCloud, T_cam_vehicle, invert_pose

    def grid(xs, ys, zs) -> np.ndarray:
        return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)

    # the sensor 0.8 m up at the origin, looking along +x; flat ground to x = 25 m and a 1 m
    # wall at x = 25 (rays through the head go over it: no return); a person (a 0.4 m column,
    # 1.8 m tall) at (10, 0), first seen as a head alone
    ground = grid(np.arange(1.0, 25.0, 0.05), np.arange(-4.0, 4.0, 0.05), [0.0])
    wall = grid([25.0], np.arange(-4.0, 4.0, 0.05), np.arange(0.0, 1.0, 0.05))
    person = grid(np.arange(9.8, 10.21, 0.04), np.arange(-0.2, 0.21, 0.04),
                  np.arange(0.05, 1.8, 0.04))
    track = Tracker().update([person[person[:, 2] > 1.2]], 0.0)[0]
    assert track.first_z[0] > 1.2  # the head: above the sensor, where rays see the sky
    T_world_sensor = np.eye(4)
    T_world_sensor[2, 3] = 0.8
    T_cam_world = T_cam_vehicle() @ invert_pose(T_world_sensor)
    cam = PinholeCamera(width=512, height=256)

    def seen(world: np.ndarray, t=track) -> bool:
        cloud = PointCloud(world - T_world_sensor[:3, 3], np.ones(len(world), np.float32))
        view = render_virtual_view(cloud, T_cam_vehicle(), cam)
        return place_seen_empty(view, T_cam_world, t)

    # the person stands there: the rays that reach the column hit it (occupied)
    assert not seen(np.vstack([ground[np.hypot(ground[:, 0] - 10, ground[:, 1]) > 0.25],
                               wall, person]))
    # gone: the rays pass over the ground inside the footprint to the ground behind and the
    # wall (seen empty), although the first instance (the head) was above the sensor
    assert seen(np.vstack([ground, wall]))
    # a place behind the sensor, or out of the view, is unknown: not seen empty
    behind = Tracker().update([person - [20.0, 0.0, 0.0]], 0.0)[0]
    aside = Tracker().update([person + [0.0, 30.0, 0.0]], 0.0)[0]
    assert not seen(np.vstack([ground, wall]), behind)
    assert not seen(np.vstack([ground, wall]), aside)
    # looked for at the head's height alone, the place is unknown (the rays see the sky)
    head = place_seen_empty(render_virtual_view(
        PointCloud(np.vstack([ground, wall]) - T_world_sensor[:3, 3],
                   np.ones(len(ground) + len(wall), np.float32)), T_cam_vehicle(), cam),
        T_cam_world, track, below_m=0.0)
    assert not head
