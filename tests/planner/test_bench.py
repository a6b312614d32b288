from __future__ import annotations

from planner.bench import run_benchmark


def test_bench_small_run() -> None:
    out = run_benchmark(repeats=6, seed=3)
    assert out["n_layouts"] == 6 and out["algorithm"] == "bitstar"
    assert out["n_free"] + out["n_avoid"] + out["n_blocked"] == 6
    assert 0.0 <= out["success_rate"] <= 1.0 and out["success_rate"] >= 5 / 6
    assert out["replan_ms_median"] > 0.0


def test_dense_fields_small_run() -> None:
    from planner.bench_dense import DENSE_KINDS, run_dense

    out = run_dense(len(DENSE_KINDS), seed=1)  # one field of each kind
    assert out["dense_n_layouts"] == 4 and out["dense_n_passable"] == 4
    assert out["dense_success_rate"] == 1.0
    assert out["dense_replans"] >= 4 * 20  # ~1 m per replan through >= 24 m fields
    assert 0.0 < out["dense_replan_ms_median"] <= out["dense_replan_ms_p90"]
