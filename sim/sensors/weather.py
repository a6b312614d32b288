"""Precipitation clutter: spurious near-range LiDAR returns from snow flakes or rain droplets.

The model (per scan; ``w = weather``, ``r0 = lidar.min_range_m``, ``r1 = w.max_range_m``):

- count: ``w.returns_per_scan`` candidates, or, with ``w.returns_per_s`` given, a Poisson count
  of mean ``w.returns_per_s / lidar.rate_hz`` (a rate per second, whatever the scan rate);
  at most one per (ring, column) cell, the cells drawn uniformly without replacement.
- range: snow: uniform in ``[r0, r1]`` (flakes are large enough to be seen anywhere in that
  shell). Rain: a droplet's echo falls off steeply with range, so the ranges follow an
  exponential of scale ``RAIN_RANGE_SCALE * (r1 - r0)`` from ``r0``, truncated at ``r1``
  (inverse CDF: ``r = r0 - L ln(1 - u (1 - exp(-(r1 - r0) / L)))``, ``u`` uniform).
- intensity: ``min(lidar.intensity_scale * REFLECTIVITY['clutter'], intensity_max)`` times
  ``(R_REF_M / max(r, R_REF_M))^2`` for a flake (as a surface at normal incidence); a droplet
  has ``(RAIN_DROPLET_DIAMETER_M / SNOW_FLAKE_DIAMETER_M)^2`` of that (the cross-section ratio),
  so rain returns are weaker at every range.
- occlusion: a candidate in front of its cell's surface return replaces that return (it
  blocks the beam); one behind it is not seen.

Clutter points have class ``clutter``, instance 0, changed False, ambient 0 and the cell's
column time.
"""

from __future__ import annotations

import numpy as np

from sim.config import LidarConfig, WeatherConfig
from sim.sensors.scan import R_REF_M, BeamPattern, Scan
from sim.world.types import CLASS_ID, REFLECTIVITY

#: Rain range scale as a fraction of the clutter shell ``max_range_m - min_range_m``.
RAIN_RANGE_SCALE = 0.25
#: Typical diameters [m]: a rain droplet (~2 mm) and a snow flake (~6 mm).
RAIN_DROPLET_DIAMETER_M = 0.002
SNOW_FLAKE_DIAMETER_M = 0.006
#: Droplet / flake intensity at the same range: the cross-section ratio (1/9).
RAIN_INTENSITY_RATIO = (RAIN_DROPLET_DIAMETER_M / SNOW_FLAKE_DIAMETER_M) ** 2


def clutter_count(weather: WeatherConfig, config: LidarConfig, cells: int,
                  rng: np.random.Generator) -> int:
    """How many clutter candidates this scan gets (see the module doc), at most ``cells``."""
    if weather.returns_per_s is not None:
        k = int(rng.poisson(weather.returns_per_s / config.rate_hz))
    else:
        k = int(weather.returns_per_scan)
    return min(k, cells)


def clutter_ranges(kind: str, n: int, r0: float, r1: float,
                   rng: np.random.Generator) -> np.ndarray:
    """(n,) float64 clutter ranges [m] in ``[r0, r1]``: uniform (snow) or truncated exponential."""
    if kind != "rain":
        return rng.uniform(r0, r1, n)
    u = rng.random(n)
    scale = RAIN_RANGE_SCALE * (r1 - r0)
    return r0 - scale * np.log1p(-u * (1.0 - np.exp(-(r1 - r0) / scale)))


def clutter_intensity(kind: str, ranges: np.ndarray, config: LidarConfig) -> np.ndarray:
    """(n,) float64 intensities of clutter returns at ``ranges`` [m] (see the module doc)."""
    peak = min(config.intensity_scale * REFLECTIVITY["clutter"], config.intensity_max)
    inten = peak * (R_REF_M / np.maximum(ranges, R_REF_M)) ** 2
    return inten * (RAIN_INTENSITY_RATIO if kind == "rain" else 1.0)


def add_clutter(scan: Scan, weather: WeatherConfig, pattern: BeamPattern, config: LidarConfig,
                rng: np.random.Generator) -> Scan:
    """A new :class:`~sim.sensors.scan.Scan` with weather clutter injected (see module doc)."""
    if weather.kind == "clear" or weather.max_range_m <= config.min_range_m:
        return scan
    n_cells = pattern.beams * pattern.columns
    k = clutter_count(weather, config, n_cells, rng)
    if k == 0:
        return scan
    cells = rng.choice(n_cells, size=k, replace=False)
    rng_c = clutter_ranges(weather.kind, len(cells), config.min_range_m, weather.max_range_m, rng)
    ring_c, col_c = np.divmod(cells, pattern.columns)
    existing = np.full(n_cells, np.inf)
    existing[scan.ring.astype(np.int64) * pattern.columns + scan.column] = scan.range
    seen = rng_c < existing[cells]
    cells, rng_c, ring_c, col_c = cells[seen], rng_c[seen], ring_c[seen], col_c[seen]
    occluded = np.zeros(n_cells, bool)
    occluded[cells] = True
    keep = ~occluded[scan.ring.astype(np.int64) * pattern.columns + scan.column]
    inten = clutter_intensity(weather.kind, rng_c, config)
    xyz = pattern.dirs[ring_c, col_c] * rng_c[:, None]
    n = len(cells)
    return Scan(
        xyz=np.vstack([scan.xyz[keep], xyz.astype(np.float32)]),
        range=np.concatenate([scan.range[keep], rng_c.astype(np.float32)]),
        intensity=np.concatenate([scan.intensity[keep], inten.astype(np.float32)]),
        ambient=np.concatenate([scan.ambient[keep], np.zeros(n, np.float32)]),
        ring=np.concatenate([scan.ring[keep], ring_c.astype(np.int16)]),
        column=np.concatenate([scan.column[keep], col_c.astype(np.int16)]),
        time=np.concatenate([scan.time[keep], scan.stamp + pattern.column_dt[col_c]]),
        instance=np.concatenate([scan.instance[keep], np.zeros(n, np.int32)]),
        cls=np.concatenate([scan.cls[keep], np.full(n, CLASS_ID["clutter"], np.int16)]),
        changed=np.concatenate([scan.changed[keep], np.zeros(n, bool)]),
        stamp=scan.stamp, T_world_sensor_start=scan.T_world_sensor_start,
        T_world_sensor_end=scan.T_world_sensor_end, beams=scan.beams, columns=scan.columns,
    )
