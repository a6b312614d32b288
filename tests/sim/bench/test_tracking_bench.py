"""The tracking benchmark drives a planned detour on the MuJoCo vehicle and measures |q|."""

from __future__ import annotations

import numpy as np
import pytest

from sim.bench.tracking import LAYOUTS, drive_detour, run_benchmark, scenario_dict
from sim.config import parse_scenario


def test_one_detour_is_followed_closely() -> None:
    run = drive_detour(1.0, LAYOUTS["curve"])
    assert run["reached"] and run["clearance_m"] > 0.0
    errors = run["errors"]
    assert len(errors) > 100  # one sample per 0.05 s tracker tick over ~14 m
    assert np.median(errors) <= 0.15 and np.percentile(errors, 95) <= 0.35


def test_bad_repeats_and_scenario() -> None:
    with pytest.raises(ValueError, match="repeats"):
        run_benchmark(repeats=0)
    sc = parse_scenario(scenario_dict(1.5))
    assert sc.planner.target_speed_mps == 1.5 and sc.vehicle.wheel_torque_limit_nm == 250.0
