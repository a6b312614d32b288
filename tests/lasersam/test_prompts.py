import numpy as np

from lasersam import PinholeCamera, PointCloud, render_virtual_view
from lasersam.prompts import (
    component_prompts,
    connected_point_components,
    pixel_difference_prompts,
)
from lasersam.views import VirtualView

I4 = np.eye(4)
CAM = PinholeCamera(32, 16, 90.0, 45.0)


def _fake_view(rgb: np.ndarray, valid: np.ndarray) -> VirtualView:
    H, W = valid.shape
    z = np.zeros((H, W), np.float32)
    return VirtualView(CAM, np.where(valid, 0, -1), valid, valid, z, np.zeros((H, W, 3),
                       np.float32), z, np.zeros((H, W, 3), np.uint8), rgb, np.zeros(0, np.int64),
                       np.zeros(0, np.float32))


def test_pixel_prompts_are_maxima_with_spacing():
    H, W = 16, 32
    live = np.zeros((H, W, 3), np.uint8)
    valid = np.ones((H, W), bool)
    live[5, 10] = 200  # strongest
    live[5, 12] = 190  # within the 7x7 window of the strongest: suppressed
    live[5, 14] = 180  # 4 columns away: allowed
    live[12, 28] = 100
    valid[12, 28] = False  # no live measurement there: never a prompt
    live[2, 2] = 50
    mp = np.zeros_like(live)
    p = pixel_difference_prompts(_fake_view(live, valid), _fake_view(mp, valid), k=5, window=7)
    assert p.tolist() == [[10, 5], [14, 5], [2, 2]]  # (x, y), strongest first, then runs out
    d = np.abs(p[:, None, :] - p[None, :, :]).max(-1)
    assert (d[~np.eye(len(p), dtype=bool)] > 3).all()


def test_pixel_prompts_spacing_on_noise():
    rng = np.random.default_rng(3)
    live = rng.integers(0, 255, (16, 32, 3)).astype(np.uint8)
    valid = np.ones((16, 32), bool)
    p = pixel_difference_prompts(_fake_view(live, valid), _fake_view(live * 0, valid), k=8)
    assert len(p) == 8
    d = np.abs(p[:, None, :] - p[None, :, :]).max(-1)
    assert (d[~np.eye(8, dtype=bool)] >= 4).all()


def test_components_sorted_by_size():
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0, 10], 0.1, (30, 3))
    b = rng.normal([3, 0, 10], 0.1, (50, 3))
    c = np.array([[-3.0, 0.0, 10.0]])  # a lone point: below min_points
    comps = connected_point_components(np.vstack([a, b, c]), 0.5, 5)
    assert [len(x) for x in comps] == [50, 30]
    assert comps[0].min() == 30 and comps[1].max() == 29


def test_component_prompt_lands_on_visible_object_point():
    # an L-shaped object: its 2D centroid is off the object; the prompt must snap onto it
    xs = np.r_[np.linspace(-1, 1, 40), np.full(20, -1.0)]
    ys = np.r_[np.full(40, 0.5), np.linspace(-0.5, 0.5, 20)]
    obj = np.c_[xs, ys, np.full(60, 10.0)]
    bg = np.c_[np.zeros(1), np.zeros(1), np.full(1, 30.0)]
    v = render_virtual_view(PointCloud(np.vstack([obj, bg])), I4)
    comp = np.arange(60)
    p = component_prompts([comp], v, k=5)
    assert p.shape == (1, 2)
    x, y = p[0]
    assert v.index[y, x] in comp


def test_3d_centroid_projection_prompt():
    # a vertical bar of points at x = 0.5 m, z = 10 m: centroid projects to column 134
    pts = np.c_[np.full(20, 0.5), np.linspace(-0.5, 0.5, 20), np.full(20, 10.0)]
    v = render_virtual_view(PointCloud(pts), I4)
    p = component_prompts([np.arange(20)], v, k=5, live_xyz=pts, T_cam_live=I4)
    assert p[0, 0] == 134 and v.index[p[0, 1], p[0, 0]] >= 0


def test_connected_components_match_a_graph_library():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(5)
    for _ in range(20):
        xyz = rng.uniform(-3, 3, (int(rng.integers(1, 400)), 3))
        cell = float(rng.uniform(0.2, 1.0))
        comps = connected_point_components(xyz, cell, 1)
        v = np.floor(xyz / cell).astype(int)
        near = (np.abs(v[:, None] - v[None]) <= 1).all(-1)  # same or 26-neighbour voxels
        n, lab = connected_components(coo_matrix(near), directed=False)
        assert len(comps) == n
        assert sorted(map(tuple, comps)) == sorted(
            tuple(np.flatnonzero(lab == c)) for c in range(n))
        sizes = [len(c) for c in comps]
        assert sizes == sorted(sizes, reverse=True)
        for a, b in zip(comps[:-1], comps[1:], strict=True):  # ties: the lower first point first
            assert len(a) > len(b) or a[0] < b[0]
