"""``lasersam bench``: the target table, ``bench all`` plumbing (fakes), one real target, sweep."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim.bench import suite
from sim.bench.sweep import run_benchmark as run_sweep_benchmark
from sim.bench.targets import TARGETS, Target, format_target_table, target_rows
from sim.cli import main as cli_main
from sim.config import Scenario


def test_target_met_hand_computed() -> None:
    at_most = Target("lidar", "scan_ms", "scan", "<=", 8.0, "ms")
    assert at_most.met(7.9) is True and at_most.met(8.0) is True and at_most.met(8.1) is False
    assert at_most.met(None) is None and at_most.text() == "<= 8.0 ms"
    assert Target("env", "steps_per_s_random", "steps").met(37.0) is None  # reported only
    assert Target("sweep", "identical_results", "same", "==", True).met(False) is False


def test_targets_are_the_briefs() -> None:
    by = {(t.benchmark, t.figure): (t.op, t.value) for t in TARGETS if t.segmenter != "mobile_sam"}
    assert by[("lidar", "lidar_scan_ms")] == ("<=", 8.0)
    assert by[("lidar", "scan_speedup_vs_mujoco")] == (">=", 50.0)
    assert by[("memory", "growth_50_mb")] == ("<=", 50.0)
    assert by[("lidar", "agreement")] == (">=", 0.995)
    assert by[("perception", "total_ms")] == ("<=", 20.0)
    assert by[("planner", "replan_ms_median")] == ("<=", 30.0)
    assert by[("planner", "replan_ms_p90")] == ("<=", 60.0)
    assert by[("planner", "success_rate")] == (">=", 0.98)
    assert by[("sweep", "speedup")] == (">=", 1.8)
    sam = [t for t in TARGETS if t.segmenter == "mobile_sam"]
    assert [(t.figure, t.op, t.value) for t in sam] == [("total_ms", "<=", 330.0)]
    assert by[("declutter", "declutter_ms")] == ("<=", 3.0)
    assert by[("env", "steps_per_s_random")] == (None, None)
    assert by[("scale", "peak_rss_ratio")] == ("<=", 1.3)
    assert by[("scale", "wall_per_m_ratio")] == ("<=", 1.2)
    assert by[("scale", "record_mb_per_km_max")] == ("<=", 100.0)
    assert {t.benchmark for t in TARGETS} == set(suite.BENCHMARKS) | set(suite.LONG_BENCHMARKS)
    assert not set(suite.LONG_BENCHMARKS) & set(suite.BENCHMARKS)  # scale: not in bench all


FAKE_RESULTS: dict[str, dict[str, Any]] = {
    "lidar": {"lidar_scan_ms": 7.5, "scan_speedup_vs_mujoco": 40.0, "agreement": 0.999},
    "perception": {"total_ms": 19.0},
    "planner": {"replan_ms_median": 3.5, "replan_ms_p90": 9.9, "success_rate": 0.97},
    "env": {"steps_per_s_random": 37.0, "steps_per_s_reference": 33.0},
    "sweep": {"speedup": 1.9, "identical_results": True, "failed": 0},
    "memory": {"growth_mb": 3.0, "growth_50_mb": 12.0},
    "tracking": {"lateral_median_m_at_1.0": 0.01, "lateral_p95_m_at_1.0": 0.05},
    "declutter": {"declutter_ms": 2.5},
    "localization": {"icp_max_m": 0.2, "icp_p95_minus_best_peer_m": -0.01, "icp_ms": 8.0,
                     "kiss_icp_p95_m": 0.1, "genz_icp_p95_m": 0.1},
}
# the targets that rate FAKE_RESULTS (perception there is geometric's: no segmenter given)
APPLYING = [t for t in TARGETS
            if t.benchmark in FAKE_RESULTS and t.applies(FAKE_RESULTS[t.benchmark])]


@pytest.fixture
def fake_benchmarks(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, dict[str, Any]]]:
    calls: list[tuple[str, dict[str, Any]]] = []

    def fake_runner(name: str) -> suite.Runner:
        def run(**kwargs: Any) -> dict[str, Any]:
            calls.append((name, kwargs))
            return dict(FAKE_RESULTS[name])

        return run

    monkeypatch.setattr(suite, "runner", fake_runner)
    return calls


def test_bench_all_runs_each_benchmark_once_with_light_repeats(
    fake_benchmarks: list[tuple[str, dict[str, Any]]],
) -> None:
    out = suite.run_all(seed=4)
    assert [name for name, _ in fake_benchmarks] == list(suite.BENCHMARKS)
    assert all(kw == {"repeats": suite.ALL_REPEATS[n], "seed": 4, **suite.ALL_OPTIONS.get(n, {})}
               for n, kw in fake_benchmarks)
    assert fake_benchmarks[3] == ("env", {"repeats": None, "seed": 4, "steps": 100})
    assert out["results"] == FAKE_RESULTS
    met = {(r["benchmark"], r["figure"]): r["met"] for r in out["targets"]}
    assert len(out["targets"]) == len(APPLYING)
    assert met[("lidar", "lidar_scan_ms")] is True
    assert met[("lidar", "scan_speedup_vs_mujoco")] is False  # 40 < 50
    assert met[("planner", "success_rate")] is False and met[("sweep", "speedup")] is True
    assert met[("env", "steps_per_s_random")] is None
    suite.run_all(repeats=1)
    assert all(kw["repeats"] == 1 for _, kw in fake_benchmarks[len(suite.BENCHMARKS):])


def test_cli_bench_all_prints_one_table(
    fake_benchmarks: list[tuple[str, dict[str, Any]]], capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["bench", "all"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["figure", "measured", "target", "met"]
    blank = lines.index("")
    assert blank == 2 + len(APPLYING)  # the target table, then the wall times
    assert lines[blank + 1].split() == ["benchmark", "repeats", "wall"]
    assert [ln.split()[0] for ln in lines[blank + 3:-1]] == [*suite.BENCHMARKS, "all"]
    assert lines[blank + 3].split()[:2] == ["lidar", "5"]
    assert lines[-1].startswith("load average (1 min): ")
    assert any("LiDAR scan vs MuJoCo" in ln and ln.endswith("NOT MET") for ln in lines)
    assert any(ln.startswith("gym env steps/s, random") and "37.0 /s" in ln for ln in lines)
    assert cli_main(["bench", "all", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"complete", "stopped_in", "results", "targets", "wall_s",
                         "total_wall_s", "repeats", "errors", "load_avg_1min", "cpu_count"}
    assert data["complete"] is True and data["errors"] == {} and data["results"] == FAKE_RESULTS
    assert data["targets"] == target_rows(FAKE_RESULTS)


def test_cli_bench_fails_when_sweep_results_differ(
    fake_benchmarks: list[tuple[str, dict[str, Any]]],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(FAKE_RESULTS, "sweep", {"speedup": 2.0, "identical_results": False})
    assert cli_main(["bench", "sweep"]) == 1
    assert "results differ" in capsys.readouterr().err
    assert fake_benchmarks[-1] == ("sweep", {"repeats": None, "seed": 0, "scenario": None,
                                             "ray": False})


def test_format_target_table_rounds_floats_to_four_digits() -> None:
    rows = target_rows({"tracking": {"lateral_median_m_at_1.0": 0.02433866412582663},
                        "sweep": {"speedup": 1.903, "identical_results": True}})
    text = format_target_table(rows)
    assert "0.02434 m" in text and "1.903 x" in text and "True " in text + " "
    assert "0.0243386" not in text


def test_perception_target_follows_the_segmenter() -> None:
    fast = target_rows({"perception": {"total_ms": 300.0, "segmenter": "mobile_sam"}})
    assert [(r["label"], r["target"], r["met"]) for r in fast] == [
        ("perception (mobile_sam) per frame", "<= 330.0 ms", True)]
    geo = target_rows({"perception": {"total_ms": 300.0, "segmenter": "geometric"}})
    assert [(r["target"], r["met"]) for r in geo] == [  # + the self-check, the temporal cost
        ("<= 20.0 ms", False), ("<= 3.0 ms", None), ("-", None), ("<= 3.0 ms", None),
        ("-", None)]
    assert target_rows({"perception": {"total_ms": 1.0, "segmenter": "sam_vit_b"}}) == []


def test_format_target_table_marks_missing_figures() -> None:
    rows = target_rows({"perception": {"render_ms": 1.0}})  # no total_ms
    assert len(rows) == 5 and all(r["measured"] is None and r["met"] is None for r in rows)
    rows = rows[:1]  # the frame's target
    last = format_target_table(rows).splitlines()[-1].split()
    assert last[-5:] == ["-", "<=", "20.0", "ms", "missing"]


def test_cli_bench_planner_real_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["bench", "planner", "--repeats", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_layouts"] == 1 and data["n_free"] + data["n_avoid"] + data["n_blocked"] == 1
    assert [r["figure"] for r in data["targets"]] == [
        "replan_ms_median", "replan_ms_p90", "success_rate",
        "dense_replan_ms_median", "dense_replan_ms_p90", "dense_success_rate",
    ]
    assert data["dense_n_layouts"] == 4  # at least 4 dense fields, one of each kind
    assert data["targets"][0]["measured"] == data["replan_ms_median"]


def test_declutter_bench_real_run() -> None:
    from sim.bench.declutter import run_benchmark

    out = run_benchmark(repeats=1)
    assert out["method"] == "dlior" and out["declutter_ms"] == out["dlior_131k_ms"]
    assert out["clutter"] > 2000  # rain_defaults: 3000 candidates, some behind surfaces
    assert out["dlior_recall"] > 0.95 and out["dlior_objects_removed"] == 0
    assert out["none_recall"] == 0.0


# --------------------------------------------------------------------------- sweep benchmark
def counting_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """A cheap deterministic episode: its metrics depend on the seed only."""
    return {"scenario": scenario.name, "seed": seed, "success": bool(seed and seed % 2),
            "collisions": 0, "complete": True, "wall_time_s": 0.0}


def test_sweep_benchmark_compares_one_and_two_workers(tmp_path: Path) -> None:
    sc = tmp_path / "alpha.toml"
    sc.write_text('name = "alpha"\nseed = 3\n[route]\nwaypoints = [[0.0, 0.0], [10.0, 0.0]]\n')
    out = run_sweep_benchmark(repeats=3, seed=5, scenario=str(sc),
                              episode_fn=f"{__name__}:counting_episode")
    assert (out["scenario"], out["episodes"], out["failed"]) == ("alpha", 3, 0)
    assert out["identical_results"] is True
    assert out["speedup"] == pytest.approx(out["workers_1_s"] / out["workers_2_s"], rel=0.01)


def test_cli_bench_no_levers_applies_to_mobile_sam_perception_only(
    fake_benchmarks: list[tuple[str, dict[str, Any]]], capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["bench", "sweep", "--no-levers"]) == 2
    assert cli_main(["bench", "perception", "--no-levers"]) == 2  # geometric has no levers
    assert "--no-levers applies to the perception target" in capsys.readouterr().err
    assert cli_main(["bench", "perception", "--segmenter", "mobile_sam", "--no-levers"]) == 0
    assert fake_benchmarks[-1] == ("perception", {"repeats": None, "seed": 0,
                                                  "segmenter": "mobile_sam",
                                                  "checkpoint": None, "levers": False})
