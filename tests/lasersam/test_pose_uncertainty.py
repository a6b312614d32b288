"""Tolerances that widen with the live pose's uncertainty (``detect(pose_sigma=...)``)."""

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
