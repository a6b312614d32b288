import numpy as np
import pytest

from lasersam import LaserSAMError, T_cam_vehicle, make_segmenter, render_virtual_view
from lasersam.segmenters.geometric import GeometricSegmenter
from lasersam.synthetic import Box, SyntheticScene, sensor_pose


@pytest.fixture(scope="module")
def box_view():
    scene = SyntheticScene(boxes=(Box((6.0, -0.5, 0.0), (6.6, 0.5, 1.0), 100, 60.0),))
    cloud = scene.scan(sensor_pose(0.0, 0.0), np.random.default_rng(0), beams=128,
                       columns=1024)
    view = render_virtual_view(cloud, T_cam_vehicle())
    labels = np.full(view.index.shape, -1)
    labels[view.valid] = cloud.labels[view.index[view.valid]]
    return view, labels


def _pixel_of(labels, instance):
    rows, cols = np.nonzero(labels == instance)
    j = len(rows) // 2
    return int(cols[j]), int(rows[j])


def test_object_on_ground_is_cut_from_ground(box_view):
    view, labels = box_view
    seg = GeometricSegmenter()
    seg.set_view(view)
    box_px = _pixel_of(labels, 100)
    ground_px = (128, 120)  # bottom centre of the image: ground in front of the box
    assert labels[ground_px[1], ground_px[0]] == 0
    masks = seg.predict(np.array([box_px, ground_px]))
    assert masks.shape == (2, *view.valid.shape) and masks.dtype == bool
    box_truth = (labels == 100) & view.valid
    inter = (masks[0] & box_truth).sum()
    iou = inter / (masks[0] | box_truth).sum()
    assert iou > 0.9
    # the ground prompt gives the ground region, disjoint from the box
    ground_truth = (labels == 0) & view.valid
    assert (masks[1] & ground_truth).sum() > 0.9 * ground_truth.sum()
    assert not (masks[1] & box_truth).any()


def test_rgb_only_path_also_separates_box(box_view):
    view, labels = box_view
    seg = make_segmenter("geometric")
    seg.set_image(view.rgb)  # geometry recovered from hue (camera z)
    m = seg.predict(np.array([_pixel_of(labels, 100)]))[0]
    box_truth = (labels == 100) & view.valid
    assert (m & box_truth).sum() > 0.8 * box_truth.sum()
    assert (m & (labels == 0)).sum() < 0.1 * box_truth.sum()


def test_empty_prompt_pixel_gives_empty_mask(box_view):
    view, _ = box_view
    seg = GeometricSegmenter()
    seg.set_view(view)
    rows, cols = np.nonzero(~view.filled)
    assert len(rows)  # the sky above the box
    m = seg.predict(np.array([[cols[0], rows[0]]]))
    assert not m.any()


def test_segmenter_errors():
    seg = GeometricSegmenter()
    with pytest.raises(LaserSAMError, match="before"):
        seg.predict(np.array([[1, 1]]))
    seg.set_image(np.zeros((128, 256, 3), np.uint8))
    with pytest.raises(LaserSAMError, match="inside"):
        seg.predict(np.array([[256, 1]]))
    with pytest.raises(LaserSAMError, match="uint8"):
        seg.set_image(np.zeros((128, 256), np.uint8))
    with pytest.raises(LaserSAMError, match="unknown segmenter"):
        make_segmenter("nope")


def test_segment_pair_equals_each_view_alone(box_view):
    view, labels = box_view
    scene = SyntheticScene(boxes=(Box((5.0, 0.5, 0.0), (5.5, 1.5, 0.6), 101, 80.0),))
    cloud = scene.scan(sensor_pose(0.5, 0.0), np.random.default_rng(1), beams=64, columns=512)
    other = render_virtual_view(cloud, T_cam_vehicle())
    prompts = np.array([_pixel_of(labels, 100), (3, 3), (100, 120)], np.int64)
    live_masks, map_masks = GeometricSegmenter().segment_pair(view, other, prompts)
    alone = GeometricSegmenter()
    alone.set_view(view)
    assert np.array_equal(live_masks, alone.predict(prompts))
    alone.set_view(other)
    assert np.array_equal(map_masks, alone.predict(prompts))
    assert live_masks[0].sum() > 50 and not np.array_equal(live_masks, map_masks)


def _beta_cases(rng, deg, n=3000, spread=5e-4):
    b, tb = np.float32(np.radians(deg)), np.float32(np.tan(np.radians(deg)))
    x = rng.uniform(-1.0, 40.0, n).astype(np.float32)
    y = (np.abs(x) * tb * rng.uniform(1 - spread, 1 + spread, n)).astype(np.float32)
    return b, tb, x, y


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "python"])
def test_beta_test_is_exact_and_agrees_with_arctan2_outside_a_few_ulp(compiled):
    """The documented rule: above iff y > x * tan_beta in exact float64 (x > 0); x <= 0 is 90 deg+.

    Hand-computed cases first, then agreement with the true angle test (float64 ``arctan2`` of
    the float32 inputs against the float64 angle) wherever ``y`` is more than 8 float32 ULP from
    the boundary, and the exact rule (not any ``arctan2``) inside that band.
    """
    from lasersam.segmenters.geometric import _beta_above

    fn = _beta_above if compiled else _beta_above.py_func
    f = np.float32
    rng = np.random.default_rng(2)
    for deg in (1.0, 10.0, 45.0, 89.0):
        b, tb, x, y = _beta_cases(rng, deg)
        assert fn(f(1.0), f(0.0), b, tb)  # 90 deg: the x <= 0 branch
        assert fn(f(1.0), f(-2.0), b, tb)  # 153 deg
        assert fn(f(0.0), f(-1.0), b, tb)  # 180 deg
        assert not fn(f(0.0), f(0.0), b, tb)  # arctan2(0, 0) = 0
        assert not fn(f(0.0), f(1.0), b, tb)  # 0 deg: the x > 0 branch
        # exactly on the boundary (y = x * tb exactly representable: x = 1): not above
        assert not fn(tb, f(1.0), b, tb)
        assert fn(np.nextafter(tb, f(np.inf)), f(1.0), b, tb)
        got = np.array([fn(yi, xi, b, tb) for yi, xi in zip(y, x, strict=True)])
        exact = np.where(x <= 0, (y > 0) | (x < 0),
                         y.astype(np.float64) > x.astype(np.float64) * np.float64(tb))
        assert np.array_equal(got, exact)
        edge = np.abs(x).astype(np.float64) * np.float64(tb)
        far = np.abs(y - edge) > 8 * np.spacing(np.abs(y)).astype(np.float64)
        assert far.sum() > 2000 and (~far).sum() > 0  # both sides of the band are exercised
        true = np.arctan2(y.astype(np.float64), x.astype(np.float64)) > np.radians(deg)
        assert np.array_equal(got[far], true[far])


