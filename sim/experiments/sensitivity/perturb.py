"""The perturbations of a sensitivity sweep: pose error, ICP localization, intensity noise.

Each draw has its own generator, seeded from (seed, scenario name, frame or vertex, purpose):
never from the order in which points or frames run, so a point gives the same numbers alone,
in a pool or on a rerun, and every method of a frame gets the same perturbed inputs. The error
draws are standard normals scaled by the axis value, so the directions are shared across the
values of an axis (common random numbers: the curves differ by the size only).
"""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from lasersam.types import PointCloud
from sim.experiments.table1.frames import EvalFrame
from sim.robot.covariance import result_covariance, sensor_covariance

if TYPE_CHECKING:
    from sim.robot.registration import Localizer

#: yaw sigma per metre of translation sigma [deg/m] (0.2 m -> 1 deg, as in issue 23's probe)
YAW_DEG_PER_M = 5.0
#: roll and pitch sigma per metre of translation sigma [deg/m] (small: 0.2 m -> 0.2 deg)
TILT_DEG_PER_M = 1.0
#: the ICP prior: truth plus an error of this sigma [m] (odometry drift between scans)
ICP_PRIOR_SIGMA_M = 0.1
#: that prior's planar (x, y, yaw) covariance, the odometry's own figure (the prior's, not the
#: registration's error): the ICP covariance keeps it along blind directions
ICP_PRIOR_COV = np.diag([ICP_PRIOR_SIGMA_M**2, ICP_PRIOR_SIGMA_M**2,
                         np.deg2rad(YAW_DEG_PER_M * ICP_PRIOR_SIGMA_M) ** 2])

_POSE, _LIVE_INTENSITY, _MAP_INTENSITY, _ICP_PRIOR = 1, 2, 3, 4  # purposes of the generators


def draw_rng(seed: int, scenario: str, index: int, purpose: int) -> np.random.Generator:
    """The generator of one draw: keyed by seed, scenario name, frame/vertex index, purpose."""
    return np.random.default_rng([int(seed), zlib.crc32(scenario.encode()), int(index),
                                  int(purpose)])


def pose_error(sigma_m: float, rng: np.random.Generator) -> np.ndarray:
    """(4,4) error transform, vehicle frame: ``T_est = T_true @ E``.

    Translation ~ N(0, diag(s, s, s/2)) [m]; yaw ~ N(0, YAW_DEG_PER_M s) [deg]; roll and pitch
    ~ N(0, TILT_DEG_PER_M s) [deg]. Six standard normals are drawn whatever ``sigma_m``, so
    ``sigma_m = 0`` gives the identity exactly and a given ``rng`` state gives errors
    proportional to ``sigma_m``.
    """
    z = rng.standard_normal(6)
    s = float(sigma_m)
    E = np.eye(4)
    E[:3, 3] = z[:3] * np.array([s, s, 0.5 * s])
    rpy = np.deg2rad(z[3:] * np.array([TILT_DEG_PER_M, TILT_DEG_PER_M, YAW_DEG_PER_M]) * s)
    E[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    return E


def noisy_intensity(intensity: np.ndarray, a: float, high: float,
                    rng: np.random.Generator) -> np.ndarray:
    """(N,) float32 ``(1 - a) I + a U``, U ~ uniform[0, high] per point; a = 1: noise only."""
    u = rng.uniform(0.0, float(high), len(intensity))
    return ((1.0 - a) * np.asarray(intensity, np.float64) + a * u).astype(np.float32)


def pose_difference(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Translation [m] and rotation angle [deg] of ``inv(T_a) @ T_b``."""
    d = np.linalg.inv(T_a) @ T_b
    ang = np.arccos(np.clip((np.trace(d[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
    return float(np.linalg.norm(d[:3, 3])), float(np.rad2deg(ang))


class SweepPerturbation:
    """A :class:`~sim.experiments.table1.evaluator.FramePerturbation` for one sweep point.

    Args:
        seed: the evaluation's seed; scenario: the scenario name (both key every draw).
        pose: ``"0"`` (truth), a sigma [m] as text, or ``"icp"``.
        intensity_noise: blend ``a`` in [0, 1] (map and live intensities, drawn separately).
        intensity_max: top of the uniform noise (the LiDAR's intensity saturation).
        localizer: a :class:`~sim.robot.registration.Localizer` on the teach (for ``"icp"``).
        oracle: tell LaserSAM the injected sigma (``--pose-oracle``).
        pose_uncertainty: the scenario's ``[perception] pose_uncertainty``; ``"localization"``
            tells LaserSAM the ICP estimate's own covariance (``"icp"`` only,
            :mod:`sim.robot.covariance`, as the loop does).

    ``errors`` collects (translation [m], rotation [deg]) of the pose handed to the detectors
    against the truth, one per frame.
    """

    def __init__(self, seed: int, scenario: str, pose: str, intensity_noise: float,
                 intensity_max: float, localizer: Localizer | None = None,
                 oracle: bool = False, pose_uncertainty: str = "none") -> None:
        if pose == "icp" and localizer is None:
            raise ValueError("pose 'icp' needs a localizer")
        self.seed, self.scenario, self.pose = int(seed), scenario, pose
        self.a, self.intensity_max = float(intensity_noise), float(intensity_max)
        self.localizer = localizer
        self.oracle = bool(oracle)
        self.pose_uncertainty = pose_uncertainty
        self._icp_cov: np.ndarray | None = None  # the last ICP estimate's, sensor frame
        self.errors: list[tuple[float, float]] = []
        self.icp_fallbacks = 0

    def told(self) -> dict[str, object]:
        """What LaserSAM is told of the pose's uncertainty: ``detect``'s keyword arguments.

        Nothing (``{}``) by default, as in the loop. With ``oracle`` (``--pose-oracle``) the
        very sigma the sweep injected, which no robot has: ``{"pose_sigma": (sigma [m], yaw
        [deg])}`` (none at 0). For ICP with ``pose_uncertainty = "localization"``, the last
        frame's estimated covariance in the sensor's frame (``{"pose_cov": (3, 3)}``,
        :func:`~sim.robot.covariance.sensor_covariance`); nothing for the truth.
        """
        if self.pose == "icp":
            return {} if self._icp_cov is None else {"pose_cov": self._icp_cov}
        if not self.oracle or float(self.pose) == 0.0:
            return {}
        return {"pose_sigma": (float(self.pose), YAW_DEG_PER_M * float(self.pose))}

    def map_cloud(self, vertex: int, cloud: PointCloud) -> PointCloud:
        """The submap with noisy intensities (drawn per vertex), or as is."""
        if self.a == 0.0:
            return cloud
        rng = draw_rng(self.seed, self.scenario, vertex, _MAP_INTENSITY)
        return PointCloud(cloud.xyz, noisy_intensity(cloud.intensity, self.a,
                                                     self.intensity_max, rng))

    def live_cloud(self, frame: EvalFrame, live: PointCloud) -> PointCloud:
        """The live cloud with noisy intensities (drawn per frame), or as is."""
        if self.a == 0.0:
            return live
        rng = draw_rng(self.seed, self.scenario, frame.index, _LIVE_INTENSITY)
        return PointCloud(live.xyz, noisy_intensity(live.intensity, self.a,
                                                    self.intensity_max, rng))

    def sensor_pose(self, frame: EvalFrame, T_world_sensor: np.ndarray,
                    live: PointCloud) -> np.ndarray:
        """(4,4) the sensor pose told to the detectors: truth, truth @ error, or ICP's."""
        T_wv = frame.T_world_vehicle
        if self.pose != "icp" and float(self.pose) == 0.0:  # the truth, bit for bit
            self.errors.append((0.0, 0.0))
            return T_world_sensor
        if self.pose == "icp" and self.localizer is not None:
            prior = T_wv @ pose_error(ICP_PRIOR_SIGMA_M, draw_rng(
                self.seed, self.scenario, frame.index, _ICP_PRIOR))
            res = self.localizer.localize(np.asarray(live.xyz, np.float64), prior)
            self.icp_fallbacks += int(res.fallback)
            if self.pose_uncertainty == "localization":
                T_vs = self.localizer.T_vehicle_sensor
                P = result_covariance(res, ICP_PRIOR_COV, T_vs)
                self._icp_cov = None if P is None else sensor_covariance(
                    P, res.T_world_vehicle, T_vs)
            T_wv_est = res.T_world_vehicle
        else:
            E = pose_error(float(self.pose), draw_rng(self.seed, self.scenario, frame.index,
                                                      _POSE))
            T_wv_est = T_wv @ E
        # the truth sensor pose, moved by the vehicle's error (the mount is known exactly)
        T_ws_est = T_wv_est @ np.linalg.inv(T_wv) @ T_world_sensor
        self.errors.append(pose_difference(T_world_sensor, T_ws_est))
        return T_ws_est
