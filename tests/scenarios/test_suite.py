"""The scenario regression suite: every ``scenarios/*.toml`` runs once, held to its criteria.

A new scenario file is covered by adding the file: the list is globbed at collection.
"""

import json
import os
from pathlib import Path

import pytest

from sim.config import load_scenario
from sim.loop.criteria import check_criteria
from sim.loop.runner import run_episode
from sim.scenarios import list_scenarios

SCENARIOS = list_scenarios()


def test_suite_is_not_empty():
    assert len(SCENARIOS) >= 8


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    env = os.environ.get("LASERSAM_CACHE")
    return Path(env) if env else tmp_path_factory.mktemp("teach_cache")


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_meets_its_criteria(path, tmp_path, cache_dir):
    sc = load_scenario(path)
    metrics = run_episode(sc, out_dir=tmp_path, progress=False, frame_panels=False,
                          cache_dir=cache_dir)
    failures = check_criteria(metrics, sc.criteria)
    assert not failures, f"{path.name}: " + "; ".join(failures)
    # the run's files are complete and readable
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["complete"] is True and on_disk["end_reason"] == metrics["end_reason"]
    assert (tmp_path / "trajectory.png").stat().st_size > 0
    lines = (tmp_path / "frames.jsonl").read_text().splitlines()
    assert len(lines) == metrics["frames"] + (metrics["end_reason"] == "non_finite")
