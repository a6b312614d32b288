"""The pytest plugin (sim.pytest_plugin): users' scenario folders as tests, run by pytester."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

# imported here so that pytester's in-process runs find them in sys.modules: it drops the
# modules a run imported when the run ends, and mujoco, numba and OMPL (whose nanobind reports
# "leaks" at exit when imported twice) would be imported again by each run
import numba  # noqa: F401
import ompl.base  # noqa: F401
import ompl.geometric  # noqa: F401
import ompl.util  # noqa: F401
import pytest
from scenario_factories import write_tiny_scenario

import sim.commands.check  # noqa: F401
import sim.config.checks  # noqa: F401
import sim.loop.runner  # noqa: F401
from sim.cli import main as cli_main
from sim.commands.run import criteria_verdict
from sim.config import load_scenario
from sim.experiments.sweep.jobs import episode_scenario, make_jobs
from sim.scenarios import jittered_episode

pytest_plugins = ["pytester"]

PLUGIN = ("-p", "sim.pytest_plugin")
# path options as --opt=PATH: pytest counts a separate existing path among the arguments that
# decide the rootdir (and so the node ids) before it knows a plugin's options
QUICK = {"repeat": {"timeout_s": 20.0}}  # the tiny route takes about 5 s of sim time
# a cone 4 m beside the route, jittered within 0.5 m per seed: never in the way
ASIDE = [{"type": "cone", "along": [3.0, 4.0], "jitter_m": 0.5}]


def _clear(folder: Path) -> Path:
    return write_tiny_scenario(folder / "clear.toml", name="clear", changes=ASIDE,
                               criteria={"min_changes_avoided": 0}, **QUICK)


def _unmeetable(folder: Path) -> Path:  # the route takes longer than 1 s
    return write_tiny_scenario(folder / "unmeetable.toml", name="unmeetable", changes=[],
                               criteria={"max_time_s": 1.0}, **QUICK)


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("teach_cache")


def test_without_the_option_the_plugin_collects_nothing(pytester: pytest.Pytester) -> None:
    _clear(pytester.path)
    _unmeetable(pytester.path)
    pytester.makepyfile(test_plain="def test_plain():\n    assert True\n")
    result = pytester.runpytest(*PLUGIN, "-v")
    result.assert_outcomes(passed=1)
    assert [n for n in result.outlines if "::" in n] == [
        "test_plain.py::test_plain PASSED                                         [100%]"]
    assert not any(line.startswith("lasersam:") for line in result.outlines)  # no header
    assert not (pytester.path / ".lasersam_cache").exists()  # no folder made either


def test_items_are_file_and_seed_from_the_option_or_the_ini(pytester: pytest.Pytester,
                                                           cache: Path) -> None:
    _clear(pytester.mkdir("scenarios"))
    _unmeetable(pytester.path / "scenarios")
    pytester.makepyprojecttoml("[tool.pytest.ini_options]\naddopts = '-ra'\n")  # no scenario
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0:2", "--collect-only", "-q",
                                f"--lasersam-cache-dir={cache}")
    assert result.ret == pytest.ExitCode.OK
    assert result.outlines[:4] == ["scenarios/clear.toml::seed0", "scenarios/clear.toml::seed1",
                                   "scenarios/unmeetable.toml::seed0",
                                   "scenarios/unmeetable.toml::seed1"]
    pytester.makepyprojecttoml("[tool.pytest.ini_options]\nlasersam_seeds = '4,7'\n"
                               "lasersam_files = ['c*.toml']\n")
    result = pytester.runpytest(*PLUGIN, "--collect-only", "-q", "-m", "lasersam",
                                f"--lasersam-cache-dir={cache}")
    assert result.outlines[:3] == ["scenarios/clear.toml::seed4", "scenarios/clear.toml::seed7",
                                   ""]
    result = pytester.runpytest(*PLUGIN, "--collect-only", "-q", "scenarios/unmeetable.toml",
                                f"--lasersam-cache-dir={cache}")  # named: whatever the patterns
    assert result.outlines[:3] == ["scenarios/unmeetable.toml::seed4",
                                   "scenarios/unmeetable.toml::seed7", ""]


@pytest.mark.slow
def test_each_episode_passes_or_fails_by_its_criteria(pytester: pytest.Pytester,
                                                      cache: Path) -> None:
    clear, unmeetable = _clear(pytester.path), _unmeetable(pytester.path)
    out = pytester.path / "runs"
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0:2", f"--lasersam-cache-dir={cache}",
                                f"--lasersam-out={out}", "-rf")
    result.assert_outcomes(passed=2, failed=2)
    outcomes = {r.nodeid: r.outcome for r in result.reprec.getreports("pytest_runtest_logreport")
                if r.when == "call"}
    assert outcomes == {"clear.toml::seed0": "passed", "clear.toml::seed1": "passed",
                        "unmeetable.toml::seed0": "failed", "unmeetable.toml::seed1": "failed"}
    text = result.stdout.str()
    for seed in (0, 1):
        metrics = json.loads((out / "unmeetable" / f"seed_{seed}" / "metrics.json").read_text())
        verdict = criteria_verdict(metrics, load_scenario(unmeetable))  # as lasersam run says
        assert verdict == ("criteria: FAILED (1 of unmeetable's [criteria])\n"
                           f"  - episode took {metrics['sim_time_s']:.1f} s > max_time_s 1 s")
        assert verdict in text
        assert f"run folder: {out / 'unmeetable' / f'seed_{seed}'}" in text
        # the episode a sweep of this seed runs: the change jittered from the seed
        (job,) = make_jobs([clear], [seed])
        ran = json.loads((out / "clear" / f"seed_{seed}" / "config.json").read_text())
        want = jittered_episode(episode_scenario(job)).changes[0].along
        assert tuple(ran["changes"][0]["along"]) == pytest.approx(want)
        assert want != pytest.approx((3.0, 4.0))
    result.stdout.fnmatch_lines(["FAILED unmeetable.toml::seed0 - Failed: criteria: FAILED*"])


def test_a_bad_scenario_file_is_a_collection_error_in_checks_words(
        pytester: pytest.Pytester, cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _clear(pytester.path)
    bad = write_tiny_scenario(pytester.path / "bad.toml", name="bad",
                              lidar={"beams": "x", "columns": 64})
    assert cli_main(["check", str(bad)]) == 2
    (check_line,) = capsys.readouterr().err.splitlines()
    assert check_line == f'error: {bad}: lidar.beams: expected a whole number, got "x"'
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0:2",
                                f"--lasersam-cache-dir={cache}")
    assert result.ret == pytest.ExitCode.INTERRUPTED
    result.stdout.fnmatch_lines(["*ERROR collecting bad.toml*", check_line,
                                 "*Interrupted: 1 error during collection*"])
    assert "Traceback" not in result.stdout.str()


def test_two_files_of_one_scenario_name_and_a_bad_method_are_collection_errors(
        pytester: pytest.Pytester, cache: Path) -> None:
    _clear(pytester.path)
    again = write_tiny_scenario(pytester.path / "again.toml", name="clear", **QUICK)
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0", "--collect-only",
                                f"--lasersam-cache-dir={cache}")
    assert result.ret == pytest.ExitCode.INTERRUPTED
    result.stdout.fnmatch_lines([f"error: {pytester.path / 'clear.toml'}: name: scenario name "
                                 f"'clear' is also used by {again}"])
    again.unlink()
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0", "--collect-only",
                                f"--lasersam-cache-dir={cache}",
                                "--lasersam-method", "no_such_detector")
    assert result.ret == pytest.ExitCode.INTERRUPTED
    result.stdout.fnmatch_lines(["error: --lasersam-method: *no_such_detector*"])


@pytest.mark.parametrize(("args", "line"), [
    (["--lasersam-seeds", "3:1"],
     "ERROR: --lasersam-seeds '3:1': empty range (A:B runs seeds A..B-1, so B > A)"),
    (["--lasersam-seeds", "0:2", "--lasersam-jitter-m", "11"],
     "ERROR: --lasersam-jitter-m must be in [0, 10] m, got 11"),
    (["--lasersam-seeds", "0:2", "--lasersam-jitter-m", "1", "--lasersam-no-jitter"],
     "ERROR: --lasersam-jitter-m and --lasersam-no-jitter contradict each other: give one"),
])
def test_bad_options_are_one_line_usage_errors(pytester: pytest.Pytester, cache: Path,
                                               args: list[str], line: str) -> None:
    _clear(pytester.path)
    result = pytester.runpytest(*PLUGIN, *args, f"--lasersam-cache-dir={cache}")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert [ln for ln in result.errlines if ln] == [line]


def test_importing_the_plugin_imports_no_simulator() -> None:
    # every pytest run of an environment with the testbed installed imports the plugin
    code = ("import sys, sim.pytest_plugin; print(sorted(m for m in ('mujoco', 'numba', "
            "'sim.config', 'sim.loop.runner', 'lasersam') if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.slow
def test_an_episode_that_cannot_run_fails_with_its_error(pytester: pytest.Pytester,
                                                         cache: Path) -> None:
    missing = pytester.path / "no_such_sam.pth"
    write_tiny_scenario(pytester.path / "sam.toml", name="sam", changes=[],
                        perception={"segmenter": "sam_vit_b", "checkpoint": str(missing)},
                        **QUICK)
    result = pytester.runpytest(*PLUGIN, "--lasersam-seeds", "0",
                                f"--lasersam-cache-dir={cache}")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*sam seed 0*",
                                 f"error: perception: SAM checkpoint '{missing}' does not exist*"])
    assert "Traceback" not in result.stdout.str()
    assert "During handling" not in result.stdout.str()
