"""The tracking benchmark drives a planned detour on the MuJoCo vehicle and measures |q|."""

from __future__ import annotations

import numpy as np
import pytest

from sim.bench.tracking import LAYOUTS, _footprint_clearance, drive_detour, run_benchmark
from sim.config import parse_scenario


def test_footprint_clearance_hand_computed() -> None:
    # 1.52 x 1.38 m at the origin: a point 1.0 m ahead is 1.0 - 0.76 = 0.24 m from the front;
    # a point at (1.76, 1.69) is 1.0 m from the front-left corner in both axes: sqrt(2)
    pts = np.array([[1.0, 0.0], [1.76, 1.69]])
    assert _footprint_clearance((0.0, 0.0, 0.0), 1.52, 1.38, pts[:1]) == pytest.approx(0.24)
    assert _footprint_clearance((0.0, 0.0, 0.0), 1.52, 1.38, pts[1:]) == pytest.approx(2**0.5)
    # rotated by 90 degrees the point ahead is beside: 1.0 - 0.69
    assert _footprint_clearance((0.0, 0.0, np.pi / 2), 1.52, 1.38, pts[:1]) == pytest.approx(0.31)


def test_one_detour_is_followed_closely() -> None:
    run = drive_detour(1.0, LAYOUTS["curve"])
    assert run["reached"] and run["clearance_m"] > 0.0
    errors = run["errors"]
    assert len(errors) > 100  # one sample per 0.05 s tracker tick over ~14 m
    assert np.median(errors) <= 0.15 and np.percentile(errors, 95) <= 0.35


def test_bad_repeats_and_scenario() -> None:
    with pytest.raises(ValueError, match="repeats"):
        run_benchmark(repeats=0)
    from sim.bench.tracking import scenario_dict

    sc = parse_scenario(scenario_dict(1.5))
    assert sc.planner.target_speed_mps == 1.5 and sc.vehicle.wheel_torque_limit_nm == 250.0
