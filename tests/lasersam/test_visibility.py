import numpy as np
import pytest

from lasersam import LaserSAM, LaserSAMConfig, pointwise_metrics
from lasersam.config import VisibilityConfig
from lasersam.synthetic import Box, SyntheticScene, sensor_pose, teach_map
from lasersam.visibility import visibility_evidence

H = 0.843  # sensor height [m]


def _ground(x0: float, x1: float, y: float, step: float) -> np.ndarray:
    """Ground points (z = -H in the sensor frame) on a grid."""
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(-y, y, step), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -H)], 1)


def test_short_return_in_front_of_the_predicted_ground():
    # map: ground from 1 to 20 m; live: the ground, plus a 0.25 m tall wall face at x = 5 m
    # whose top is at z = -H + 0.25. A ray at the top edge (elevation atan(-0.593 / 5) =
    # -6.8 deg) would have met the ground at 0.843 / tan(6.8 deg) = 7.1 m: 2 m farther.
    mp = _ground(1.0, 20.0, 4.0, 0.1)
    face = np.stack(np.meshgrid([5.0], np.arange(-0.5, 0.5, 0.03), np.arange(-H + 0.15, -H + 0.25,
                                                                               0.03),
                                indexing="ij"), -1).reshape(-1, 3)
    # a point 0.05 m above the ground at 5 m: elevation -9.1 deg; the window reaches 0.75 deg
    # lower, where the ground is at 0.843 / sin(9.85 deg) = 4.93 m: not 0.4 m beyond 5 m
    base = np.array([[5.0, 0.0, -H + 0.05]])
    ground = _ground(1.0, 20.0, 4.0, 0.13)
    live = np.vstack([ground, face, base])
    vis = visibility_evidence(live, mp)
    is_face = np.r_[np.zeros(len(ground), bool), np.ones(len(face), bool), False]
    assert vis.short[is_face].all()  # the object's upper part is in known free space
    assert not vis.short[-1]  # its base is too near the ground to tell (conservative)
    assert not vis.short[: len(ground)].any()  # ground on ground is never short
    # the 3D nearest-neighbour distance of the face's lower points to the map's ground is
    # below the usual 0.3 m threshold: that is what the 3D difference cannot see
    assert np.isfinite(vis.predicted_m[is_face]).all()


def test_unknown_space_is_no_evidence():
    live = np.array([[5.0, 0.0, 0.0], [10.0, 1.0, 0.5]])
    vis = visibility_evidence(live, np.array([[5.0, 20.0, 0.0]]))  # map elsewhere only
    assert not vis.short.any()


def test_removed_object_is_seen_through():
    # map: ground + a box face at x = 6 m, 0..1 m tall; live: ground only (box gone: the rays
    # that met it now reach the ground behind it, or nothing above the horizon)
    ground = _ground(1.0, 20.0, 4.0, 0.1)
    face = np.stack(np.meshgrid([6.0], np.arange(-0.5, 0.5, 0.05), np.arange(-H + 0.05, -H + 0.6,
                                                                               0.05),
                                indexing="ij"), -1).reshape(-1, 3)
    mp = np.vstack([ground, face])
    live = _ground(1.0, 20.0, 4.0, 0.13)
    vis = visibility_evidence(live, mp)
    is_face = np.arange(len(mp)) >= len(ground)
    assert vis.seen_through[is_face].mean() > 0.8
    assert not vis.seen_through[~is_face].any()


def test_margin_is_the_larger_of_absolute_and_relative():
    c = VisibilityConfig(margin_m=0.4, rel_margin=0.05)
    assert c.margin(np.array([2.0, 20.0])).tolist() == pytest.approx([0.4, 1.0])


@pytest.fixture(scope="module")
def small_box() -> Box:
    return Box((7.0, -0.3, 0.0), (7.3, 0.3, 0.25), 120, 60.0)  # 0.25 m tall, 7 m ahead


def test_lasersam_finds_a_small_box_only_with_visibility(forest, small_box):
    scene = forest.static.with_new(small_box)
    live = forest.live(scene, seed=21)
    truth = scene.changed_mask(live)
    off = LaserSAM(LaserSAMConfig(visibility=VisibilityConfig(enabled=False)))
    on = LaserSAM()
    m_off = pointwise_metrics(off.detect(forest.map, live, forest.T_cam_map,
                                         forest.T_cam_live).changed, truth)
    det = on.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    m_on = pointwise_metrics(det.changed, truth, det.in_view)
    assert truth[det.in_view].sum() > 30
    assert (m_off["recall"] or 0.0) < 0.5  # the 3D difference alone misses most of it
    assert m_on["recall"] >= 0.8 and m_on["precision"] >= 0.8, m_on


def test_lasersam_reports_a_removed_object(forest):
    # the teach saw a 0.8 m box 9 m ahead (instance 130); the repeat world has no box, so the
    # rays that met it reach the ground behind it
    box = Box((9.0, -0.6, 0.0), (9.6, 0.6, 0.8), 130, 60.0)
    taught = SyntheticScene(forest.static.cylinders, forest.static.boxes + (box,))
    rng = np.random.default_rng(3)
    map_cloud = teach_map(taught, [sensor_pose(x, 0.0) for x in (0.0, 3.0, 6.0)], rng,
                          beams=128, columns=1024)
    live = forest.live(forest.static, seed=22)
    det = LaserSAM().detect(map_cloud, live, forest.T_cam_map, forest.T_cam_live)
    assert det.removed is not None and det.removed.shape == (len(map_cloud),)
    on_box = map_cloud.labels == 130
    assert on_box.sum() > 100
    m = pointwise_metrics(det.removed, on_box)
    assert m["iou"] >= 0.7, m
    assert len(det.removed_instances) == 1
    assert not det.changed.any()  # nothing new in the live scan


def test_unchanged_scene_reports_nothing_removed(forest):
    live = forest.live(forest.static, seed=12)
    det = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert det.removed is not None
    assert det.removed.sum() <= 0.001 * len(forest.map), det.removed.sum()


def test_pose_of_the_sensor_is_level():
    assert sensor_pose(0.0, 0.0)[2, 3] == pytest.approx(H)


def test_objects_without_a_prompt_are_kept_by_their_3d_evidence(forest):
    # three 0.8 m boxes, one prompt (num_prompts=1): the mask at it holds one box. Keeping
    # the 3D evidence (the other components' points are short returns, in front of the map's
    # ground) finds all three, as the 3D baseline does; the paper's LaserSAM finds one.
    boxes = [Box((9.0, y, 0.0), (9.5, y + 0.5, 0.8), 140 + k, 70.0)
             for k, y in enumerate((-2.0, -0.3, 1.4))]
    scene = forest.static.with_new(*boxes)
    live = forest.live(scene, seed=23)
    truth = scene.changed_mask(live)
    paper = LaserSAM(LaserSAMConfig(num_prompts=1, keep_3d_evidence=False)).detect(
        forest.map, live, forest.T_cam_map, forest.T_cam_live)
    det = LaserSAM(LaserSAMConfig(num_prompts=1)).detect(
        forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert truth[det.in_view].sum() > 300
    assert len({int(k) for k in np.unique(live.labels[paper.changed])}) == 1
    assert {int(k) for k in np.unique(live.labels[det.changed])} == {140, 141, 142}
    m = pointwise_metrics(det.changed, truth, det.in_view)
    # recall 0.875 on the true pose (the detector's self-check finds it; on the 0.02 m /
    # 0.15 deg off pose it was handed, 0.925: the error lifts some of the boxes' lowest points
    # off the ground's threshold)
    assert m["recall"] >= 0.85 and m["precision"] >= 0.9, m


def test_a_removed_object_with_only_sky_behind_it_needs_the_no_return_rays():
    # map: a box face at x = 6 m, 0.5 m to 1.5 m above the sensor (nothing behind it: sky);
    # live: no return there at all. Without the rays that returned nothing there is no
    # evidence; with them (a 0.25 deg grid of directions) the face is seen through.
    face = np.stack(np.meshgrid([6.0], np.arange(-0.5, 0.5, 0.05), np.arange(0.5, 1.5, 0.05),
                                indexing="ij"), -1).reshape(-1, 3)
    ground = _ground(1.0, 20.0, 4.0, 0.1)
    mp = np.vstack([ground, face])
    live = _ground(1.0, 20.0, 4.0, 0.13)
    az, el = np.meshgrid(np.deg2rad(np.arange(-10, 10, 0.25)), np.deg2rad(np.arange(2, 16, 0.25)))
    sky = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    is_face = np.arange(len(mp)) >= len(ground)
    plain = visibility_evidence(live, mp)
    assert plain.passed_through is None and not plain.seen_through[is_face].any()
    vis = visibility_evidence(live, mp, no_return_dirs=sky.reshape(-1, 3))
    assert vis.passed_through[is_face].mean() > 0.8
    assert not vis.passed_through[~is_face].any()
    assert not vis.seen_through[is_face].any()  # the strict evidence (revealed) is unchanged
    assert np.array_equal(vis.revealed, plain.revealed)


def test_detect_rejects_bad_no_return_directions(forest):
    from lasersam import LaserSAMError

    live = forest.live(forest.static, seed=21)
    with pytest.raises(LaserSAMError, match="no_return_dirs"):
        LaserSAM(LaserSAMConfig()).detect(forest.map, live, forest.T_cam_map, forest.T_cam_live,
                                          no_return_dirs=np.zeros((3, 2)))
