"""``bench localization`` on one small scenario: every mode, the same scans, both halves."""

import os

import pytest

from sim.bench.localization import MODES, run_benchmark


@pytest.mark.slow
def test_bench_localization_rates_every_mode_on_the_same_scans(tmp_path):
    cache = os.environ.get("LASERSAM_CACHE") or str(tmp_path)
    fig = run_benchmark(repeats=3, seed=0, scenarios=("loc_tree_corridor",), cache_dir=cache)
    assert fig["scans"] == 3
    modes = fig["modes"].split(",")
    assert modes[:2] == ["icp", "icp_detect"] and set(modes) <= set(MODES)
    for m in [*modes, "prior"]:
        assert 0.0 <= fig[f"{m}_p50_m"] <= fig[f"{m}_p95_m"] <= fig[f"{m}_max_m"]
    # the trunks on both sides fix y and yaw and the trunks' spacing x: GICP beats its prior
    assert fig["icp_p95_m"] < 0.1 < fig["prior_p95_m"]
    assert fig["icp_ms"] > 0 and fig["icp_cpu_ms"] > 0 and fig["icp_fallbacks"] == 0
    # the sequence half: 5 x 3 frames, every mode tracking itself from the same odometry
    assert fig["seq_frames"] == 15
    for m in [*modes, "odometry"]:
        assert 0.0 <= fig[f"seq_{m}_p50_m"] <= fig[f"seq_{m}_p95_m"] <= fig[f"seq_{m}_max_m"]
    assert fig["seq_icp_max_m"] < 0.1 and fig["seq_icp_ms"] > 0 and fig["seq_icp_fallbacks"] == 0
    # the NEES of the covariance in both halves, raw (uninflated) above calibrated, with bounds
    for p in ("", "seq_"):
        s = "@loc_tree_corridor"
        assert fig[f"{p}icp_nees_raw{s}"] > fig[f"{p}icp_nees{s}"] > 0
        assert fig[f"{p}icp_nees_lo{s}"] < 3.0 < fig[f"{p}icp_nees_hi{s}"]
        assert isinstance(fig[f"{p}icp_nees_inside{s}"], bool)
        assert fig[f"{p}odometry_nees{s}" if p else f"{p}icp_detect_nees{s}"] > 0
