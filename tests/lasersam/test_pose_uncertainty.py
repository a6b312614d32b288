"""Tolerances that widen with the live pose's uncertainty (``detect(pose_sigma=...)``,
``detect(pose_cov=...)``)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lasersam import LaserSAM, LaserSAMConfig, LaserSAMError, pointwise_metrics


def test_widened_config_hand_computed():
    cfg = LaserSAMConfig()
    assert cfg.with_pose_uncertainty(0.0, 0.0) is cfg
    w = cfg.with_pose_uncertainty(0.2, 1.0)  # k = 1: t = 0.2 m, a = 1 deg
    assert w.diff_threshold_m == pytest.approx(0.3 + 0.2)
    assert w.cut_radius_m == pytest.approx(0.2 + 0.1)
    assert w.visibility.margin_m == pytest.approx(0.4 + 0.2)
    assert w.visibility.surface_m == pytest.approx(0.12 + 0.2)
    assert w.visibility.window_az == 2 + 2  # 1 deg at 0.5 deg cells
    assert w.visibility.rel_margin == pytest.approx(0.05 + np.deg2rad(1.0))
    w2 = LaserSAMConfig(pose_margin_sigmas=2.0).with_pose_uncertainty(0.2, 1.0)
    assert w2.diff_threshold_m == pytest.approx(0.7) and w2.visibility.window_az == 6
    assert LaserSAMConfig(pose_margin_sigmas=0.0).with_pose_uncertainty(0.2, 1.0).diff_threshold_m \
        == 0.3
    base = LaserSAMConfig(method="3d_baseline")
    assert base.with_pose_uncertainty(0.2, 1.0) is base  # the baselines stay as published
    pix = LaserSAMConfig(prompts="pixel")
    assert pix.with_pose_uncertainty(0.2, 1.0) is pix


def test_covariance_widens_along_its_uncertain_direction_only():
    cfg = LaserSAMConfig()
    # isotropic: exactly with_pose_uncertainty's thresholds (0.2 m, 1 deg)
    iso = cfg.with_pose_covariance(np.diag([0.04, 0.04, np.deg2rad(1.0) ** 2]))
    ref = cfg.with_pose_uncertainty(0.2, 1.0)
    for name in ("diff_threshold_m", "cut_radius_m"):
        assert getattr(iso, name) == pytest.approx(getattr(ref, name))
    for name in ("surface_m", "rel_margin", "window_az"):
        assert getattr(iso.visibility, name) == pytest.approx(getattr(ref.visibility, name))
    rays = np.array([[5.0, 0.0, -1.0], [0.0, 5.0, 0.0], [3.0, 3.0, 0.0], [0.0, 0.0, -1.0]])
    r = np.linalg.norm(rays, axis=1)
    np.testing.assert_allclose(iso.visibility.margin(r, rays), ref.visibility.margin(r))
    # blind along x only (sigma 0.2 m): a ray along x gets 0.4 + 0.2 m, along y 0.4 m, at 45
    # deg 0.4 + 0.2 / sqrt(2) m, straight down the worst direction's 0.2 m
    ax = cfg.with_pose_covariance(np.diag([0.04, 0.0, 0.0]))
    assert ax.visibility.margin_m == 0.4 and ax.visibility.pose_cov_m2 == (0.04, 0.0, 0.0)
    np.testing.assert_allclose(ax.visibility.margin(r, rays),
                               [0.6, 0.4, 0.4 + 0.2 / np.sqrt(2), 0.6])
    np.testing.assert_allclose(ax.visibility.margin(np.array([20.0]), rays[1:2]), [1.0])  # rel
    assert ax.diff_threshold_m == pytest.approx(0.5)  # distances: the worst direction's
    assert ax.visibility.window_az == 2  # no yaw uncertainty: no wider azimuth window
    # k = 2 scales the covariance by 4
    k2 = LaserSAMConfig(pose_margin_sigmas=2.0).with_pose_covariance(np.diag([0.04, 0, 0]))
    np.testing.assert_allclose(k2.visibility.margin(r[:1], rays[:1]), [0.8])
    assert cfg.with_pose_covariance(np.zeros((3, 3))) is cfg
    with pytest.raises(LaserSAMError, match="positive semi-definite"):
        cfg.with_pose_covariance(np.diag([-0.1, 0.0, 0.0]))
    with pytest.raises(LaserSAMError, match=r"\(3, 3\)"):
        cfg.with_pose_covariance(np.eye(2))


def test_visibility_margin_widens_only_for_the_rays_along_the_blind_direction():
    from lasersam.visibility import visibility_evidence

    # the map has a wall 8 m ahead (x) and one 8 m to the left (y); live, both are 0.5 m
    # nearer (0.5 m > margin 0.4 m: short). Told sigma_x = 0.2 m, the ahead rays' margin is
    # 0.6 m (not short); the left ones' stays 0.4 m (still short). Told 0.2 m in every
    # direction, neither wall is short.
    g = np.arange(-1.0, 1.0, 0.05)
    zz = np.arange(-0.5, 0.5, 0.05)
    a, b = (m.ravel() for m in np.meshgrid(g, zz, indexing="ij"))

    def walls(d):
        return np.r_[np.c_[np.full(a.size, d), a, b], np.c_[a, np.full(a.size, d), b]]

    live, mp = walls(7.5), walls(8.0)
    ahead = np.arange(len(live)) < a.size
    cfg = LaserSAMConfig()
    plain = visibility_evidence(live, mp, cfg.visibility)
    assert plain.short.all()
    ax = cfg.with_pose_covariance(np.diag([0.04, 0.0, 0.0])).visibility
    vis = visibility_evidence(live, mp, ax)
    assert not vis.short[ahead].any() and vis.short[~ahead].all()
    iso = cfg.with_pose_uncertainty(0.2, 0.0).visibility
    assert not visibility_evidence(live, mp, iso).short.any()


def test_detect_takes_a_covariance_and_rejects_a_bad_one(forest, new_box):
    scene = forest.static.with_new(new_box)
    live = forest.live(scene, seed=3)
    cfg = LaserSAMConfig(self_check={"enabled": False})  # the told pose used as it is
    ls = LaserSAM(cfg)
    args = (forest.map, live, _misaligned(forest.T_cam_map), forest.T_cam_live)
    iso = ls.detect(*args, pose_sigma=(0.2, 1.0))
    cov = ls.detect(*args, pose_cov=np.diag([0.04, 0.04, np.deg2rad(1.0) ** 2]))
    np.testing.assert_array_equal(iso.changed, cov.changed)  # isotropic: the same tolerances
    assert iso.changed.sum() != ls.detect(*args).changed.sum()  # and they do widen
    assert ls.config == cfg  # restored after the call
    with pytest.raises(LaserSAMError, match="pose_cov"):
        ls.detect(*args, pose_cov=np.full((3, 3), np.nan))


def _misaligned(T_cam_map: np.ndarray) -> np.ndarray:
    """T_cam_map with the map moved 0.2 m sideways, 0.1 m up and 1 deg of yaw."""
    E = np.eye(4)
    E[:3, :3] = Rotation.from_euler("z", 1.0, degrees=True).as_matrix()
    E[:3, 3] = 0.05, 0.2, 0.1
    return T_cam_map @ E


def test_zero_sigma_is_bit_for_bit_and_config_restored(forest, new_box):
    scene = forest.static.with_new(new_box)
    live = forest.live(scene, seed=3)
    det = LaserSAM()
    a = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    b = det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live, pose_sigma=(0.0, 0.0))
    np.testing.assert_array_equal(a.changed, b.changed)
    det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live, pose_sigma=(0.3, 1.5))
    assert det.config == LaserSAMConfig()  # the call's widened config is not kept
    with pytest.raises(LaserSAMError, match="pose_sigma"):
        det.detect(forest.map, live, forest.T_cam_map, forest.T_cam_live, pose_sigma=(-1, 0))


NO_SELF_CHECK = LaserSAMConfig(self_check={"enabled": False})


def test_told_uncertainty_reports_fewer_static_points(forest, new_box):
    scene = forest.static.with_new(new_box)
    live = forest.live(scene, seed=3)
    truth = scene.changed_mask(live)
    T = _misaligned(forest.T_cam_map)
    blind = LaserSAM(NO_SELF_CHECK).detect(forest.map, live, T, forest.T_cam_live)
    told = LaserSAM(NO_SELF_CHECK).detect(forest.map, live, T, forest.T_cam_live,
                                          pose_sigma=(0.2, 1.0))
    m_blind = pointwise_metrics(blind.changed, truth, blind.in_view)
    m_told = pointwise_metrics(told.changed, truth, told.in_view)
    # fewer static points reported; on this one scene the wider tolerances also cost recall
    # (FN 40 -> 134), which the pose-error sweep over four scenarios more than makes up for
    assert m_told["fp"] < m_blind["fp"] and m_told["precision"] > m_blind["precision"]
    assert m_told["tp"] > 0.5 * m_blind["tp"], (m_blind, m_told)


def test_self_check_corrects_what_it_is_not_told(forest, new_box):
    """Nothing told, the misaligned map: the self-check registers the scan and the detector
    scores about as it does on the true pose; without it the static scene floods in."""
    scene = forest.static.with_new(new_box)
    live = forest.live(scene, seed=3)
    truth = scene.changed_mask(live)
    T = _misaligned(forest.T_cam_map)
    true = LaserSAM().detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    off = LaserSAM(NO_SELF_CHECK).detect(forest.map, live, T, forest.T_cam_live)
    fixed = LaserSAM().detect(forest.map, live, T, forest.T_cam_live)
    m_true, m_off, m_fixed = (pointwise_metrics(d.changed, truth, d.in_view)
                              for d in (true, off, fixed))
    assert off.alignment is None and fixed.alignment.applied
    # it undid the 0.2 m / 1 deg error it was handed (the live scan's own error is 0.02 m)
    assert 0.15 < fixed.alignment.correction_m < 0.3 and fixed.alignment.correction_deg > 0.7
    assert m_off["fp"] > 100 and m_off["iou"] < 0.8, m_off  # 165 static points, IoU 0.72
    assert m_fixed["fp"] <= m_true["fp"] + 5 and m_fixed["iou"] >= m_true["iou"] - 0.02, \
        (m_true, m_fixed)
    # told a sigma too, an accepted alignment supersedes it: the same answer
    told = LaserSAM().detect(forest.map, live, T, forest.T_cam_live, pose_sigma=(0.2, 1.0))
    np.testing.assert_array_equal(told.changed, fixed.changed)
