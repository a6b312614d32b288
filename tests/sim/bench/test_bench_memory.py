"""Smoke test of the memory benchmark (the 50-episode run is ``python -m sim.bench.memory``)."""

from __future__ import annotations

from pathlib import Path

import pytest
from scenario_factories import tiny_scenario_dict

from sim.bench.memory import TINY_SCENARIO, growth_over, rss_mb, run_benchmark
from sim.cli import main as cli_main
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
    assert r["growth_50_mb"] == growth_over(r["rss_mb"])
    assert r["ok"] == (r["growth_50_mb"] < 50.0)
    assert r["episode_timeout_s"] == 20.0  # the tiny lot's stalled seeds end there, not at 300 s
    assert all(v > 0 for v in r["rss_mb"])
    assert list(tmp_path.glob("teach-*/manifest.json"))  # taught once into the given cache


def test_default_scenario_is_the_tests_tiny_one() -> None:
    assert {**TINY_SCENARIO, "name": "tiny"} == tiny_scenario_dict()


def test_growth_over_50_is_measured_or_projected_from_the_trend() -> None:
    # 6 episodes: 18 MiB so far; the second half (114, 116, 118) climbs 2 MiB per episode,
    # so 44 more episodes add 88: 106 MiB over 50
    assert growth_over([100.0, 110.0, 112.0, 114.0, 116.0, 118.0]) == 106.0
    assert growth_over([100.0, 100.0, 100.0, 100.0]) == 0.0  # flat: no growth projected
    assert growth_over([float(i) for i in range(60)]) == 49.0  # 50 or more: the 50th - the 1st


def test_cli_bench_memory_prints_the_per_episode_warning_once_with_its_count(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # every memory_tiny episode warns once (its flat lot leaves 3 directions unconstrained at
    # t = 0.1 s; the session warns once per episode): 2 episodes (seeds 2 and 3, both short),
    # one line, "repeated 2 times"
    assert cli_main(["bench", "memory", "--repeats", "2", "--seed", "2", "--json"]) == 0
    err = capsys.readouterr().err.splitlines()
    warned = [ln for ln in err if "unconstrained" in ln]
    assert len(warned) == 1 and len(err) == 1
    assert warned[0].startswith("warning: memory_tiny seed 2 t=0.1 s: the scan leaves 3 direction")
    assert warned[0].endswith(" (repeated 2 times)")
