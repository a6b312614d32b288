"""A sweep's warnings go into its episode records and a count in the aggregate, not to stderr."""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import pytest

from sim.cli import main as cli_main
from sim.config import Scenario
from sim.experiments.sweep import aggregate, make_jobs, run_job

log = logging.getLogger("sim.test_sweep_warnings")


def warning_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """Seed s: s warnings of one kind, and from seed 2 on one ``warnings.warn`` too."""
    s = int(seed or 0)
    for k in range(s):
        log.warning("%s seed %d: frame %d late", scenario.name, s, k)
    if s >= 2:
        warnings.warn("knob deprecated", UserWarning, stacklevel=1)
    return {"scenario": scenario.name, "seed": s, "success": True, "collisions": 0,
            "end_reason": "goal", "complete": True}


WARNING_EPISODE = f"{__name__}:warning_episode"


@pytest.fixture
def scenario(tmp_path: Path) -> str:
    p = tmp_path / "alpha.toml"
    p.write_text('name = "alpha"\nseed = 3\n[route]\nwaypoints = [[0.0, 0.0], [10.0, 0.0]]\n')
    return str(p)


def test_run_job_puts_the_episode_warnings_into_its_record(
    scenario: str, capfd: pytest.CaptureFixture[str]
) -> None:
    jobs = make_jobs([scenario], [0, 1, 2, 3])
    recs = [run_job(j, WARNING_EPISODE) for j in jobs]
    assert recs[0]["warnings"] == []
    assert recs[1]["warnings"] == [{"message": "warning: alpha seed 1: frame 0 late", "count": 1}]
    late, knob = recs[3]["warnings"]
    assert late == {"message": "warning: alpha seed 3: frame 0 late", "count": 3}
    # seed 3 warns from the place seed 2 already warned from, in this same process: counted again
    assert knob["count"] == 1 and knob["message"].endswith("UserWarning: knob deprecated")
    assert capfd.readouterr().err == ""
    # 0 + 1 + (2 + 1) + (3 + 1) = 8 warnings, in 3 of the 4 episodes
    assert aggregate(recs)["scenarios"]["alpha"]["warnings"] == {"count": 8, "episodes": 3}
    assert aggregate(recs)["overall"]["warnings"] == {"count": 8, "episodes": 3}


def test_cli_sweep_keeps_worker_warnings_off_stderr(
    scenario: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    assert cli_main(["sweep", scenario, "--seeds", "0:4", "--out", str(out), "--no-progress",
                     "--episode-fn", WARNING_EPISODE]) == 0
    captured = capfd.readouterr()  # the spawned worker's stderr too: fd 2 is captured
    assert "late" not in captured.err and "knob" not in captured.err
    assert "warnings: 8 in 3 episode(s), in their records" in captured.out
    agg = json.loads((out / "aggregate.json").read_text())
    assert agg["scenarios"]["alpha"]["warnings"] == {"count": 8, "episodes": 3}  # one worker
    seed_3 = json.loads((out / "episodes" / "alpha" / "seed_3.json").read_text())
    assert [w["count"] for w in seed_3["warnings"]] == [3, 1]
