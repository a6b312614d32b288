"""What a spinning LiDAR scan is: the beam pattern, its per-column timing and motion, the scan.

Sensor frame: x forward, y left, z up, origin at the optical centre (MuJoCo site ``lidar``).

Beam pattern (:class:`BeamPattern`): ring 0 is the top beam; elevations are uniform from
``elevation_max_deg`` down to ``elevation_min_deg``, or the config's ``elevations_deg`` (a real
sensor's non-uniform pattern, :mod:`sim.config.lidar_presets`), sorted top first. Column ``c`` of
``W`` fires at time ``t0 + c / (W * rate_hz)`` and points at azimuth (counter-clockwise from +x,
seen from above) ``a_c = pi - 2 pi c / W``, wrapped to (-pi, pi]: the scan starts facing backwards
and sweeps clockwise seen from above. This is Ouster's convention (encoder angle ``2 pi (1 - c /
W)`` in the lidar frame, whose x axis points to the connector at the back of the sensor), so the
seam between scans lies behind the vehicle.

Motion (:class:`Sweep`): column ``c`` fires from the pose a fraction ``c / W`` of the way from
the scan's start pose to its end pose: translation interpolated linearly, rotation by slerp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial.transform import Rotation

from sim.config import LidarConfig

R_REF_M = 6.0  # reference range of the intensity model: full signal up to here, then 1 / r^2


@dataclass(frozen=True)
class BeamPattern:
    """Beam elevations (B,) and column azimuths (W,) [rad], column time offsets (W,) [s].

    ``dirs`` (B, W, 3) float64 unit directions in the sensor frame.
    """

    elevation: np.ndarray
    azimuth: np.ndarray
    column_dt: np.ndarray
    dirs: np.ndarray

    @classmethod
    def from_config(cls, cfg: LidarConfig) -> BeamPattern:
        """Pattern of ``cfg.beams`` x ``cfg.columns`` rays (see the module docstring)."""
        if cfg.elevations_deg is not None:  # a sensor's own (non-uniform) pattern, top first
            el = np.deg2rad(np.sort(np.asarray(cfg.elevations_deg, np.float64))[::-1])
        else:
            el = np.deg2rad(np.linspace(cfg.elevation_max_deg, cfg.elevation_min_deg, cfg.beams))
        c = np.arange(cfg.columns)
        az = np.pi - 2.0 * np.pi * c / cfg.columns
        az = np.where(az > np.pi, az - 2 * np.pi, az)
        dt = c / (cfg.columns * cfg.rate_hz)
        ce = np.cos(el)[:, None]
        dirs = np.stack([ce * np.cos(az)[None], ce * np.sin(az)[None],
                         np.broadcast_to(np.sin(el)[:, None], (len(el), len(az)))], -1)
        return cls(el, az, dt, dirs)

    @property
    def beams(self) -> int:
        """Number of beams (rings)."""
        return len(self.elevation)

    @property
    def columns(self) -> int:
        """Number of columns per revolution."""
        return len(self.azimuth)


@dataclass
class Scan:
    """One revolution's valid returns (N points) and its ground truth.

    xyz (N,3) float32 [m] sensor frame at each point's own time (not de-skewed); range (N,)
    float32 [m]; intensity (N,) float32 [counts]; ambient (N,) float32 [counts]; ring (N,) int16
    (0 = top beam); column (N,) int16; time (N,) float64 [s, absolute sim time]; instance (N,)
    int32; cls (N,) int16 (``CLASS_NAMES``); changed (N,) bool. Point order: world returns
    ring-major (ring, then column), then returns from the sensor's own struts, then weather
    clutter; use ``ring``/``column`` (or :meth:`range_image`) for the grid. stamp: scan start [s];
    T_world_sensor_start / _end (4,4) float64 ground-truth poses at the scan's start and end.
    """

    xyz: np.ndarray
    range: np.ndarray
    intensity: np.ndarray
    ambient: np.ndarray
    ring: np.ndarray
    column: np.ndarray
    time: np.ndarray
    instance: np.ndarray
    cls: np.ndarray
    changed: np.ndarray
    stamp: float
    T_world_sensor_start: np.ndarray
    T_world_sensor_end: np.ndarray
    beams: int
    columns: int

    def __len__(self) -> int:
        return len(self.range)

    def image_of(self, values: np.ndarray) -> np.ndarray:
        """(beams, columns) float32 image of per-return ``values`` (N,), 0 where no return."""
        img = np.zeros((self.beams, self.columns), np.float32)
        img[self.ring, self.column] = values
        return img

    def no_return_mask(self) -> np.ndarray:
        """(beams, columns) bool: the rays that returned nothing (an Ouster's zero pixels)."""
        out = np.ones((self.beams, self.columns), bool)
        out[self.ring, self.column] = False
        return out

    def range_image(self) -> np.ndarray:
        """(beams, columns) float32 range [m], 0 where there is no return."""
        return self.image_of(self.range)

    def intensity_image(self) -> np.ndarray:
        """(beams, columns) float32 intensity [counts], 0 where there is no return."""
        return self.image_of(self.intensity)


class Sweep:
    """World origin and direction of every ray of one revolution from its start and end poses.

    Column c fires from the pose a fraction f = c / W of the way from start to end: origin lerp,
    direction rotated by R_start, then by f of the relative rotation about its fixed axis
    (Rodrigues: exactly the slerp of the two rotations). Float32, one compiled pass per chunk
    of rays (a BLAS matmul would spawn threads, and spin, on a shared machine). Per-column
    tables (cos, sin, 1 - cos, origins) are computed once per scan.
    """

    def __init__(self, T_world_sensor_start: np.ndarray, T_world_sensor_end: np.ndarray,
                 columns: int) -> None:
        T0, T1 = T_world_sensor_start, T_world_sensor_end
        frac = np.arange(columns) / columns
        self.R0 = T0[:3, :3]
        rotvec = (Rotation.from_matrix(T1[:3, :3])
                  * Rotation.from_matrix(T0[:3, :3]).inv()).as_rotvec()
        theta = float(np.linalg.norm(rotvec))
        self.axis: tuple[np.float32, ...] | None = None
        if theta > 1e-12:
            self.axis = tuple((rotvec / theta).astype(np.float32))
            self.cos = np.cos(frac * theta).astype(np.float32)
            self.sin = np.sin(frac * theta).astype(np.float32)
            self.one_minus_cos = 1 - self.cos
        step = (T1[:3, 3] - T0[:3, 3]).astype(np.float32)
        self.moving = bool(np.any(step != 0))
        if self.moving:
            self.origins = T0[:3, 3].astype(np.float32) + frac.astype(np.float32)[:, None] * step
        else:
            self.origins = np.broadcast_to(T0[:3, 3].astype(np.float32), (columns, 3))

    def rays(self, dirs_sT: np.ndarray, col: np.ndarray, origins: np.ndarray,
             dirs: np.ndarray) -> None:
        """Write world ``origins`` (n,3) and ``dirs`` (n,3) float32 of n rays.

        ``dirs_sT`` (3, n) float32: their unit directions in the sensor frame; ``col`` (n,) int:
        the columns that fire them. One compiled pass (it releases the GIL: the caster's threads
        generate their chunks side by side), the float32 operations of the numpy expressions
        it replaced in their order, so the rays are the same bit for bit.
        """
        Rf = self.R0.astype(np.float32)
        if self.axis is None:
            k = np.zeros(3, np.float32)
            cos = sin = omc = np.zeros(0, np.float32)
        else:
            k = np.array(self.axis, np.float32)
            cos, sin, omc = self.cos, self.sin, self.one_minus_cos
        _sweep_rays(dirs_sT, col, Rf, self.axis is not None, k, cos, sin, omc,
                    np.asarray(self.origins), origins, dirs)


@numba.njit(cache=True, nogil=True)
def _sweep_rays(vT, col, R, rotate, k, cos, sin, omc, col_origins, origins,
                dirs):  # pragma: no cover (compiled)
    """:meth:`Sweep.rays`: x, y, z = R vT (row by row, left to right), then Rodrigues."""
    k0, k1, k2 = k[0], k[1], k[2]
    for i in range(vT.shape[1]):
        v0, v1, v2 = vT[0, i], vT[1, i], vT[2, i]
        x = v0 * R[0, 0] + v1 * R[0, 1] + v2 * R[0, 2]
        y = v0 * R[1, 0] + v1 * R[1, 1] + v2 * R[1, 2]
        z = v0 * R[2, 0] + v1 * R[2, 1] + v2 * R[2, 2]
        j = col[i]
        if rotate:
            c, s = cos[j], sin[j]
            kd1c = (k0 * x + k1 * y + k2 * z) * omc[j]
            x, y, z = (x * c + (k1 * z - k2 * y) * s + k0 * kd1c,
                       y * c + (k2 * x - k0 * z) * s + k1 * kd1c,
                       z * c + (k0 * y - k1 * x) * s + k2 * kd1c)
        dirs[i, 0], dirs[i, 1], dirs[i, 2] = x, y, z
        origins[i, 0] = col_origins[j, 0]
        origins[i, 1] = col_origins[j, 1]
        origins[i, 2] = col_origins[j, 2]
