from __future__ import annotations

from planner.bench import run_benchmark


def test_bench_small_run() -> None:
    out = run_benchmark(repeats=6, seed=3)
    assert out["n_layouts"] == 6 and out["algorithm"] == "bitstar"
    assert out["n_free"] + out["n_avoid"] + out["n_blocked"] == 6
    assert 0.0 <= out["success_rate"] <= 1.0 and out["success_rate"] >= 5 / 6
    assert out["replan_ms_median"] > 0.0
