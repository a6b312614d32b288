"""Precipitation clutter: spurious near-range LiDAR returns from snow or rain.

Each scan gets ``weather.returns_per_scan`` candidate returns at uniformly random (ring, column)
cells, at a range uniform in ``[min_range_m, weather.max_range_m]``. A flake in front of the
surface return of its cell replaces that return (it occludes the beam); one behind it is not
seen. Clutter points have class ``clutter``, instance 0, changed False, the reflectivity of
``REFLECTIVITY['clutter']`` at normal incidence for intensity, and the cell's column time.
"""

from __future__ import annotations

import numpy as np

from sim.config import LidarConfig, WeatherConfig
from sim.sensors.scan import R_REF_M, BeamPattern, Scan
from sim.world.types import CLASS_ID, REFLECTIVITY


def add_clutter(scan: Scan, weather: WeatherConfig, pattern: BeamPattern, config: LidarConfig,
                rng: np.random.Generator) -> Scan:
    """A new :class:`~sim.sensors.scan.Scan` with weather clutter injected (see module doc)."""
    k = int(weather.returns_per_scan)
    if weather.kind == "clear" or k == 0 or weather.max_range_m <= config.min_range_m:
        return scan
    cells = rng.choice(pattern.beams * pattern.columns, size=min(k, pattern.beams
                                                                 * pattern.columns),
                       replace=False)
    rng_c = rng.uniform(config.min_range_m, weather.max_range_m, len(cells))
    ring_c, col_c = np.divmod(cells, pattern.columns)
    existing = np.full(pattern.beams * pattern.columns, np.inf)
    existing[scan.ring.astype(np.int64) * pattern.columns + scan.column] = scan.range
    seen = rng_c < existing[cells]
    cells, rng_c, ring_c, col_c = cells[seen], rng_c[seen], ring_c[seen], col_c[seen]
    occluded = np.zeros(pattern.beams * pattern.columns, bool)
    occluded[cells] = True
    keep = ~occluded[scan.ring.astype(np.int64) * pattern.columns + scan.column]
    rho = REFLECTIVITY["clutter"]
    inten = np.full(len(cells), min(config.intensity_scale * rho, config.intensity_max))
    inten = inten * (R_REF_M / np.maximum(rng_c, R_REF_M)) ** 2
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
