"""Repeat localization: one class per mode behind one small interface, and the odometry.

Modes (``[localization] mode``):

- ``"icp"`` (:class:`IcpLocalization`): GICP of the deskewed scan against the nearest teach
  submap (:class:`~sim.robot.registration.Localizer`), from the odometry prior; the scan's
  motion for deskewing comes from the estimate.
- ``"kiss_icp"``, ``"genz_icp"``: :class:`IcpLocalization` with a peer's registration in place
  of GICP (:class:`~sim.robot.peers.PeerLocalizer`; the ``peers`` extra).
- ``"truth"`` (:class:`TruthLocalization`): an oracle that reports the true pose.
- ``"truth_noisy"`` (:class:`NoisyTruthLocalization`): the true pose plus white noise per frame.

The oracles and the wheel odometry are sensor models: the loop hands them a reader of the
simulator's true vehicle pose (``true_pose``), as it hands the LiDAR the world. Everything
else on the robot sees only their outputs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from sim.config import LocalizationConfig
from sim.robot.covariance import PoseCovariance
from sim.robot.pose import pose2d_to_matrix
from sim.robot.preprocess import deskew_to_end
from sim.robot.registration import LocalizationResult, Localizer

if TYPE_CHECKING:  # the robot reads scans; it need not import the LiDAR simulator (mujoco)
    from sim.sensors.lidar import Scan

PEER_MODES = ("kiss_icp", "genz_icp")  # registrations of other packages (sim.robot.peers)
PoseReader = Callable[[], np.ndarray]  # () -> (4, 4) float64 T_world_vehicle


@dataclass(frozen=True)
class PoseEstimate:
    """One localization.

    T_world_vehicle: (4, 4) float64 estimated vehicle pose. T_end_start: (4, 4) the sensor pose
    at the scan start in the end-of-scan sensor frame (the scan's motion, for deskewing).
    fallback: the registration was rejected and the prior kept. registration: the GICP result
    (``"icp"`` mode only). cov_xy_yaw: (3, 3) covariance of the estimate's world (x, y, yaw)
    [m^2, m rad, rad^2] (:mod:`sim.robot.covariance`: the registration's, the odometry's in
    blind directions); None where unknown (the oracles, the peers, no odometry model given).
    """

    T_world_vehicle: np.ndarray
    T_end_start: np.ndarray
    fallback: bool = False
    registration: LocalizationResult | None = None
    cov_xy_yaw: np.ndarray | None = None


class Localization(Protocol):
    """A localization mode: the pose at the end of a scan, from the scan and a prior."""

    def localize(self, scan: Scan, T_prior: np.ndarray) -> PoseEstimate:
        """Estimate ``T_world_vehicle`` at the end of ``scan`` from the odometry prior."""
        ...


def sensor_motion(T_start: np.ndarray, T_end: np.ndarray, T_vehicle_sensor: np.ndarray
                  ) -> np.ndarray:
    """(4, 4) sensor pose at ``T_start`` in the sensor frame at ``T_end`` (vehicle poses)."""
    return np.linalg.inv(T_end @ T_vehicle_sensor) @ (T_start @ T_vehicle_sensor)


class IcpLocalization:
    """GICP against the nearest teach submap, on a deskewed fixed-stride subset of the scan.

    Args:
        registration: the submap registration.
        T_start: (4, 4) the known start pose (the repeat starts localized).
        period: scan duration [s].
        odometry: the wheel odometry's noise model; given, the estimate carries its covariance
            (``covariance``, a :class:`~sim.robot.covariance.PoseCovariance` that whoever moves
            the estimate by odometry predicts: :class:`WheelOdometry` in the loop).
    """

    def __init__(self, registration: Localizer, T_start: np.ndarray, period: float,
                 odometry: Odometry | None = None) -> None:
        self.registration = registration
        self.period = float(period)
        self._T_scan_start = np.array(T_start, np.float64)
        self.covariance = (None if odometry is None
                           else PoseCovariance(odometry, registration.T_vehicle_sensor))

    def localize(self, scan: Scan, T_prior: np.ndarray) -> PoseEstimate:
        """Register the scan, deskewed with the motion from the last estimate to the prior."""
        reg = self.registration
        T_end_start = sensor_motion(self._T_scan_start, T_prior, reg.T_vehicle_sensor)
        stride = max(1, len(scan) // reg.max_source_points)
        xyz = deskew_to_end(scan.xyz[::stride], scan.time[::stride], scan.stamp, self.period,
                            T_end_start)
        res = reg.localize(xyz, T_prior)
        self._T_scan_start = res.T_world_vehicle.copy()
        cov = None if self.covariance is None else self.covariance.update(res)
        return PoseEstimate(res.T_world_vehicle, T_end_start, res.fallback, res, cov)


class TruthLocalization:
    """Oracle: the true pose; the scan's motion is the true motion.

    Args:
        true_pose: reader of the simulator's true ``T_world_vehicle``.
        T_vehicle_sensor: (4, 4) LiDAR mount pose on the vehicle.
    """

    def __init__(self, true_pose: PoseReader, T_vehicle_sensor: np.ndarray) -> None:
        self._true_pose = true_pose
        self.T_vehicle_sensor = np.asarray(T_vehicle_sensor, np.float64)
        self._T_scan_start = true_pose().copy()

    def _truth(self) -> tuple[np.ndarray, np.ndarray]:
        """The true pose now and the sensor's true motion since the last call."""
        T = self._true_pose()
        T_end_start = sensor_motion(self._T_scan_start, T, self.T_vehicle_sensor)
        self._T_scan_start = T.copy()
        return T, T_end_start

    def localize(self, scan: Scan, T_prior: np.ndarray) -> PoseEstimate:
        """The true pose (scan and prior unused)."""
        T, T_end_start = self._truth()
        return PoseEstimate(T.copy(), T_end_start)


class NoisyTruthLocalization(TruthLocalization):
    """The true pose composed with white planar noise, drawn per frame.

    Args:
        true_pose, T_vehicle_sensor: as :class:`TruthLocalization`.
        rng: the noise generator.
        noise_xy_m: standard deviation of x and y (vehicle frame) [m].
        noise_yaw_deg: standard deviation of the yaw [deg].
    """

    def __init__(self, true_pose: PoseReader, T_vehicle_sensor: np.ndarray,
                 rng: np.random.Generator, noise_xy_m: float, noise_yaw_deg: float) -> None:
        super().__init__(true_pose, T_vehicle_sensor)
        self.rng = rng
        self.noise_xy_m = float(noise_xy_m)
        self.noise_yaw_rad = float(np.deg2rad(noise_yaw_deg))

    def localize(self, scan: Scan, T_prior: np.ndarray) -> PoseEstimate:
        """The true pose with noise (scan and prior unused)."""
        T, T_end_start = self._truth()
        n = self.rng.normal(0.0, 1.0, 3)
        noise = pose2d_to_matrix(n[0] * self.noise_xy_m, n[1] * self.noise_xy_m,
                                 self.noise_yaw_rad * n[2])
        return PoseEstimate(T @ noise, T_end_start)


def make_registration(config: LocalizationConfig, vertex_poses: np.ndarray,
                      submap_xyz: Callable[[int], np.ndarray], T_vehicle_sensor: np.ndarray
                      ) -> Localizer:
    """The submap registration of ``config.mode`` (GICP; a peer's for the peer modes).

    Raises :class:`~sim.robot.peers.PeerUnavailable` when a peer's package is missing.
    """
    kwargs = {"voxel_m": config.voxel_m, "max_correspondence_m": config.max_correspondence_m}
    if config.mode in PEER_MODES:
        from sim.robot.peers import PeerLocalizer

        return PeerLocalizer(config.mode, vertex_poses, submap_xyz, T_vehicle_sensor, **kwargs)
    return Localizer(vertex_poses, submap_xyz, T_vehicle_sensor, degeneracy=config.degeneracy,
                     degenerate_below=config.degenerate_below, **kwargs)


def make_localization(
    config: LocalizationConfig,
    registration: Localizer,
    true_pose: PoseReader,
    period: float,
    rng: np.random.Generator,
    odometry: Odometry | None = None,
) -> Localization:
    """The localization of ``config.mode`` (``rng`` feeds the ``"truth_noisy"`` noise).

    ``odometry``: the wheel odometry's noise model, for the registration modes' covariance
    (:class:`IcpLocalization`).
    """
    T_vs = registration.T_vehicle_sensor
    if config.mode == "icp" or config.mode in PEER_MODES:
        return IcpLocalization(registration, true_pose(), period, odometry)
    if config.mode == "truth":
        return TruthLocalization(true_pose, T_vs)
    return NoisyTruthLocalization(true_pose, T_vs, rng, config.noise_xy_m, config.noise_yaw_deg)


class Odometry:
    """Wheel odometry: the true planar motion between two poses plus proportional noise.

    Noise per step: translation sigma = ``trans_noise`` x distance, yaw sigma =
    ``yaw_noise`` x |dyaw| + ``yaw_drift_rad_per_m`` x distance (skid steer slips in turns).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        trans_noise: float = 0.02,
        yaw_noise: float = 0.05,
        yaw_drift_rad_per_m: float = 0.002,
    ) -> None:
        self.rng = rng
        self.trans_noise = float(trans_noise)
        self.yaw_noise = float(yaw_noise)
        self.yaw_drift = float(yaw_drift_rad_per_m)

    def predict(
        self, T_world_vehicle_est: np.ndarray, T_truth_prev: np.ndarray, T_truth_now: np.ndarray
    ) -> np.ndarray:
        """Apply the noisy true increment ``inv(T_truth_prev) @ T_truth_now`` to the estimate."""
        delta = np.linalg.inv(T_truth_prev) @ T_truth_now
        dist = float(np.linalg.norm(delta[:2, 3]))
        dyaw = float(np.arctan2(delta[1, 0], delta[0, 0]))
        n_xy = self.rng.normal(0.0, 1.0, 2) * self.trans_noise * dist
        n_yaw = self.rng.normal(0.0, 1.0) * (self.yaw_noise * abs(dyaw) + self.yaw_drift * dist)
        noise = pose2d_to_matrix(n_xy[0], n_xy[1], n_yaw)
        return T_world_vehicle_est @ delta @ noise

    def step_covariance(self, delta: np.ndarray) -> np.ndarray:
        """(3, 3) covariance of the noise of one step ``delta`` (4, 4), in its end frame.

        Diagonal: ``(trans_noise d)^2`` in x and y, ``(yaw_noise |dyaw| + yaw_drift d)^2`` in yaw,
        with ``d`` and ``dyaw`` the step's planar distance and turn (the :meth:`predict` model).
        """
        dist = float(np.linalg.norm(delta[:2, 3]))
        dyaw = float(np.arctan2(delta[1, 0], delta[0, 0]))
        st, sy = self.trans_noise * dist, self.yaw_noise * abs(dyaw) + self.yaw_drift * dist
        return np.diag([st * st, st * st, sy * sy])


class WheelOdometry:
    """The simulated wheel-odometry sensor: dead-reckons an estimate over the true motion.

    Args:
        odometry: the noise model.
        true_pose: reader of the simulator's true ``T_world_vehicle``.

    ``covariance``: a :class:`~sim.robot.covariance.PoseCovariance` predicted with every step
    (the localization's, set by the loop); None: none.
    """

    def __init__(self, odometry: Odometry, true_pose: PoseReader) -> None:
        self.odometry = odometry
        self._true_pose = true_pose
        self._T_last = true_pose()
        self.covariance: PoseCovariance | None = None

    def propagate(self, T_world_vehicle_est: np.ndarray) -> np.ndarray:
        """The estimate moved by the (noisy) motion since the previous call."""
        T_now = self._true_pose()
        T = self.odometry.predict(T_world_vehicle_est, self._T_last, T_now)
        self._T_last = T_now
        if self.covariance is not None:
            self.covariance.predict(T_world_vehicle_est, T)
        return T
