from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from lasersam import PointCloud, T_cam_vehicle
from lasersam.synthetic import (
    Box,
    Cylinder,
    SyntheticScene,
    camera_poses,
    forest_scene,
    perturb_pose,
    sensor_pose,
    teach_map,
)


@dataclass
class Scene:
    map: PointCloud
    T_cam_map: np.ndarray
    T_cam_live: np.ndarray
    static: SyntheticScene
    rng_seed: int

    def live(self, scene: SyntheticScene, seed: int) -> PointCloud:
        rng = np.random.default_rng(seed)
        T = perturb_pose(sensor_pose(2.0, 0.0), rng, 0.02, 0.15)  # localisation error
        return scene.scan(T, rng, beams=128, columns=1024)


@pytest.fixture(scope="session")
def forest() -> Scene:
    rng = np.random.default_rng(7)
    scene = forest_scene(rng, n_trees=25)
    m = teach_map(scene, [sensor_pose(x, 0.0) for x in (0.0, 3.0, 6.0)], rng, beams=128,
                  columns=1024)
    T_cam_map, T_cam_live = camera_poses(sensor_pose(2.0, 0.0), T_cam_vehicle())
    return Scene(m, T_cam_map, T_cam_live, scene, 7)


@pytest.fixture(scope="session")
def new_box() -> Box:
    return Box((8.0, -0.5, 0.0), (8.6, 0.5, 0.8), 100, 70.0)


@pytest.fixture(scope="session")
def person() -> Cylinder:
    return Cylinder(11.0, 1.2, 0.25, 1.8, 101, 50.0)

