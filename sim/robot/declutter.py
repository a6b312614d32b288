"""Weather de-noising of a spinning-LiDAR scan: which returns are snow, rain or fog clutter.

Arrays in, arrays out, on the range image's (ring, column) cells; nothing here reads a scan's
ground-truth fields. Filters (:data:`FILTERS`, chosen by ``[declutter].method``):

- ``isolated``: :func:`sim.robot.preprocess.isolated_returns` (no range-consistent neighbour
  among the 8 image neighbours).
- ``dror``: dynamic radius outlier removal (Charron, Phillips, Waslander, "De-noising of lidar
  point clouds corrupted by snowfall", CRV 2018). A point at range ``r`` is an outlier when
  fewer than ``k_min`` other points lie within ``R = max(r_min, beta * r * alpha)`` of it
  (``alpha`` the horizontal angular resolution): the radius grows with the beam spacing, so
  sparse far surfaces are kept where plain radius outlier removal (ROR) strips them.
- ``lior``: low-intensity outlier removal (Park, Park, Kim, "Fast and accurate desnowing
  algorithm for LiDAR point clouds", IEEE Access 2020; often cited as LIOR): only points
  weaker than ``intensity_max`` are candidates (a flake or droplet returns a fraction of a
  surface's signal), and a candidate is removed when ROR (fixed radius ``r_min``) finds fewer
  than ``k_min`` neighbours. Bright points (signs, cones, walls) are never removed.
- ``dlior``: the combination: low-intensity candidates (LIOR's first stage), DROR's dynamic
  radius for the neighbour test, and a grazing-surface test: a candidate that lies on the
  segment between its two ring neighbours, or its two column neighbours, stays. Steep ground
  seen at a grazing angle returns weak points whose neighbours jump in range (DROR finds too
  few within its radius), but each lies between them; a flake lies in front of its neighbours.

The neighbour search runs on the range image, not a k-d tree: a point within ``R`` of ``p``
(range ``r``) lies within an angle ``asin(R / r)`` of ``p``'s beam, so it is in the image
window of ``ceil(asin(R / r) / alpha)`` columns and ``ceil(asin(R / r) / alpha_v)`` rings on
each side of ``p``'s cell (columns wrap around). The search is exact within that window, whose
half-width is capped at ``MAX_WINDOW`` cells (a cap reached only within ``r_min / sin(MAX_WINDOW
alpha)`` of the sensor: 0.81 m at 1024 columns with the default ``r_min``, the blind zone's
edge; ``beta``'s part of the radius, ``beta alpha`` = 0.018 rad, is always inside); it stops at the
``k_min``-th neighbour, so a point on a surface costs a few distance tests. One compiled pass
(numba): ~2 ms (dlior) and ~3 ms (dror) of one core per 131k-point scan (``lasersam bench
declutter``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from sim.config.declutter import DeclutterConfig
from sim.robot.preprocess import isolated_returns

#: The cells tested first: the same ring's 2 on each side (the densest direction on most
#: surfaces: ground seen at a grazing angle), then the 6 of the rings above and below.
_NEAR_DR = np.array([0, 0, 0, 0, -1, 1, -1, -1, 1, 1], np.int64)
_NEAR_DC = np.array([1, -1, 2, -2, 0, 0, 1, -1, 1, -1], np.int64)
#: Half-width cap of the image search window [cells] (see the module doc).
MAX_WINDOW = 8


@dataclass(frozen=True)
class BeamGeometry:
    """The range image's layout: ``beams`` rings over ``elevation_span_rad``, ``columns``/turn."""

    beams: int
    columns: int
    elevation_span_rad: float

    @property
    def alpha_h(self) -> float:
        """Horizontal angular resolution [rad]."""
        return 2.0 * math.pi / self.columns

    @property
    def alpha_v(self) -> float:
        """Vertical angular resolution [rad] (uniformly spread rings)."""
        return self.elevation_span_rad / max(self.beams - 1, 1)


@dataclass(frozen=True)
class DeclutterParams:
    """The filters' parameters (units: m, counts); see the module doc for their roles.

    max_range_m: points farther than this are never removed [m]. k_min: neighbours a point
    needs to stay. beta: DROR radius multiplier. r_min_m: DROR minimum radius, ROR radius [m].
    intensity_max: LIOR/DLIOR candidates are weaker than this [counts]. grazing_line: DLIOR's
    grazing-surface test (``line_rel`` of :func:`radius_outliers`; negative: off).
    """

    max_range_m: float = 10.0
    k_min: int = 3
    beta: float = 3.0
    r_min_m: float = 0.04
    intensity_max: float = 60.0
    grazing_line: float = 0.25

    @classmethod
    def of(cls, cfg: DeclutterConfig) -> DeclutterParams:
        """The parameters of a scenario's ``[declutter]`` section."""
        return cls(max_range_m=cfg.max_range_m, k_min=cfg.k_min, beta=cfg.beta,
                   r_min_m=cfg.r_min_m, intensity_max=cfg.intensity_max,
                   grazing_line=cfg.grazing_line)


@numba.njit(cache=True, nogil=True)
def _within(img, beams, columns, rr, cc, x, y, z, rad2):  # pragma: no cover - compiled
    """Whether cell (rr, cc) of the range image holds a point within ``sqrt(rad2)`` of (x, y, z).

    Columns wrap around; a ring outside the image or an empty (NaN) cell: no.
    """
    if rr < 0 or rr >= beams:
        return False
    if cc < 0:
        cc += columns
    elif cc >= columns:
        cc -= columns
    dx = img[rr, cc, 0] - x
    dy = img[rr, cc, 1] - y
    dz = img[rr, cc, 2] - z
    return dx * dx + dy * dy + dz * dz <= rad2


@numba.njit(cache=True, nogil=True)
def _between(img, beams, columns, ri, ci, dr, dc, x, y, z, line_rel,
             tol):  # pragma: no cover - compiled
    """Whether (x, y, z) lies on the segment between cells (ri - dr, ci - dc), (ri + dr, ci + dc).

    On it: within ``line_rel`` of the segment's length plus ``tol`` [m] of its midpoint (both
    neighbours present). A grazing surface's returns are evenly spaced along such a line.
    """
    if ri - dr < 0 or ri + dr >= beams:
        return False
    ca, cb = ci - dc, ci + dc
    if ca < 0:
        ca += columns
    if cb >= columns:
        cb -= columns
    ax, ay, az = img[ri - dr, ca, 0], img[ri - dr, ca, 1], img[ri - dr, ca, 2]
    bx, by, bz = img[ri + dr, cb, 0], img[ri + dr, cb, 1], img[ri + dr, cb, 2]
    if not (np.isfinite(ax) and np.isfinite(bx)):
        return False
    span = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    mx, my, mz = 0.5 * (ax + bx) - x, 0.5 * (ay + by) - y, 0.5 * (az + bz) - z
    return math.sqrt(mx * mx + my * my + mz * mz) <= line_rel * span + tol


@numba.njit(cache=True, nogil=True)
def _radius_outliers(ring, column, xyz, range_m, cand, beams, columns, alpha_h, alpha_v,
                     beta, r_min, k_min, max_window, line_rel):  # pragma: no cover - compiled
    n = len(ring)
    # the points laid out as a (ring, column) image: a window's neighbours are close in memory
    # (empty cells hold NaN: every distance test with them fails)
    img = np.full((beams, columns, 3), np.nan, np.float32)
    for i in range(n):
        img[ring[i], column[i], 0] = xyz[i, 0]
        img[ring[i], column[i], 1] = xyz[i, 1]
        img[ring[i], column[i], 2] = xyz[i, 2]
    out = np.zeros(n, np.bool_)
    for i in range(n):
        if not cand[i]:
            continue
        r = range_m[i]
        rad = max(r_min, beta * r * alpha_h)
        rad2 = rad * rad
        x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        ri, ci = ring[i], column[i]
        # fast path: the cells of _NEAR_DR/_NEAR_DC (a point on a surface has its k there)
        found = 0
        for q in range(len(_NEAR_DR)):
            if _within(img, beams, columns, ri + _NEAR_DR[q], ci + _NEAR_DC[q], x, y, z, rad2):
                found += 1
                if found >= k_min:
                    break
        if found >= k_min:
            continue
        # the rest of the window, nearest rings and columns first
        ang = math.asin(min(rad / r, 1.0)) if r > 0 else math.pi / 2
        wc = min(int(math.ceil(ang / alpha_h)), max_window)
        wr = min(int(math.ceil(ang / alpha_v)), max_window)
        for a in range(2 * wr + 1):
            dr = (a + 1) // 2 if a % 2 else -(a // 2)
            rr = ri + dr
            if rr < 0 or rr >= beams:
                continue
            for b in range(2 * wc + 1):
                dc = (b + 1) // 2 if b % 2 else -(b // 2)
                if (dr == 0 and -2 <= dc <= 2) or ((dr == 1 or dr == -1) and -1 <= dc <= 1):
                    continue  # tested in the fast path
                if _within(img, beams, columns, rr, ci + dc, x, y, z, rad2):
                    found += 1
                    if found >= k_min:
                        break
            if found >= k_min:
                break
        # a weak, sparse return on a surface seen at a grazing angle (a slope, a wall along the
        # ring) lies on the line through its two ring neighbours or its two column neighbours;
        # a flake or droplet lies in front of them
        out[i] = found < k_min and not (line_rel >= 0 and (
            _between(img, beams, columns, ri, ci, 0, 1, x, y, z, line_rel, r_min)
            or _between(img, beams, columns, ri, ci, 1, 0, x, y, z, line_rel, r_min)))
    return out


def radius_outliers(ring: np.ndarray, column: np.ndarray, xyz: np.ndarray, range_m: np.ndarray,
                    candidates: np.ndarray, geometry: BeamGeometry, *, beta: float,
                    r_min_m: float, k_min: int, line_rel: float | None = None) -> np.ndarray:
    """(N,) bool: candidates with fewer than ``k_min`` neighbours within their search radius.

    The radius is ``max(r_min_m, beta * r * alpha_h)`` (DROR); ``beta = 0`` gives ROR's fixed
    ``r_min_m``. Neighbours are any points of the scan (candidates or not).

    Args:
        ring: (N,) int ring of each return (one return per cell).
        column: (N,) int column of each return.
        xyz: (N, 3) points, sensor frame [m].
        range_m: (N,) ranges [m].
        candidates: (N,) bool, the points tested (the others are never outliers).
        geometry: the range image's layout.
        beta: DROR radius multiplier (0: ROR).
        r_min_m: minimum radius [m].
        k_min: neighbours a candidate needs to stay.
        line_rel: None: the radius test alone (DROR, ROR as published). A number: a candidate
            that lies on the segment between its two ring neighbours or its two column
            neighbours (within ``line_rel`` of the segment's length plus ``r_min_m`` of its
            midpoint) stays too: a grazing surface, not a flake in front of one.
    """
    return _radius_outliers(
        np.asarray(ring), np.asarray(column),
        np.ascontiguousarray(xyz, np.float32), np.asarray(range_m, np.float32),
        np.asarray(candidates, np.bool_), geometry.beams, geometry.columns,
        geometry.alpha_h, geometry.alpha_v, float(beta), float(r_min_m), int(k_min), MAX_WINDOW,
        -1.0 if line_rel is None else float(line_rel))


def _near(range_m: np.ndarray, p: DeclutterParams) -> np.ndarray:
    return np.asarray(range_m) < p.max_range_m


def dror(ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
         p: DeclutterParams) -> np.ndarray:
    """(N,) bool DROR outliers (Charron et al. 2018) among returns nearer than ``max_range_m``."""
    return radius_outliers(ring, column, xyz, range_m, _near(range_m, p), geometry,
                           beta=p.beta, r_min_m=p.r_min_m, k_min=p.k_min)


def lior(ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
         p: DeclutterParams) -> np.ndarray:
    """(N,) bool LIOR outliers (Park et al. 2020): weak returns with too few ROR neighbours."""
    cand = _near(range_m, p) & (np.asarray(intensity) < p.intensity_max)
    return radius_outliers(ring, column, xyz, range_m, cand, geometry, beta=0.0,
                           r_min_m=p.r_min_m, k_min=p.k_min)


def dlior(ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
          p: DeclutterParams) -> np.ndarray:
    """(N,) bool: weak returns (LIOR's stage 1) that DROR calls outliers, off grazing surfaces.

    A return on the segment between its ring or column neighbours stays (``grazing_line``,
    :func:`radius_outliers`'s ``line_rel``).
    """
    cand = _near(range_m, p) & (np.asarray(intensity) < p.intensity_max)
    return radius_outliers(ring, column, xyz, range_m, cand, geometry, beta=p.beta,
                           r_min_m=p.r_min_m, k_min=p.k_min,
                           line_rel=p.grazing_line if p.grazing_line >= 0 else None)


def isolated(ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
             p: DeclutterParams) -> np.ndarray:
    """(N,) bool :func:`~sim.robot.preprocess.isolated_returns` (the testbed's first filter)."""
    return isolated_returns(ring, column, range_m, geometry.beams, geometry.columns,
                            max_range_m=p.max_range_m)


def none(ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
         p: DeclutterParams) -> np.ndarray:
    """(N,) bool all False: no de-noising."""
    return np.zeros(len(range_m), bool)


#: ``[declutter].method`` -> filter ``(ring, column, xyz, range, intensity, geometry, params)
#: -> (N,) bool`` (True: clutter, dropped before change detection).
FILTERS: dict[str, Callable[..., np.ndarray]] = {
    "none": none, "isolated": isolated, "dror": dror, "lior": lior, "dlior": dlior,
}


@dataclass(frozen=True)
class Declutter:
    """The robot's weather pre-filter: ``method`` (a key of :data:`FILTERS`) and its settings."""

    method: str
    geometry: BeamGeometry
    params: DeclutterParams

    def __call__(self, scan) -> np.ndarray:
        """(N,) bool: the returns of ``scan`` (a :class:`~sim.sensors.scan.Scan`) called clutter."""
        return clutter_mask(self.method, scan.ring, scan.column, scan.xyz, scan.range,
                            scan.intensity, self.geometry, self.params)

    def health(self, scan, clutter: np.ndarray) -> float:
        """Fraction of ``scan``'s returns nearer than ``max_range_m`` that ``clutter`` flags.

        The perception-health figure of a frame: 0 in clear air; near 1 when the near field
        is all clutter (swamped). 0 when no return is that near.
        """
        near = np.asarray(scan.range) < self.params.max_range_m
        n = int(near.sum())
        return float(np.count_nonzero(clutter & near)) / n if n else 0.0


def clutter_mask(method: str, ring, column, xyz, range_m, intensity, geometry: BeamGeometry,
                 params: DeclutterParams) -> np.ndarray:
    """(N,) bool: the returns ``FILTERS[method]`` calls clutter."""
    try:
        f = FILTERS[method]
    except KeyError:
        raise ValueError(f"unknown declutter method {method!r} (one of "
                         f"{', '.join(FILTERS)})") from None
    return f(ring, column, xyz, range_m, intensity, geometry, params)


def make_declutter(scenario) -> Declutter:
    """The pre-filter of a :class:`~sim.config.Scenario`: its ``[declutter]`` and LiDAR layout."""
    lidar = scenario.lidar
    geometry = BeamGeometry(lidar.beams, lidar.columns,
                            math.radians(lidar.elevation_max_deg - lidar.elevation_min_deg))
    return Declutter(scenario.declutter.method, geometry, DeclutterParams.of(scenario.declutter))
