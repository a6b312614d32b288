import numpy as np
import pytest

from sim.robot.localization import (
    LocalizationError,
    Localizer,
    Odometry,
    matrix_to_pose2d,
    pose2d_to_matrix,
)


def _scene(rng: np.random.Generator) -> np.ndarray:
    """Structured points in the world frame: ground, two walls, 20 poles (metres)."""
    ground = np.c_[rng.uniform(-25, 25, (30000, 2)), rng.normal(0, 0.005, 30000)]
    wall_a = np.c_[rng.uniform(-25, 25, 8000), np.full(8000, 7.0), rng.uniform(0, 3, 8000)]
    wall_b = np.c_[np.full(8000, 18.0), rng.uniform(-7, 7, 8000), rng.uniform(0, 3, 8000)]
    poles = []
    for c in rng.uniform(-20, 15, (20, 2)):
        th, z = rng.uniform(0, 2 * np.pi, 400), rng.uniform(0, 4, 400)
        poles.append(np.c_[c[0] + 0.2 * np.cos(th), c[1] + 0.2 * np.sin(th), z])
    return np.vstack([ground, wall_a, wall_b, *poles])


def _transform(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return xyz @ T[:3, :3].T + T[:3, 3]


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(3)
    world = _scene(rng)
    T_world_vertex = pose2d_to_matrix(1.0, 0.5, 0.2)
    submap = _transform(np.linalg.inv(T_world_vertex), world).astype(np.float32)
    T_vs = np.eye(4)
    T_vs[2, 3] = 0.843
    loc = Localizer(T_world_vertex[None], lambda k: submap, T_vs)
    return world, loc, T_vs


def test_recovers_known_rigid_transform(setup):
    world, loc, T_vs = setup
    truth = pose2d_to_matrix(2.0, 0.3, 0.25)
    # live scan: the same scene seen from the true sensor pose (fresh noise, different sampling)
    rng = np.random.default_rng(7)
    pts = world[rng.permutation(len(world))[:40000]] + rng.normal(0, 0.01, (40000, 3))
    scan = _transform(np.linalg.inv(truth @ T_vs), pts)
    prior = truth @ pose2d_to_matrix(0.3, -0.2, np.deg2rad(3.0))
    res = loc.localize(scan, prior)
    assert not res.fallback and res.converged
    x, y, yaw = matrix_to_pose2d(res.T_world_vehicle)
    assert x == pytest.approx(2.0, abs=0.03)
    assert y == pytest.approx(0.3, abs=0.03)
    assert yaw == pytest.approx(0.25, abs=np.deg2rad(0.3))
    assert res.correction_m == pytest.approx(np.hypot(0.3, 0.2), abs=0.05)


def test_rejects_garbage_and_keeps_prior(setup):
    _, loc, _ = setup
    prior = pose2d_to_matrix(2.0, 0.3, 0.25)
    too_few = np.zeros((10, 3))
    res = loc.localize(too_few, prior)
    assert res.fallback
    np.testing.assert_array_equal(res.T_world_vehicle, prior)


def test_bad_input_is_clear(setup):
    _, loc, _ = setup
    with pytest.raises(LocalizationError, match="NaN"):
        loc.localize(np.full((100, 3), np.nan), np.eye(4))
    with pytest.raises(LocalizationError, match=r"\(N, 3\)"):
        loc.localize(np.zeros((100, 2)), np.eye(4))
    with pytest.raises(LocalizationError, match="T_world_vehicle_prior"):
        loc.localize(np.zeros((100, 3)), np.eye(3))
    with pytest.raises(LocalizationError, match="registration_type"):
        Localizer(np.eye(4)[None], lambda k: np.zeros((100, 3)), np.eye(4), registration_type="X")


def test_odometry_without_noise_integrates_exactly():
    odo = Odometry(np.random.default_rng(0), trans_noise=0, yaw_noise=0, yaw_drift_rad_per_m=0)
    a, b = pose2d_to_matrix(0, 0, 0), pose2d_to_matrix(1.0, 0.0, np.pi / 2)
    est = pose2d_to_matrix(10.0, 5.0, np.pi / 2)  # estimate offset and rotated by 90 deg
    x, y, yaw = matrix_to_pose2d(odo.predict(est, a, b))
    # 1 m forward in the estimate's frame (facing +y), then a quarter turn
    assert (x, y, yaw) == pytest.approx((10.0, 6.0, np.pi), abs=1e-9)


def test_nearest_vertex_prefers_local_search():
    # a route that comes back near itself: vertex 0 at origin, vertex 20 at (0, 0.5)
    poses = np.stack([pose2d_to_matrix(float(i), 0, 0) for i in range(11)]
                     + [pose2d_to_matrix(10.0 - i, 0.5, np.pi) for i in range(1, 11)])
    loc = Localizer(poses, lambda k: np.zeros((100, 3)), np.eye(4))
    assert loc.nearest_vertex((0.1, 0.0)) == 0
    assert loc.nearest_vertex((0.4, 0.4)) == 0  # global nearest would be vertex 20
    # hysteresis: vertex 2 is 2 m nearer than 0 -> switch; then 3 is only 0.8 m nearer -> keep 2
    assert loc.nearest_vertex((2.2, 0.0)) == 2
    assert loc.nearest_vertex((2.9, 0.0)) == 2
    assert loc.nearest_vertex((3.6, 0.0)) == 4
