"""Weather clutter: counts, ranges and intensities against hand-computed expectations."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import LidarConfig, WeatherConfig
from sim.sensors.scan import BeamPattern, Scan
from sim.sensors.weather import RAIN_INTENSITY_RATIO, add_clutter, clutter_ranges
from sim.world.types import CLASS_ID

CFG = LidarConfig(beams=64, columns=256, rate_hz=10.0, min_range_m=0.8)
PATTERN = BeamPattern.from_config(CFG)


def _empty_scan() -> Scan:
    """A scan that hit nothing: every clutter candidate is in front of 'no return'."""
    z = np.zeros(0)
    return Scan(xyz=np.zeros((0, 3), np.float32), range=z.astype(np.float32),
                intensity=z.astype(np.float32), ambient=z.astype(np.float32),
                ring=z.astype(np.int16), column=z.astype(np.int16), time=z,
                instance=z.astype(np.int32), cls=z.astype(np.int16), changed=z.astype(bool),
                stamp=0.0, T_world_sensor_start=np.eye(4), T_world_sensor_end=np.eye(4),
                beams=CFG.beams, columns=CFG.columns)


def _clutter(weather: WeatherConfig, seed: int = 0, cfg: LidarConfig = CFG) -> Scan:
    return add_clutter(_empty_scan(), weather, PATTERN, cfg, np.random.default_rng(seed))


def test_fixed_count_per_scan_and_labels() -> None:
    scan = _clutter(WeatherConfig(kind="rain", returns_per_scan=500))
    assert len(scan) == 500  # nothing to hide behind: every candidate is seen
    assert np.all(scan.cls == CLASS_ID["clutter"]) and not scan.changed.any()
    assert len(np.unique(scan.ring.astype(int) * CFG.columns + scan.column)) == 500


def test_rate_per_second_gives_a_poisson_count_per_scan() -> None:
    # 20000 returns/s at 10 Hz: mean 2000 per scan, sd sqrt(2000) = 44.7; over 50 scans the
    # mean's sd is 6.3, so +-25 is 4 sd. At 20 Hz the same rate gives 1000 per scan.
    w = WeatherConfig(kind="rain", returns_per_s=20000.0)
    counts = [len(_clutter(w, seed)) for seed in range(50)]
    assert 1975 < np.mean(counts) < 2025
    assert len(set(counts)) > 1  # a count per scan is drawn, not fixed
    fast = CFG.model_copy(update={"rate_hz": 20.0})
    counts = [len(_clutter(w, seed, fast)) for seed in range(50)]
    assert 975 < np.mean(counts) < 1025


def test_rain_ranges_are_a_truncated_exponential_near_the_sensor() -> None:
    # r0 = 0.8, r1 = 6: scale L = 0.25 * 5.2 = 1.3 m. Truncated exponential: mean =
    # r0 + L - (r1 - r0) e^-4 / (1 - e^-4) = 2.003 m; P(r < r0 + L) = (1 - e^-1)/(1 - e^-4)
    # = 0.644. Snow: uniform, mean 3.4 m, P(r < 2.1) = 1.3 / 5.2 = 0.25.
    rng = np.random.default_rng(1)
    rain = clutter_ranges("rain", 200_000, 0.8, 6.0, rng)
    snow = clutter_ranges("snow", 200_000, 0.8, 6.0, rng)
    assert rain.min() >= 0.8 and rain.max() <= 6.0
    assert snow.min() >= 0.8 and snow.max() <= 6.0
    assert rain.mean() == pytest.approx(2.003, abs=0.01)
    assert np.mean(rain < 2.1) == pytest.approx(0.644, abs=0.005)
    assert snow.mean() == pytest.approx(3.4, abs=0.01)
    assert np.mean(snow < 2.1) == pytest.approx(0.25, abs=0.005)


def test_droplets_are_weaker_than_flakes_at_the_same_range() -> None:
    # within R_REF_M = 6 m: full signal, 1000 * 0.05 = 50 for a flake, 50 / 9 for a droplet;
    # beyond it 1/r^2: at 9 m, 50 * (6/9)^2 = 22.2
    assert RAIN_INTENSITY_RATIO == pytest.approx(1 / 9)
    snow = _clutter(WeatherConfig(kind="snow", returns_per_scan=300, max_range_m=6.0))
    rain = _clutter(WeatherConfig(kind="rain", returns_per_scan=300, max_range_m=6.0))
    assert np.allclose(snow.intensity, 50.0)
    assert np.allclose(rain.intensity, 50.0 / 9)
    far = _clutter(WeatherConfig(kind="snow", returns_per_scan=3000, max_range_m=12.0))
    r = far.range.astype(np.float64)
    expect = 50.0 * (6.0 / np.maximum(r, 6.0)) ** 2
    assert np.allclose(far.intensity, expect, rtol=1e-5)
    assert far.intensity[r > 8.9].max() < 50.0 * (6 / 8.9) ** 2 + 1e-3  # 22.7 at 8.9 m


def test_clear_weather_and_zero_rate_add_nothing() -> None:
    assert len(_clutter(WeatherConfig(kind="clear", returns_per_scan=100))) == 0
    assert len(_clutter(WeatherConfig(kind="rain", returns_per_s=0.0))) == 0
