"""``lasersam sweep --junit-xml``: one JUnit test case per episode, read back by junitparser."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from junitparser import Error, Failure, JUnitXml, Properties, Skipped
from scenario_factories import blocked_metrics, default_sigint, write_tiny_scenario

from sim.cli import main as cli_main
from sim.config import Scenario
from sim.experiments.sweep.jobs import make_jobs
from sim.experiments.sweep.junit import JUnitReport

SCENARIO = 'name = "{name}"\nseed = 3\n[route]\nwaypoints = [[0.0, 0.0], [10.0, 0.0]]\n'
BLOCKED_CRITERIA = ('[criteria]\nsuccess = false\nreached_goal = false\nmin_changes_avoided = 0\n'
                    'end_reason = "blocked"\nmin_stops = 1\n')
# what the default [criteria] (success) say of the blocked run below, as lasersam run says it
GOAL_VERDICT = ("criteria: FAILED (2 of goal's [criteria])\n"
                "  - success expected, got end_reason='blocked', collisions=0\n"
                "  - goal not reached (end_reason='blocked')")


def blocked_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """A run that stops before a blocked corridor; seed $FAIL_SEED raises; sleeps $SLEEP s."""
    time.sleep(float(os.environ.get("SLEEP", "0")))
    if seed == int(os.environ.get("FAIL_SEED", "2")):
        raise RuntimeError(f"physics exploded at seed {seed}")
    return blocked_metrics(scenario.name, seed)


BLOCKED = f"{__name__}:blocked_episode"


@pytest.fixture
def scenarios(tmp_path: Path) -> list[str]:
    stop = tmp_path / "stop.toml"  # expects the robot to stop: the run holds its criteria
    stop.write_text(SCENARIO.format(name="stop") + BLOCKED_CRITERIA)
    goal = tmp_path / "goal.toml"  # expects the goal: the same run fails them
    goal.write_text(SCENARIO.format(name="goal"))
    return [str(stop), str(goal)]


def _cases(path: Path) -> dict[tuple[str, str], Any]:
    (suite,) = list(JUnitXml.fromfile(str(path)))
    return {(c.classname, c.name): c for c in suite}


def _kinds(cases: dict[tuple[str, str], Any]) -> dict[tuple[str, str], str]:
    return {k: type(c.result[0]).__name__ if c.result else "passed" for k, c in cases.items()}


def test_one_case_per_episode_with_the_reasons(scenarios: list[str], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    xml = tmp_path / "ci" / "out.xml"  # its folder is made
    args = ["sweep", *scenarios, "--seeds", "0:3", "--out", str(tmp_path / "o"), "--no-progress",
            "--episode-fn", BLOCKED, "--junit-xml", str(xml)]
    assert cli_main(args) == 1  # seed 2 raised
    assert f"JUnit report: {xml}" in capsys.readouterr().out
    (suite,) = list(JUnitXml.fromfile(str(xml)))
    assert (suite.name, suite.tests, suite.failures, suite.errors) == ("lasersam sweep", 6, 2, 2)
    cases = _cases(xml)
    assert _kinds(cases) == {("goal", "seed0"): "Failure", ("goal", "seed1"): "Failure",
                             ("goal", "seed2"): "Error", ("stop", "seed0"): "passed",
                             ("stop", "seed1"): "passed", ("stop", "seed2"): "Error"}
    failure = cases["goal", "seed1"].result[0]
    assert isinstance(failure, Failure) and failure.type == "criteria"
    assert failure.message == ("criteria: FAILED (2 of goal's [criteria]): success expected, got "
                               "end_reason='blocked', collisions=0; goal not reached "
                               "(end_reason='blocked')")
    assert failure.text == GOAL_VERDICT + "\nend reason: blocked"
    error = cases["stop", "seed2"].result[0]
    assert isinstance(error, Error) and "physics exploded at seed 2" in error.message
    # a rerun resumes (4 episodes from disk, the 2 failed ones again): the same report
    assert cli_main(args) == 1
    assert _kinds(_cases(xml)) == _kinds(cases)
    assert _cases(xml)["goal", "seed1"].result[0].text == failure.text


def test_the_verdict_is_lasersam_runs(scenarios: list[str]) -> None:
    from sim.commands.run import criteria_verdict
    from sim.config import load_scenario

    metrics = blocked_episode(load_scenario(scenarios[1]), seed=0)
    assert criteria_verdict(metrics, load_scenario(scenarios[1])) == GOAL_VERDICT


def test_report_before_any_result_lists_every_episode_skipped(scenarios: list[str],
                                                              tmp_path: Path) -> None:
    jobs = make_jobs(scenarios, [0, 1])
    report = JUnitReport(tmp_path / "r" / "r.xml", jobs)
    report.add(jobs[0], None, "RuntimeError: boom")
    report.write()
    kinds = _kinds(_cases(tmp_path / "r" / "r.xml"))
    assert kinds == {("goal", "seed0"): "Error", ("goal", "seed1"): "Skipped",
                     ("stop", "seed0"): "Skipped", ("stop", "seed1"): "Skipped"}
    skipped = _cases(tmp_path / "r" / "r.xml")["stop", "seed0"].result[0]
    assert isinstance(skipped, Skipped)
    assert skipped.message == "not run: the sweep has not finished this episode"
    assert [p.name for p in (tmp_path / "r").iterdir()] == ["r.xml"]  # no temporary file left


def test_an_episode_whose_detector_failed_is_an_error_with_its_line(scenarios: list[str],
                                                                    tmp_path: Path) -> None:
    from sim.config import load_scenario

    jobs = make_jobs(scenarios, [0])
    report = JUnitReport(tmp_path / "r.xml", jobs)
    line = "--method bad:make: frame 4: changed has 8 entries, the live cloud 5"
    metrics = blocked_episode(load_scenario(scenarios[1]), seed=0)
    (goal,) = [j for j in jobs if j.scenario_name == "goal"]
    report.add(goal, {"metrics": {**metrics, "end_reason": "detector_error"},
                         "failed": {"kind": "detector_error", "reason": line}}, None)
    report.write()
    error = _cases(tmp_path / "r.xml")["goal", "seed0"].result[0]
    assert isinstance(error, Error)
    assert (error.type, error.message, error.text) == ("detector_error", line, line)


def test_junit_xml_that_is_a_folder_is_refused_before_any_work(
        scenarios: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    rc = cli_main(["sweep", *scenarios, "--seeds", "0:2", "--out", str(out), "--episode-fn",
                   BLOCKED, "--junit-xml", str(tmp_path)])
    assert rc == 2
    assert capsys.readouterr().err.strip() == (f"error: --junit-xml {tmp_path}: is a folder, "
                                               "expected a file name")
    assert not out.exists()


def test_the_report_is_written_as_the_sweep_goes(scenarios: list[str], tmp_path: Path) -> None:
    xml = tmp_path / "live.xml"
    cmd = [sys.executable, "-m", "sim.cli", "sweep", scenarios[0], "--seeds", "0:6",
           "--workers", "1", "--out", str(tmp_path / "o"), "--no-progress",
           "--episode-fn", BLOCKED, "--junit-xml", str(xml)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p),
           "SLEEP": "0.4", "FAIL_SEED": "-1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=default_sigint)
    passed: list[str] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(passed) < 2:
        time.sleep(0.05)
        if xml.exists():  # every version read parses (atomic rewrites)
            passed = [k[1] for k, v in _kinds(_cases(xml)).items() if v == "passed"]
    assert len(passed) >= 2 and proc.poll() is None  # seen while the sweep still ran
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    kinds = _kinds(_cases(xml))
    assert len(kinds) == 6 and 2 <= list(kinds.values()).count("passed") < 6
    assert set(kinds.values()) == {"passed", "Skipped"}


@pytest.mark.slow
def test_a_real_sweep_reports_each_episode(tmp_path: Path) -> None:
    quick = {"repeat": {"timeout_s": 20.0}, "changes": []}
    clear = write_tiny_scenario(tmp_path / "clear.toml", name="clear", **quick)
    late = write_tiny_scenario(tmp_path / "late.toml", name="late", criteria={"max_time_s": 1.0},
                               **quick)
    xml = tmp_path / "out.xml"
    assert cli_main(["sweep", str(clear), str(late), "--seeds", "0:2", "--out",
                     str(tmp_path / "o"), "--no-progress", "--cache-dir",
                     str(tmp_path / "cache"), "--junit-xml", str(xml)]) == 0
    cases = _cases(xml)
    assert _kinds(cases) == {("clear", "seed0"): "passed", ("clear", "seed1"): "passed",
                             ("late", "seed0"): "Failure", ("late", "seed1"): "Failure"}
    text = cases["late", "seed0"].result[0].text
    assert text.startswith("criteria: FAILED (1 of late's [criteria])\n  - episode took ")
    assert text.endswith(" s > max_time_s 1 s\nend reason: goal")
    (props,) = list(cases["clear", "seed1"].iterchildren(Properties))
    props = {p.name: p.value for p in props}
    assert props == {"end_reason": "goal", "success": "True", "scenario_path": str(clear)}
