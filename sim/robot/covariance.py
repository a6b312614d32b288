"""The localization's planar pose covariance: the registration's, with odometry in blind directions.

Registration (:func:`registration_covariance`). small_gicp's GICP factor (``gicp_factor.hpp``)
builds, per inlier, the residual ``r`` (3,) between the target point and the transformed source
point, its fused precision ``M = (C_t + R C_s R^T)^-1`` and the Jacobian ``J`` (3 x 6) of ``r`` in
the source pose's right perturbation ``[rx, ry, rz, tx, ty, tz]``; the result's ``H`` is
``sum J^T M J`` and its ``error`` is ``sum 0.5 r^T M r``. Were the point covariances true,
``2 error`` would be chi-square with ``3 N - 6`` degrees of freedom (N inliers, 3D residuals, 6
parameters) and ``H^-1`` the estimate's covariance. small_gicp's covariances are normalised
(plane-regularised, eigenvalues 1e-3, 1, 1: no units), so the scale comes from the residuals:
``s^2 = 2 error / (3 N - 6)`` and the covariance is ``s^2 H^-1`` (least squares with an unknown
noise scale). It is the covariance of ``T_vertex_sensor``'s right perturbation; the vehicle's
perturbation is its adjoint through the mount (``Ad(T_vehicle_sensor)``) and the planar world
(x, y, yaw) error follows from the estimate's rotation (:func:`planar_jacobian`): that 3 x 6 map
applied to the 6 x 6 covariance is the marginal over roll, pitch and z.

Blind directions (:mod:`sim.robot.degeneracy`): where the localizer remaps, the estimate is the
odometry prior's along the blind eigenvectors, so the covariance there is the prior's projected
onto them (the same projector, in the same lever-scaled basis, as the remapping). The prior's
covariance is the wheel odometry's (:meth:`sim.robot.localization.Odometry.step_covariance`)
propagated since the last update (:class:`PoseCovariance`), so it grows with the distance driven
since that direction was last constrained and resets where the scan constrains the pose.

Calibration (:data:`REGISTRATION_INFLATION`): the residual-scaled ``s^2 H^-1`` still treats the
inliers as independent (neighbouring voxels share a surface and its discretisation error) and so
is overconfident (mean NEES 20-175 instead of 3 where the scan constrains the pose);
``lasersam bench localization`` measures the NEES (:func:`nees`) over its sequence half, raw and
calibrated, and the factor is fitted on trajectories of another seed (documented at the
constant). It multiplies the registration's part only; the odometry part is the odometry's own
noise model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from scipy.stats import chi2

from sim.robot.degeneracy import Degeneracy

if TYPE_CHECKING:
    from sim.robot.registration import LocalizationResult


class OdometryNoise(Protocol):
    """The odometry's noise model (:class:`sim.robot.localization.Odometry`)."""

    def step_covariance(self, delta: np.ndarray) -> np.ndarray:
        """(3, 3) covariance of one step ``delta`` (4, 4)'s noise, in its end frame."""
        ...

#: factor on the residual-scaled inverse Hessian (1: raw): the inliers' residuals are not
#: independent (a surface's neighbouring voxels share its modelling error), ~1400 inliers count as
#: ~1400 / 30 ~ 47 independent constraints. Fitted on the sequence half's trajectories drawn with
#: a seed of their own (per scenario ``default_rng(0)``, 60 frames each, the 7 scenarios of
#: ``lasersam bench localization``), where the raw mean NEES was 21-175 in the scenarios the scan
#: constrains (flat_lot 98, forest 58, loc_straight_track 21, loc_tree_corridor 175) and, over
#: factors 10-50, 30 put the most scenarios inside their bounds (flat_lot 3.3, forest 2.0,
#: pedestrian_triggered@19 3.1, loc_three_poles 11.4, loc_straight_track 1.1, loc_tree_corridor
#: 7.8, loc_snowfield 2.0: no single factor fits every scene; a floor of 2-15 mm / 10-60 mdeg on
#: top did not help). The benchmark's own trajectories check it.
REGISTRATION_INFLATION = 30.0
#: (translation [m], yaw [rad]) standard deviations of a registration's systematic error added
#: along the directions it constrains (0: none; see :data:`REGISTRATION_INFLATION`)
REGISTRATION_FLOOR: tuple[float, float] = (0.0, 0.0)


def residual_variance(cost: float, num_inliers: int) -> float:
    """The residual variance ``s^2 = 2 cost / (3 N - 6)`` of a registration.

    small_gicp's cost is half the sum of squared Mahalanobis residuals over N inliers of 3D
    residuals, with 6 parameters fitted (module docstring).
    """
    return 2.0 * float(cost) / max(3 * int(num_inliers) - 6, 1)


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def adjoint(T: np.ndarray) -> np.ndarray:
    """(6, 6) adjoint of a pose for ``[rotation, translation]`` twists.

    ``T exp(x) T^-1 = exp(Ad x)`` with ``Ad = [[R, 0], [t^ R, R]]``.
    """
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = _skew(t) @ R
    return A


def planar_jacobian(T_world_vehicle: np.ndarray, T_vehicle_sensor: np.ndarray) -> np.ndarray:
    """(3, 6) world (x, y, yaw) change of the vehicle per sensor-frame right perturbation.

    ``T_world_sensor exp(d)`` moves the vehicle by ``exp(Ad(T_vehicle_sensor) d)`` on its right:
    its world position by ``R_wv v`` and its world rotation vector by ``R_wv w`` (yaw: the z
    component).
    """
    R = np.asarray(T_world_vehicle, np.float64)[:3, :3]
    M = np.zeros((3, 6))
    M[:2, 3:] = R[:2]
    M[2, :3] = R[2]
    return M @ adjoint(np.asarray(T_vehicle_sensor, np.float64))


def planar_lift(T_world_vehicle: np.ndarray, T_vehicle_sensor: np.ndarray) -> np.ndarray:
    """(6, 3) sensor-frame right perturbation of a world (x, y, yaw) change of the vehicle.

    The right inverse of :func:`planar_jacobian` (exact for a level vehicle): roll, pitch and z
    unchanged.
    """
    R = np.asarray(T_world_vehicle, np.float64)[:3, :3]
    L = np.zeros((6, 3))
    L[:3, 2] = R.T[:, 2]
    L[3:, :2] = R.T[:, :2]
    return adjoint(np.linalg.inv(np.asarray(T_vehicle_sensor, np.float64))) @ L


def registration_covariance(H: np.ndarray, cost: float, num_inliers: int,
                            T_world_vehicle: np.ndarray, T_vehicle_sensor: np.ndarray, *,
                            blind: np.ndarray | None = None,
                            degeneracy: Degeneracy | None = None,
                            P_prior: np.ndarray | None = None,
                            inflation: float = REGISTRATION_INFLATION,
                            floor: tuple[float, float] = REGISTRATION_FLOOR) -> np.ndarray:
    """(3, 3) world (x, y, yaw) covariance of a registered vehicle pose [m^2, m rad, rad^2].

    Args:
        H: (6, 6) small_gicp Hessian (``[rx, ry, rz, tx, ty, tz]``, sensor-frame right
            perturbation of ``T_vertex_sensor``).
        cost: the registration's ``error``.
        num_inliers: its ``num_inliers``.
        T_world_vehicle: (4, 4) the estimate.
        T_vehicle_sensor: (4, 4) the LiDAR mount.
        blind: (6,) bool, the eigenvectors of ``degeneracy`` whose update was dropped (the
            estimate keeps the prior there; None: none).
        degeneracy: the Hessian's analysis (:func:`sim.robot.degeneracy.analyze`; computed here
            when None).
        P_prior: (3, 3) the prior's world (x, y, yaw) covariance, used along ``blind``
            (needed when any is blind).
        inflation: factor on the registration's part (:data:`REGISTRATION_INFLATION`).
        floor: (translation [m], yaw [rad]) standard deviations added to the registration's
            part in x, y and yaw, along the directions it constrains only
            (:data:`REGISTRATION_FLOOR`).
    """
    from sim.robot.degeneracy import analyze

    H = np.asarray(H, np.float64)
    deg = degeneracy if degeneracy is not None else analyze(H, num_inliers)
    n = max(int(num_inliers), 1)
    w, V = deg.eigenvalues, deg.eigenvectors  # per inlier, in the lever-scaled basis
    b = np.zeros(6, bool) if blind is None else np.asarray(blind, bool).copy()
    b |= ~(w > 0)  # no information at all: nothing but the prior there
    s = np.array([deg.lever_m] * 3 + [1.0] * 3)
    Vg = V[:, ~b]
    C = (Vg / (n * w[~b])) @ Vg.T * (residual_variance(cost, num_inliers) * float(inflation))
    A = planar_lift(T_world_vehicle, T_vehicle_sensor) * s[:, None]  # scaled basis
    if floor[0] > 0 or floor[1] > 0:
        Pg = Vg @ Vg.T
        F = np.diag([floor[0] ** 2, floor[0] ** 2, floor[1] ** 2])
        C = C + Pg @ A @ F @ A.T @ Pg
    if b.any():
        if P_prior is None:
            raise ValueError("a blind direction needs the prior's covariance (P_prior)")
        Pi = V[:, b] @ V[:, b].T
        C = C + Pi @ A @ np.asarray(P_prior, np.float64) @ A.T @ Pi
    C = C / s[:, None] / s[None, :]  # back to [rad, m]
    J = planar_jacobian(T_world_vehicle, T_vehicle_sensor)
    P = J @ C @ J.T
    return 0.5 * (P + P.T)


class PoseCovariance:
    """The planar world covariance of the robot's estimate, through odometry and registrations.

    Args:
        odometry: the wheel odometry's noise model (its configured noise).
        T_vehicle_sensor: (4, 4) the LiDAR mount.
        inflation: factor on the registrations' covariance (:data:`REGISTRATION_INFLATION`).
        floor: the registrations' systematic floor (:data:`REGISTRATION_FLOOR`).
        P0: (3, 3) covariance of the start pose (default 0: the repeat starts localized).

    :meth:`predict` follows every odometry step of the estimate; :meth:`update` every
    localization. ``P`` is the current (3, 3) covariance [m^2, m rad, rad^2].
    """

    def __init__(self, odometry: OdometryNoise, T_vehicle_sensor: np.ndarray, *,
                 inflation: float = REGISTRATION_INFLATION,
                 floor: tuple[float, float] = REGISTRATION_FLOOR,
                 P0: np.ndarray | None = None) -> None:
        self.odometry = odometry
        self.T_vehicle_sensor = np.asarray(T_vehicle_sensor, np.float64)
        self.inflation = float(inflation)
        self.floor = (float(floor[0]), float(floor[1]))
        self.P = np.zeros((3, 3)) if P0 is None else np.array(P0, np.float64)

    def predict(self, T_from: np.ndarray, T_to: np.ndarray) -> None:
        """The estimate moved from ``T_from`` to ``T_to`` (4, 4) by one odometry step."""
        d = np.linalg.inv(T_from) @ T_to
        dx, dy = T_to[0, 3] - T_from[0, 3], T_to[1, 3] - T_from[1, 3]
        F = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
        yaw = float(np.arctan2(T_to[1, 0], T_to[0, 0]))
        c, s = np.cos(yaw), np.sin(yaw)
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.P = F @ self.P @ F.T + G @ self.odometry.step_covariance(d) @ G.T

    def update(self, result: LocalizationResult) -> np.ndarray | None:
        """The covariance after a localization (a copy of ``P``), None when unknown.

        See :func:`result_covariance`; a registration without a Hessian (a peer's) gives None
        and leaves ``P`` as the prior's.
        """
        P = result_covariance(result, self.P, self.T_vehicle_sensor, self.inflation, self.floor)
        if P is None:
            return None
        self.P = P
        return P.copy()


def result_covariance(result: LocalizationResult, P_prior: np.ndarray,
                      T_vehicle_sensor: np.ndarray,
                      inflation: float = REGISTRATION_INFLATION,
                      floor: tuple[float, float] = REGISTRATION_FLOOR) -> np.ndarray | None:
    """(3, 3) world (x, y, yaw) covariance of a localization from its prior's ``P_prior``.

    A rejected registration kept the prior (``P_prior``); a remapped one keeps it along its
    blind directions (:func:`registration_covariance`); None without a Hessian (a peer's).
    """
    if result.fallback:
        return np.array(P_prior, np.float64)
    if result.H is None or result.degeneracy is None:
        return None
    blind = result.degeneracy.degenerate if result.remapped else None
    return registration_covariance(
        result.H, result.cost, result.num_inliers, result.T_world_vehicle, T_vehicle_sensor,
        blind=blind, degeneracy=result.degeneracy, P_prior=P_prior, inflation=inflation,
        floor=floor)


def planar_error(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """(3,) world (x, y, yaw) error of an estimate: est - true, yaw wrapped to (-pi, pi]."""
    yaw = np.arctan2(T_est[1, 0], T_est[0, 0]) - np.arctan2(T_true[1, 0], T_true[0, 0])
    return np.array([T_est[0, 3] - T_true[0, 3], T_est[1, 3] - T_true[1, 3],
                     np.angle(np.exp(1j * yaw))])


def nees(e: np.ndarray, P: np.ndarray) -> float:
    """Normalised estimation error squared ``e^T P^-1 e`` (NaN when P is singular)."""
    e = np.asarray(e, np.float64)
    try:
        return float(e @ np.linalg.solve(np.asarray(P, np.float64), e))
    except np.linalg.LinAlgError:
        return float("nan")


def nees_bounds(n: float, dof: int = 3, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` bounds of the mean of ``n`` NEES samples of ``dof`` degrees of freedom.

    ``n`` times the mean is chi-square with ``dof n`` degrees of freedom (independent samples):
    ``chi2.ppf([a/2, 1 - a/2], dof n) / n``. ``n`` may be an effective sample size
    (:func:`effective_samples`, not an integer) for a series whose samples are correlated.
    """
    a = 1.0 - level
    n = float(n)
    lo, hi = chi2.ppf([a / 2, 1 - a / 2], dof * n) / n
    return float(lo), float(hi)


def effective_samples(x: np.ndarray) -> float:
    """The effective number of independent samples of the series ``x`` (in its order).

    ``n / tau`` with the integrated autocorrelation time ``tau = 1 + 2 sum_k rho_k`` estimated
    by Geyer's initial positive sequence (Geyer, "Practical Markov chain Monte Carlo",
    Statistical Science 1992): the sums of adjacent pairs of autocorrelations ``rho_2m +
    rho_2m+1`` are added while they are positive. A mean of ``n`` correlated samples varies as
    one of ``n / tau`` independent ones. Clipped to ``[1, n]``; ``n`` for fewer than 4 samples
    or a constant series.
    """
    x = np.asarray(x, np.float64).ravel()
    n = len(x)
    d = x - x.mean() if n else x
    v = float(d @ d) / n if n else 0.0
    if n < 4 or v <= 0.0:
        return float(n)
    acf = np.correlate(d, d, "full")[n - 1:] / (n * v)  # rho_0 (= 1) ... rho_n-1
    tau = -1.0
    for m in range(n // 2):
        pair = acf[2 * m] + acf[2 * m + 1]
        if pair <= 0.0:
            break
        tau += 2.0 * pair
    return float(np.clip(n / max(tau, 1e-12), 1.0, n))


def isotropic_sigma(P: np.ndarray) -> tuple[float, float]:
    """(sigma [m], yaw sigma [deg]) for ``LaserSAM.detect(pose_sigma=...)`` of a (3, 3) covariance.

    The largest standard deviation in the xy plane (the worst direction: the detector's
    tolerance is one radius) and the yaw's.
    """
    P = np.asarray(P, np.float64)
    sm = float(np.sqrt(max(np.linalg.eigvalsh(0.5 * (P[:2, :2] + P[:2, :2].T))[-1], 0.0)))
    return sm, float(np.rad2deg(np.sqrt(max(P[2, 2], 0.0))))


def sensor_covariance(P: np.ndarray, T_world_vehicle: np.ndarray,
                      T_vehicle_sensor: np.ndarray) -> np.ndarray:
    """(3, 3) the sensor's planar pose error covariance in its own frame, of the vehicle's ``P``.

    ``P``: the vehicle's world (x, y, yaw) covariance; the result is for ``LaserSAM.detect(
    pose_cov=...)``.
    The sensor sits at ``m`` (the mount's xy) from the vehicle origin, so a yaw error ``d``
    moves it by ``d R J m`` (``R`` the vehicle's heading, ``J`` the 90 deg rotation) besides the
    vehicle's own translation error; the result is then turned into the sensor's frame by its
    heading (the sensor x axis's direction in the world plane): ``G A P A^T G^T``.
    """
    P = np.asarray(P, np.float64)
    T_wv = np.asarray(T_world_vehicle, np.float64)
    T_ws = T_wv @ np.asarray(T_vehicle_sensor, np.float64)
    lever = T_wv[:2, :2] @ np.array([[0.0, -1.0], [1.0, 0.0]]) @ \
        np.asarray(T_vehicle_sensor, np.float64)[:2, 3]
    A = np.eye(3)
    A[:2, 2] = lever
    h = float(np.arctan2(T_ws[1, 0], T_ws[0, 0]))
    c, s = np.cos(h), np.sin(h)
    G = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> sensor frame
    M = G @ A
    out = M @ P @ M.T
    return 0.5 * (out + out.T)
