"""The localization's pose covariance, by hand: the inverse Hessian scaled by the residuals, turned
into the world's (x, y, yaw), the odometry's growing variance along blind directions, NEES."""

import numpy as np
import pytest

from sim.robot.covariance import (
    REGISTRATION_INFLATION,
    PoseCovariance,
    effective_samples,
    isotropic_sigma,
    nees,
    nees_bounds,
    planar_error,
    planar_jacobian,
    planar_lift,
    registration_covariance,
    residual_variance,
    sensor_covariance,
)
from sim.robot.degeneracy import analyze
from sim.robot.localization import Odometry
from sim.robot.pose import pose2d_to_matrix
from sim.robot.registration import Localizer

# [rx, ry, rz, tx, ty, tz]; N = 102 inliers, cost 75: s^2 = 2 * 75 / (3 * 102 - 6) = 0.5
H_DIAG = np.diag([4e4, 4e4, 2e4, 200.0, 50.0, 1e3])
N, COST = 102, 75.0
# s^2 / H: x 0.5 / 200, y 0.5 / 50, yaw 0.5 / 2e4
PX, PY, PYAW = 0.0025, 0.01, 2.5e-5
RAW = {"inflation": 1.0}  # the uncalibrated covariance


def test_residual_variance_is_twice_the_cost_over_3n_minus_6():
    assert residual_variance(COST, N) == pytest.approx(0.5)
    assert residual_variance(150.0, 52) == pytest.approx(2.0)


def test_diagonal_hessian_gives_its_scaled_inverse():
    P = registration_covariance(H_DIAG, COST, N, np.eye(4), np.eye(4), **RAW)
    np.testing.assert_allclose(P, np.diag([PX, PY, PYAW]), rtol=1e-9, atol=1e-15)
    P2 = registration_covariance(H_DIAG, COST, N, np.eye(4), np.eye(4), inflation=4.0)
    np.testing.assert_allclose(P2, 4.0 * P, rtol=1e-12)
    # the default is calibrated: REGISTRATION_INFLATION times the raw one
    P3 = registration_covariance(H_DIAG, COST, N, np.eye(4), np.eye(4))
    np.testing.assert_allclose(P3, REGISTRATION_INFLATION * P, rtol=1e-12)
    # a floor (2 cm, 0.01 rad) adds its variances where the scan constrains the pose
    P4 = registration_covariance(H_DIAG, COST, N, np.eye(4), np.eye(4), floor=(0.02, 0.01), **RAW)
    np.testing.assert_allclose(P4, np.diag([PX + 4e-4, PY + 4e-4, PYAW + 1e-4]), rtol=1e-9)


def test_rotated_to_the_world_by_the_estimates_yaw():
    # 90 deg: the sensor's x is the world's y
    P = registration_covariance(H_DIAG, COST, N, pose2d_to_matrix(3.0, 4.0, np.pi / 2), np.eye(4),
                                **RAW)
    np.testing.assert_allclose(P, np.diag([PY, PX, PYAW]), atol=1e-12)
    # 30 deg: R diag(a, b) R^T with c = sqrt(3)/2, s = 1/2
    P = registration_covariance(H_DIAG, COST, N, pose2d_to_matrix(0.0, 0.0, np.pi / 6), np.eye(4),
                                **RAW)
    assert P[0, 0] == pytest.approx(0.004375)  # a c^2 + b s^2
    assert P[1, 1] == pytest.approx(0.008125)  # a s^2 + b c^2
    assert P[0, 1] == pytest.approx(-0.0075 * np.sqrt(3) / 4)  # (a - b) c s
    assert P[2, 2] == pytest.approx(PYAW) and P[0, 2] == pytest.approx(0.0, abs=1e-15)


def test_the_mount_lever_turns_sensor_yaw_into_vehicle_sideways_motion():
    # sensor 1 m ahead of the vehicle: turning the sensor by rz swings the vehicle by -rz in y
    T_vs = np.eye(4)
    T_vs[0, 3] = 1.0
    P = registration_covariance(H_DIAG, COST, N, np.eye(4), T_vs, **RAW)
    assert P[1, 1] == pytest.approx(PY + PYAW)
    assert P[1, 2] == pytest.approx(-PYAW)
    assert P[0, 0] == pytest.approx(PX)
    J = planar_jacobian(pose2d_to_matrix(1.0, 2.0, 0.7), T_vs)
    np.testing.assert_allclose(J @ planar_lift(pose2d_to_matrix(1.0, 2.0, 0.7), T_vs), np.eye(3),
                               atol=1e-12)


def test_a_blind_direction_gets_the_priors_variance():
    # tx blind (0 information), the rest well seen; rotation at the 10 m lever: 1e6/100/100 = 100
    H = np.diag([1e6, 1e6, 1e6, 0.0, 1e3, 1e3])
    deg = analyze(H, 100)
    assert deg.dims == 1
    prior = np.diag([0.04, 0.09, 1e-4])
    s2 = residual_variance(COST, 100)
    P = registration_covariance(H, COST, 100, np.eye(4), np.eye(4), blind=deg.degenerate,
                                degeneracy=deg, P_prior=prior, **RAW)
    np.testing.assert_allclose(P, np.diag([0.04, s2 / 1e3, s2 / 1e6]), rtol=1e-9, atol=1e-15)
    # the vehicle turned 90 deg: the sensor's blind x is the world's y, the prior's 0.09 there
    P = registration_covariance(H, COST, 100, pose2d_to_matrix(0, 0, np.pi / 2), np.eye(4),
                                blind=deg.degenerate, degeneracy=deg, P_prior=prior, **RAW)
    np.testing.assert_allclose(P, np.diag([s2 / 1e3, 0.09, s2 / 1e6]), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="P_prior"):
        registration_covariance(H, COST, 100, np.eye(4), np.eye(4), blind=deg.degenerate)


def test_odometry_variance_grows_with_distance_until_a_scan_constrains_it():
    odo = Odometry(np.random.default_rng(0))  # 0.02 per m, 0.05 per rad, 0.002 rad per m
    cov = PoseCovariance(odo, np.eye(4), **RAW)
    T0, T1, T2 = (pose2d_to_matrix(x, 0.0, 0.0) for x in (0.0, 1.0, 2.0))
    cov.predict(T0, T1)  # (0.02 m)^2 in x and y, (0.002 rad)^2 in yaw
    np.testing.assert_allclose(cov.P, np.diag([4e-4, 4e-4, 4e-6]), atol=1e-15)
    cov.predict(T1, T2)  # the yaw's variance reaches y over the 1 m lever
    np.testing.assert_allclose(cov.P, [[8e-4, 0, 0], [0, 8.04e-4, 4e-6], [0, 4e-6, 8e-6]],
                               atol=1e-15)
    H = np.diag([1e6, 1e6, 1e6, 0.0, 1e3, 1e3])  # x blind at T2
    res = _result(T2, H, remapped=True)
    P = cov.update(res)
    s2 = residual_variance(COST, 100)
    np.testing.assert_allclose(P, np.diag([8e-4, s2 / 1e3, s2 / 1e6]), rtol=1e-9, atol=1e-15)
    cov.predict(T2, pose2d_to_matrix(3.0, 0.0, 0.0))  # x goes on growing from the odometry's
    assert cov.P[0, 0] == pytest.approx(12e-4)
    assert cov.P[1, 1] == pytest.approx(s2 / 1e3 + 4e-4 + s2 / 1e6)
    # a rejected registration keeps the prior; a peer's (no Hessian) is unknown
    before = cov.P.copy()
    np.testing.assert_array_equal(cov.update(_result(T2, H, fallback=True)), before)
    assert cov.update(_result(T2, None)) is None
    np.testing.assert_array_equal(cov.P, before)


def _result(T, H, *, remapped=False, fallback=False):
    from sim.robot.registration import LocalizationResult

    deg = None if H is None else analyze(H, 100)
    return LocalizationResult(T, 0, True, fallback, 1.0, 0.0, 3, 1.0,
                              0.0 if deg is None else deg.health,
                              0 if deg is None else deg.dims, remapped, H, COST, 100, deg)


def test_nees_and_its_chi_square_bounds_by_hand():
    assert nees([0.1, -0.2, 0.01], np.diag([0.01, 0.04, 1e-4])) == pytest.approx(3.0)
    assert nees([1.0, 1.0], [[2.0, 1.0], [1.0, 2.0]]) == pytest.approx(2.0 / 3.0)
    assert np.isnan(nees([1.0, 0.0, 0.0], np.zeros((3, 3))))
    lo, hi = nees_bounds(1)  # chi-square, 3 dof: 2.5 % and 97.5 % points (tables)
    assert (lo, hi) == (pytest.approx(0.2158, abs=1e-4), pytest.approx(9.3484, abs=1e-4))
    lo, hi = nees_bounds(60)  # chi2(180) / 60: tighter around 3
    assert 2.3 < lo < 3.0 < hi < 3.7


def test_planar_error_wraps_yaw_and_isotropic_sigma_takes_the_worst_direction():
    e = planar_error(pose2d_to_matrix(1.0, 2.0, np.deg2rad(179)),
                     pose2d_to_matrix(0.5, 2.5, np.deg2rad(-179)))
    np.testing.assert_allclose(e, [0.5, -0.5, np.deg2rad(-2.0)], atol=1e-12)
    sm, sd = isotropic_sigma(np.diag([0.01, 0.04, np.deg2rad(2.0) ** 2]))
    assert (sm, sd) == (pytest.approx(0.2), pytest.approx(2.0))


def test_effective_samples_of_independent_and_of_ar1_series():
    rng = np.random.default_rng(0)
    n = 20000
    assert effective_samples(rng.normal(size=n)) == pytest.approx(n, rel=0.1)
    # AR(1) with phi = 0.8: tau = (1 + phi) / (1 - phi) = 9
    e = rng.normal(size=n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = 0.8 * x[i - 1] + e[i]
    assert effective_samples(x) == pytest.approx(n / 9, rel=0.15)
    assert effective_samples([1.0, 2.0, 3.0]) == 3.0  # too short to tell
    assert effective_samples(np.full(50, 2.0)) == 50.0  # constant: nothing to correlate
    # anticorrelated: never more than the count
    assert effective_samples(np.tile([1.0, -1.0], 50)) <= 100.0


def test_sensor_covariance_turns_into_the_sensor_frame_and_adds_the_mount_lever():
    # heading 90 deg, sensor on the vehicle origin: world x is the sensor's -y, world y its x
    T_wv = pose2d_to_matrix(3.0, 4.0, np.pi / 2)
    P = np.diag([0.01, 0.04, 0.0])
    np.testing.assert_allclose(sensor_covariance(P, T_wv, np.eye(4)),
                               np.diag([0.04, 0.01, 0.0]), atol=1e-15)
    # heading 0, sensor 1 m ahead of the origin: a yaw error v moves it along y by the same
    # angle (1 m lever): y and yaw fully correlated
    T_vs = np.eye(4)
    T_vs[0, 3] = 1.0
    v = np.deg2rad(1.0) ** 2
    np.testing.assert_allclose(sensor_covariance(np.diag([0.0, 0.0, v]), np.eye(4), T_vs),
                               [[0, 0, 0], [0, v, v], [0, v, v]], atol=1e-15)


def _plane_and_wall(rng: np.random.Generator) -> np.ndarray:
    """Ground z = 0 over 40 x 40 m and a wall y = 3 m along x (metres): x is blind."""
    ground = np.c_[rng.uniform(-20, 20, (4000, 2)), rng.normal(0, 0.005, 4000)]
    wall = np.c_[rng.uniform(-20, 20, 2000), 3.0 + rng.normal(0, 0.005, 2000),
                 rng.uniform(0, 2, 2000)]
    return np.vstack([ground, wall])


def test_real_gicp_covariance_keeps_the_prior_along_the_corridor():
    rng = np.random.default_rng(2)
    world = _plane_and_wall(rng)
    loc = Localizer(np.eye(4)[None], lambda k: world, np.eye(4))
    truth = pose2d_to_matrix(1.0, 0.0, 0.0)
    scan = (np.linalg.inv(truth) @ np.c_[_plane_and_wall(rng), np.ones(6000)].T).T[:, :3]
    res = loc.localize(scan, pose2d_to_matrix(1.2, 0.1, 0.01))
    assert res.remapped and res.H is not None and res.num_inliers > 100 and res.cost > 0
    prior = np.diag([0.04, 0.04, 1e-4])
    cov = PoseCovariance(Odometry(rng), np.eye(4), P0=prior)
    P = cov.update(res)
    assert P[0, 0] == pytest.approx(0.04, rel=1e-3)  # x: the odometry's
    assert 0 < P[1, 1] < 1e-3 and 0 < P[2, 2] < 1e-5  # y and yaw: the scan's, far tighter
    assert np.all(np.linalg.eigvalsh(P) > 0)
