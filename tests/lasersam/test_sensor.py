"""Tolerances from the beam pattern (:mod:`lasersam.sensor`) and the surface test."""

import math

import numpy as np
import pytest

from lasersam import LaserSAM, LaserSAMConfig, T_cam_vehicle, pointwise_metrics
from lasersam.sensor import BeamPattern, sensor_tolerances
from lasersam.synthetic import Box, camera_poses, forest_scene, sensor_pose, teach_map

OS1_128 = BeamPattern.uniform(128, -22.5, 22.5, 1024)
VLP_16 = BeamPattern.uniform(16, -15.0, 15.0, 1800)


def test_steps_hand_computed():
    assert OS1_128.elevation_step_deg == pytest.approx(45 / 127)
    assert VLP_16.elevation_step_deg == pytest.approx(2.0)
    assert VLP_16.azimuth_step_deg == pytest.approx(0.2)
    odd = BeamPattern(elevations_deg=[3.0, -1.0, 0.0, 1.0, 10.0], columns=512)
    assert odd.elevation_step_deg == pytest.approx(1.5)  # gaps 1, 1, 2, 7: the median
    assert BeamPattern(elevations_deg=[0.0], columns=512).elevation_step_deg == \
        pytest.approx(45 / 127)


def test_the_reference_sensor_keeps_the_config():
    cfg = LaserSAMConfig()
    assert sensor_tolerances(cfg, None) is cfg
    assert sensor_tolerances(cfg, OS1_128) is cfg
    assert sensor_tolerances(cfg, OS1_128.model_copy(update={"columns": 512})) is cfg
    assert sensor_tolerances(cfg, OS1_128.model_copy(update={"columns": 2048})) is cfg
    assert LaserSAMConfig(sensor=OS1_128).for_sensor().diff_threshold_m == 0.3


def test_a_16_beam_sensor_hand_computed():
    c = LaserSAMConfig(sensor=VLP_16).for_sensor()
    re_ = 2.0 / (45 / 127)  # 5.64 times the OS1-128's elevation step; azimuth finer: 1
    assert c.min_cluster_points == max(3, round(5 / re_)) == 3
    gap = 15.0 * math.radians(2.0)  # between two rings at 15 m: 0.524 m
    assert c.cluster_radius_m == pytest.approx(gap)
    assert c.cut_radius_m == pytest.approx(gap / 2)
    assert c.surface_radius_m == pytest.approx(30.0 * math.radians(2.0))
    assert c.visibility.window_el == 1  # as set: the surface test takes the points between rings
    assert c.visibility.window_az == 2  # as set (0.1 deg each side needs 1)
    assert c.diff_threshold_m == 0.3 and c.visibility.margin_m == 0.4  # 2 cm noise: as set


def test_a_noisy_sensor_widens_the_range_tolerances_only():
    noisy = OS1_128.model_copy(update={"range_noise_m": 0.05})
    c = sensor_tolerances(LaserSAMConfig(), noisy)
    assert c.diff_threshold_m == pytest.approx(0.75) and c.visibility.margin_m == pytest.approx(1.0)
    assert c.visibility.surface_m == pytest.approx(0.3)
    assert c.min_cluster_points == 5 and c.cluster_radius_m == 0.5


def test_never_tighter_than_the_config():
    loose = LaserSAMConfig(min_cluster_points=2, cluster_radius_m=1.5, diff_threshold_m=0.8)
    c = sensor_tolerances(loose, VLP_16)
    assert c.min_cluster_points == 2 and c.cluster_radius_m == 1.5 and c.diff_threshold_m == 0.8


@pytest.fixture(scope="module")
def sparse_forest():
    """A 16-beam LiDAR's map (four teach scans 1.2 m apart) and a scan between two of them."""
    rng = np.random.default_rng(3)
    scene = forest_scene(rng, n_trees=25)
    kw = dict(beams=16, columns=1800, vfov_deg=(-15.0, 15.0))
    m = teach_map(scene, [sensor_pose(x, 0.0) for x in (0.0, 1.2, 2.4, 3.6)], rng, **kw)
    box = Box((9.0, -0.6, 0.0), (9.6, 0.6, 1.0), 150, 70.0)
    live_scene = scene.with_new(box)
    T = sensor_pose(1.8, 0.0)
    live = live_scene.scan(T, np.random.default_rng(4), **kw)
    T_cam_map, T_cam_live = camera_poses(T, T_cam_vehicle())
    return m, live, live_scene.changed_mask(live), T_cam_map, T_cam_live


def test_surface_test_keeps_a_sparse_ground_unchanged(sparse_forest):
    m, live, truth, T_cam_map, T_cam_live = sparse_forest
    cfg = LaserSAMConfig(sensor=VLP_16)
    off = LaserSAM(cfg.model_copy(update={"surface_radius_m": 0.0})).detect(
        m, live, T_cam_map, T_cam_live)
    on = LaserSAM(cfg).detect(m, live, T_cam_map, T_cam_live)
    m_off = pointwise_metrics(off.changed, truth, off.in_view)
    m_on = pointwise_metrics(on.changed, truth, on.in_view)
    # the rings between the taught ones are off every map point by more than 0.3 m
    assert m_off["fp"] > 50, m_off
    assert m_on["fp"] < 0.2 * m_off["fp"] and m_on["recall"] >= 0.8, (m_off, m_on)
