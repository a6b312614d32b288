"""Smoke test of the memory benchmark (the 50-episode run is ``python -m sim.bench.memory``)."""

from __future__ import annotations

from pathlib import Path

from scenario_factories import tiny_scenario_dict

from sim.bench.memory import TINY_SCENARIO, rss_mb, run_benchmark
from sim.config import Scenario


def test_rss_is_read_from_proc() -> None:
    status = Path("/proc/self/status").read_text()
    kb = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:"))
    assert abs(rss_mb() - kb / 1024.0) < 64  # the same figure, give or take this test's allocs


def test_three_episodes_report_memory_after_each(tiny_scenario: Scenario, tmp_path: Path) -> None:
    r = run_benchmark(repeats=3, scenario=tiny_scenario, write_files=False, cache_dir=tmp_path)
    assert r["episodes"] == 3 and r["scenario"] == "tiny" and len(r["rss_mb"]) == 3
    assert r["rss_first_mb"] == r["rss_mb"][0] and r["rss_last_mb"] == r["rss_mb"][-1]
    assert r["growth_mb"] == round(r["rss_mb"][-1] - r["rss_mb"][0], 1)
    assert r["median_growth_mb"] == round(r["rss_mb"][-1] - r["rss_mb"][0], 1)  # fifths of 1
    assert r["ok"] == (r["growth_mb"] < 50.0)
    assert all(v > 0 for v in r["rss_mb"])
    assert list(tmp_path.glob("teach-*/manifest.json"))  # taught once into the given cache


def test_default_scenario_is_the_tests_tiny_one() -> None:
    assert {**TINY_SCENARIO, "name": "tiny"} == tiny_scenario_dict()
