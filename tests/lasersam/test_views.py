import math

import numpy as np
import pytest

from lasersam import (
    LaserSAMError,
    PinholeCamera,
    PointCloud,
    T_cam_vehicle,
    check_pose,
    render_virtual_view,
    transform_points,
)
from lasersam.views import _fill_zero_empty, fill_empty, hsv_colour, hsv_to_rgb

I4 = np.eye(4)


def test_intrinsics_follow_paper_formulas():
    cam = PinholeCamera()
    assert cam.f_u == pytest.approx(256 / (2 * math.tan(math.radians(45))))  # 128
    assert cam.f_v == pytest.approx(128 / (2 * math.tan(math.radians(22.5))))  # 154.51
    assert (cam.c_u, cam.c_v) == (128.0, 64.0)


def test_point_lands_on_pinhole_pixel():
    cam = PinholeCamera()
    p = np.array([[1.0, -0.5, 10.0]])
    # u = 128 * 0.1 + 128 = 140.8, v = 154.51 * -0.05 + 64 = 56.27
    v = render_virtual_view(PointCloud(p, [9.0]), I4, cam)
    rows, cols = np.nonzero(v.valid)
    assert (rows.tolist(), cols.tolist()) == ([56], [140])
    assert v.index[56, 140] == 0
    assert v.point_pixel[0] == 56 * 256 + 140
    assert v.range_m[56, 140] == pytest.approx(math.sqrt(1 + 0.25 + 100), rel=1e-6)


def test_nearest_of_two_points_wins():
    far = [2.0, 1.0, 20.0]
    near = [1.0, 0.5, 10.0]  # same ray, half the range
    v = render_virtual_view(PointCloud(np.array([far, near]), [1.0, 4.0]), I4, fill=False)
    assert v.valid.sum() == 1
    assert v.index[v.valid][0] == 1
    assert v.intensity[v.valid][0] == 4.0
    # both points know their pixel; only one wins it
    assert v.point_pixel[0] == v.point_pixel[1]


def test_hsv_values_as_specified():
    hsv = hsv_colour(np.array([0.0, 15.0, 30.0, 45.0]), np.array([0.0, 4.0, 100.0, 1000.0]))
    assert hsv[:, 0].tolist() == [0, 127, 255, 255]  # z * 255 / 30, clipped
    assert hsv[:, 1].tolist() == [255] * 4
    assert hsv[:, 2].tolist() == [0, 31, 155, 255]  # sqrt(I) * 15.5, clipped


def test_rgb_uses_full_hue_scale():
    hsv = np.array([[[0, 255, 255], [85, 255, 255], [170, 255, 255]]], np.uint8)
    rgb = hsv_to_rgb(hsv)
    # hue byte 85 = 120 deg (green), 170 = 240 deg (blue) on the 0-255 scale
    assert rgb[0, 0].tolist() == [255, 0, 0]
    assert rgb[0, 1].tolist() == [0, 255, 0]
    assert rgb[0, 2].tolist() == [0, 0, 255]


def test_fill_touches_only_empty_pixels():
    img = np.zeros((5, 5), np.float32)
    occ = np.zeros((5, 5), bool)
    img[1, 1], occ[1, 1] = 10.0, True
    img[1, 3], occ[1, 3] = 20.0, True
    img[3, 3], occ[3, 3] = 0.0, True  # a real zero must stay and count as a neighbour
    out, filled = fill_empty(img, occ)
    assert out[1, 1] == 10.0 and out[1, 3] == 20.0 and out[3, 3] == 0.0
    assert out[1, 2] == pytest.approx(15.0)  # neighbours 10 and 20
    assert out[2, 2] == pytest.approx(10.0)  # neighbours 10, 20, 0
    assert out[0, 0] == pytest.approx(10.0)
    assert not filled[4, 0] and out[4, 0] == 0.0  # no occupied neighbour: stays empty
    assert filled[occ].all()


def test_fill_of_an_image_zero_where_empty_is_fill_empty():
    rng = np.random.default_rng(3)
    occ = rng.random((9, 12)) < 0.3
    img = np.where(occ[..., None], rng.normal(size=(9, 12, 7)), 0.0).astype(np.float32)
    want, want_filled = fill_empty(img, occ)
    got, got_filled = _fill_zero_empty(img.copy(), occ)
    assert (got_filled == want_filled).all() and (got == want).all()


def test_culled_render_is_the_full_render():
    # points all around the camera, in and out of view, some in cells that straddle the
    # frustum's edges: culling by 4 m cells must change nothing
    rng = np.random.default_rng(5)
    cloud = PointCloud(rng.uniform(-30.0, 30.0, (20000, 3)), rng.uniform(0, 100, 20000))
    T = np.eye(4)
    T[:3, 3] = [0.7, -0.4, 2.0]
    full = render_virtual_view(cloud, T)
    for _ in range(2):  # the cell grid is built on the first call and reused
        culled = render_virtual_view(cloud, T, cull=True)
        for name in ("index", "valid", "filled", "range_m", "xyz_cam", "hsv", "point_pixel",
                     "point_depth"):
            assert (getattr(culled, name) == getattr(full, name)).all(), name
    assert full.in_view.sum() > 1000


def test_a_point_on_the_frustum_edge_and_on_its_cells_sphere_is_not_culled():
    # p on the left frustum plane x = -z (u = 128 x / z + 128 = 0: column 0, in view) and a
    # second point 2 r outside along the plane's normal: the cell's sphere (centre between them,
    # radius r) touches the plane at p, so the cell test is a tie that rounding decides;
    # the cull's padding (CULL_PAD_M) keeps the cell whatever the rounding
    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)  # the plane's inward unit normal
    for z, y, r in ((5.0, 0.3, 0.05), (10.0, -0.7, 0.2), (17.3, 0.0, 0.5), (29.0, 0.9, 0.35)):
        p = np.array([-z, y, z])
        cloud = PointCloud(np.array([p, p - 2 * r * n]), [1.0, 1.0])
        full = render_virtual_view(cloud, I4)
        assert full.index[:, 0].tolist().count(0) == 1 and full.in_view.tolist() == [True, False]
        culled = render_virtual_view(cloud, I4, cull=True)
        assert (culled.index == full.index).all() and (culled.valid == full.valid).all(), z


def test_fill_in_view_never_marks_interpolated_valid():
    pts = np.array([[0.0, 0.0, 10.0], [0.16, 0.0, 10.0]])  # pixels 128 and 130 of row 64
    v = render_virtual_view(PointCloud(pts, [25.0, 25.0]), I4)
    assert v.valid[64, 128] and v.valid[64, 130] and not v.valid[64, 129]
    assert v.filled[64, 129] and v.index[64, 129] == -1
    assert (v.hsv[64, 129] == v.hsv[64, 128]).all()


def test_behind_and_outside_are_not_rendered():
    pts = np.array([[0.0, 0.0, -5.0], [100.0, 0.0, 1.0], [0.0, 0.0, 0.05]])
    v = render_virtual_view(PointCloud(pts), I4)
    assert v.is_empty and (v.point_pixel == -1).all() and (v.rgb == 0).all()


def test_camera_vehicle_convention():
    T = T_cam_vehicle([0.0, 0.0, 1.0])
    p = transform_points(T, np.array([[5.0, 1.0, 2.0]]))  # ahead, left, up
    assert p[0].tolist() == pytest.approx([-1.0, -1.0, 5.0])  # x_cam=-y, y_cam=-(z-1), z=x
    check_pose(T)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(xyz=np.zeros((3, 2))), "shape"),
        (dict(xyz=np.array([[0.0, np.nan, 1.0]])), "NaN"),
        (dict(xyz=np.array([[0.0, np.inf, 1.0]])), "NaN/inf"),
        (dict(xyz=np.zeros((3, 3)), intensity=np.zeros(2)), "intensity"),
        (dict(xyz=np.zeros((3, 3)), labels=np.zeros(4)), "labels"),
        (dict(xyz=np.zeros((1, 3)), intensity=[-1.0]), ">= 0"),
    ],
)
def test_point_cloud_validation(kwargs, word):
    with pytest.raises(LaserSAMError, match=word):
        PointCloud(**kwargs)


def test_bad_pose_is_rejected():
    with pytest.raises(LaserSAMError, match="T_x"):
        check_pose(np.eye(3), "T_x")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(LaserSAMError, match="rotation"):
        check_pose(bad)
