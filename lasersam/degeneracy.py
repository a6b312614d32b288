"""Degeneracy of a scan registration: which directions the scan cannot constrain.

(Used by the simulator's localizer, :mod:`sim.robot.registration`, and by LaserSAM's own
self-check, :mod:`lasersam.align`.)

After Zhang, Kaess and Singh, "On degeneracy of optimization-based state estimation problems"
(ICRA 2016): the eigenvectors of the registration's Gauss-Newton Hessian ``H`` (6 x 6) whose
eigenvalues are small are the directions the scan leaves unconstrained; the update is solved
only in the span of the others ("solution remapping") and the prior is kept in the rest.

Conventions (small_gicp's, checked in the tests): the 6-vector is ``[rx, ry, rz, tx, ty, tz]``
(rotation [rad] first, then translation [m]), a right perturbation of the source pose in the
source (sensor) frame, ``T = T0 @ exp(delta)``.

Normalisation, so that figures compare across scans: rotation is measured as the displacement it
causes at a lever arm of ``lever_m`` (10 m, the range of most returns), so all six coordinates are
metres, and each eigenvalue is divided by the number of inliers. The result is the information
per inlier in a direction [1/m^2]. With small_gicp's plane-regularised covariances a point
contributes ~500 along its surface normal and ~0.5 within its surface, so a direction with a
figure near 0.5 is seen by almost no surface facing it: a ground plane plus one wall along x
gives ~0.5 along x, a box corner ~20 or more in every direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

LEVER_M = 10.0  # rotation expressed as displacement at this range [m]
# information per inlier below which a direction is blind [1/m^2]: four times the in-surface floor.
# Measured on the shipped suite (closed loop, every frame): pedestrian_triggered seed 19 (six
# poles on flat ground) 0.23-0.61, forest 0.97-3.9, flat_lot 2.6-30; 1.0 let one frame of
# pedestrian_triggered seed 0 (jittered) jump 0.87 m in its kept directions, 2.0 does not.
DEGENERATE_BELOW = 2.0


@dataclass(frozen=True)
class Degeneracy:
    """The constraint analysis of one registration.

    eigenvalues: (6,) ascending information per inlier in the scaled basis [1/m^2].
    eigenvectors: (6, 6) columns, unit eigenvectors in the scaled basis (rotation x lever_m).
    degenerate: (6,) bool, which eigenvectors lie below the threshold.
    health: the smallest eigenvalue (the weakest direction's information per inlier).
    lever_m: the lever arm of the scaling [m].
    """

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    degenerate: np.ndarray
    health: float
    lever_m: float

    @property
    def dims(self) -> int:
        """Number of blind directions (0: the scan constrains the whole pose)."""
        return int(np.count_nonzero(self.degenerate))

    def weakest_direction(self) -> np.ndarray:
        """(6,) unit eigenvector of the weakest direction in the unscaled ``[r, t]`` basis."""
        v = self.eigenvectors[:, 0] / _scale(self.lever_m)
        return v / np.linalg.norm(v)

    def project(self, delta: np.ndarray) -> np.ndarray:
        """(6,) ``delta`` ([r rad, t m]) with its blind components removed (solution remapping).

        The update is kept only in the span of the well-constrained eigenvectors; along the blind
        ones the prior (delta = 0) stands.
        """
        s = _scale(self.lever_m)
        good = self.eigenvectors[:, ~self.degenerate]
        return (good @ (good.T @ (s * np.asarray(delta, np.float64)))) / s


def _scale(lever_m: float) -> np.ndarray:
    return np.array([lever_m] * 3 + [1.0] * 3)


def analyze(H: np.ndarray, num_inliers: int, *, lever_m: float = LEVER_M,
            threshold: float = DEGENERATE_BELOW) -> Degeneracy:
    """Eigen-analysis of a registration Hessian.

    Args:
        H: (6, 6) Gauss-Newton Hessian in ``[rx, ry, rz, tx, ty, tz]`` order (small_gicp's
            ``RegistrationResult.H``).
        num_inliers: the correspondences that built it (> 0; 0 gives an all-blind result).
        lever_m: lever arm turning rotation into displacement [m].
        threshold: information per inlier below which a direction is blind [1/m^2].
    """
    H = np.asarray(H, np.float64)
    if H.shape != (6, 6) or not np.all(np.isfinite(H)):
        raise ValueError(f"H must be a finite (6, 6) matrix, got shape {H.shape}")
    inv_s = 1.0 / _scale(lever_m)
    Hs = (H * inv_s[:, None] * inv_s[None, :]) / max(int(num_inliers), 1)
    w, V = np.linalg.eigh(0.5 * (Hs + Hs.T))
    if num_inliers <= 0:
        w = np.zeros(6)
    return Degeneracy(w, V, w < threshold, float(w[0]), float(lever_m))


def se3_to_vector(T: np.ndarray) -> np.ndarray:
    """(6,) ``[rotvec, t]`` of a (4, 4) pose (rotation [rad], translation [m])."""
    return np.r_[Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]]


def vector_to_se3(v: np.ndarray) -> np.ndarray:
    """(4, 4) pose of a ``[rotvec, t]`` 6-vector (inverse of :func:`se3_to_vector`)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(v[:3]).as_matrix()
    T[:3, 3] = v[3:]
    return T


def remap(T_init: np.ndarray, T_registered: np.ndarray, degeneracy: Degeneracy) -> np.ndarray:
    """(4, 4) the registered pose kept only along the well-constrained directions.

    ``T_init``, ``T_registered``: (4, 4) the prior and the registration's answer (same frames,
    e.g. ``T_target_source``). The update ``inv(T_init) @ T_registered`` is projected with
    :meth:`Degeneracy.project` and applied to ``T_init``.
    """
    delta = se3_to_vector(np.linalg.inv(T_init) @ T_registered)
    return T_init @ vector_to_se3(degeneracy.project(delta))
