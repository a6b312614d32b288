import numpy as np
import pytest

from lasersam import (
    LaserSAM,
    LaserSAMConfig,
    LaserSAMError,
    PointCloud,
    mask_iou,
    pointwise_metrics,
)


@pytest.fixture(scope="module")
def changed_scan(forest, new_box, person):
    scene = forest.static.with_new(new_box, person)
    live = forest.live(scene, seed=11)
    return scene, live


def test_mask_iou_hand_computed():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[0, :3] = True
    b[0, 1:] = True
    assert mask_iou(a, b) == pytest.approx(2 / 4)
    assert mask_iou(a, np.zeros_like(a)) == 0.0


def test_finds_new_box_and_person(forest, changed_scan):
    scene, live = changed_scan
    det = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    truth = scene.changed_mask(live)
    assert truth[det.in_view].sum() > 300  # both objects are in view
    m = pointwise_metrics(det.changed, truth, det.in_view)
    assert m["iou"] >= 0.9, m
    assert len(det.instances) == 2
    ids = sorted({int(np.bincount(live.labels[i.points]).argmax()) for i in det.instances})
    assert ids == [100, 101]
    for inst in det.instances:
        assert inst.iou < 0.5 and inst.area_fraction < 0.2 and inst.off_map_fraction >= 0.3
    assert set(det.timings) == {"self_check", "render", "prompts", "segment", "compare", "total"}
    assert det.live_image.shape == (128, 256, 3) and det.map_image.dtype == np.uint8
    assert det.live_masks.shape == (len(det.prompts), 128, 256)


def test_person_alone_is_found(forest, person):
    scene = forest.static.with_new(person)
    live = forest.live(scene, seed=5)
    det = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    m = pointwise_metrics(det.changed, scene.changed_mask(live), det.in_view)
    assert m["iou"] >= 0.9, m


def test_unchanged_scene_reports_nothing(forest):
    live = forest.live(forest.static, seed=12)
    det = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert not det.changed.any() and det.instances == []


def test_changed_points_hold_real_measurements(forest, changed_scan):
    _, live = changed_scan
    det = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    v = det.live_view
    pix = v.point_pixel[det.changed]
    assert (pix >= 0).all() and v.valid.reshape(-1)[pix].all()


def test_pixel_prompts_variant_finds_the_box(forest, changed_scan):
    scene, live = changed_scan
    cfg = LaserSAMConfig(prompts="pixel", num_prompts=10)
    det = LaserSAM(cfg).detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert len(det.prompts) == 10
    m = pointwise_metrics(det.changed, scene.changed_mask(live), det.in_view)
    assert m["precision"] > 0.9 and m["tp"] > 0


@pytest.mark.parametrize("method", ["pixel_baseline", "3d_baseline"])
def test_baselines_same_shape(forest, changed_scan, method):
    scene, live = changed_scan
    det = LaserSAM(LaserSAMConfig(method=method)).detect(
        forest.map, live, forest.T_cam_map, forest.T_cam_live
    )
    assert det.method == method and det.changed.shape == (len(live),)
    m = pointwise_metrics(det.changed, scene.changed_mask(live), det.in_view)
    assert m["recall"] > 0.5 and det.instances
    assert not (det.changed & ~det.in_view).any()


def test_map_index_cached_per_map_object(forest, changed_scan):
    _, live = changed_scan
    ls = LaserSAM()
    a = ls.map_index(forest.map)
    ls.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert ls.map_index(forest.map) is a
    other = PointCloud(forest.map.xyz[::2])
    assert ls.map_index(other) is not a


def test_empty_map_everything_in_view_is_new(changed_scan, forest):
    _, live = changed_scan
    cfg = LaserSAMConfig(large_masks="reject")
    det = LaserSAM(cfg).detect(PointCloud(np.zeros((0, 3))), live, forest.T_cam_map,
                               forest.T_cam_live)
    assert det.reason is None and det.changed.shape == (len(live),)
    assert det.map_view.is_empty and not det.map_masks.any()
    # nothing in the map at any prompt: every mask IoU is 0; with "reject" (the paper's rule)
    # the ground-sized masks are not changes (area limit)
    assert len(det.prompts) and (det.ious == 0.0).all()
    big = det.live_masks.reshape(len(det.prompts), -1).mean(axis=1) >= 0.2
    assert big.any() and not det.mask_changed[big].any()
    # with "cut" (default) a large mask is cut back to its evidence: with no map, every
    # in-view point is evidence, so the big masks are changes
    det = LaserSAM().detect(PointCloud(np.zeros((0, 3))), live, forest.T_cam_map,
                            forest.T_cam_live)
    assert det.mask_changed[big].all()


def test_same_input_same_result(forest, changed_scan):
    _, live = changed_scan
    a = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    b = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert (a.changed == b.changed).all() and (a.prompts == b.prompts).all()
    assert (a.live_image == b.live_image).all() and (a.map_image == b.map_image).all()


def test_bad_input_errors(forest):
    ls = LaserSAM()
    live = PointCloud(np.array([[5.0, 0.0, 0.0]]))
    T = np.eye(4)
    empty = ls.detect(forest.map, PointCloud(np.zeros((0, 3))), forest.T_cam_map, T)
    assert empty.changed.shape == (0,) and "empty" in empty.reason
    behind = PointCloud(np.array([[0.0, 0.0, -5.0], [1.0, 1.0, -2.0]]))
    d = ls.detect(forest.map, behind, forest.T_cam_map, T)
    assert not d.changed.any() and d.changed.shape == (2,) and "view" in d.reason
    with pytest.raises(LaserSAMError, match="live_cloud"):
        ls.detect(forest.map, np.array([[np.nan, 0.0, 1.0]]), forest.T_cam_map, T)
    with pytest.raises(LaserSAMError, match="live_cloud"):
        ls.detect(forest.map, np.zeros((4, 2)), forest.T_cam_map, T)
    with pytest.raises(LaserSAMError, match="map_cloud"):
        ls.detect("map.pcd", live, forest.T_cam_map, T)
    with pytest.raises(LaserSAMError, match="T_cam_live"):
        ls.detect(forest.map, live, forest.T_cam_map, np.eye(3))
    tampered = PointCloud(np.array([[1.0, 0.0, 5.0]]))
    tampered.xyz[0, 0] = np.inf  # edited in place after validation
    with pytest.raises(LaserSAMError, match="live_cloud"):
        ls.detect(forest.map, tampered, forest.T_cam_map, T)


def test_config_rejects_unknown_fields():
    with pytest.raises(ValueError, match="extra"):
        LaserSAMConfig(iou_treshold=0.5)
    with pytest.raises(ValueError, match="iou_threshold"):
        LaserSAMConfig(iou_threshold=1.5)


def test_config_rejects_unknown_segmenter():
    with pytest.raises(ValueError, match="segmenter"):
        LaserSAMConfig(segmenter="sam_vit_x")
