"""A pytest plugin: a folder of scenario files as tests, one item per file and seed.

Installed with the testbed (entry point ``pytest11``) and idle unless asked: without
``--lasersam-seeds A:B`` (or the ``lasersam_seeds`` ini option) it adds nothing to a test run
but its options. With it, every file pytest visits that matches the ``lasersam_files`` ini
patterns (default ``*.toml``; ``pyproject.toml`` never, a file named on the command line
always) is a scenario file (the schema of :mod:`sim.config`), and each seed one item,
``<file>::seed<n>``. An item runs the episode the way ``lasersam sweep`` runs it (the same job,
:func:`sim.experiments.sweep.jobs.make_jobs`: the seed sets ``seed`` and draws the jitter of
the changes, ``--lasersam-jitter-m`` and ``--lasersam-no-jitter`` as sweep's ``--jitter-m``
and ``--no-jitter``) and passes when the scenario's own ``[criteria]`` hold. A failure is
worded as ``lasersam run`` prints it (:func:`sim.loop.criteria.verdict_text`, then the run's
summary table); an episode that cannot run fails with its one-line ``error: ...``. A file that
``lasersam check`` rejects is a collection error with ``lasersam check``'s line.

Options: ``--lasersam-cache-dir`` (the teach cache, default as ``lasersam run``'s),
``--lasersam-out DIR`` (each episode's run folder, ``DIR/<scenario>/seed_<n>``, as
``lasersam sweep --keep-runs``; default: none kept), ``--lasersam-method SPEC`` (drive with
another detector, :mod:`lasersam.detectors`). Items carry the ``lasersam`` marker and the
``end_reason`` (and ``run_dir``) as user properties (pytest's ``--junitxml`` writes them).

Every pytest run where the testbed is installed imports this module: it imports only the
``sim`` package (numpy, gymnasium), the simulator only when asked to collect. The entry point
is named as the module, so ``-p sim.pytest_plugin`` works installed or not and
``-p no:sim.pytest_plugin`` turns the plugin off. Give path options as ``--opt=PATH``: pytest
counts a separate existing path among the arguments that decide its rootdir (and so the node
ids) before it knows a plugin's options.
"""

from __future__ import annotations

import contextlib
import fnmatch
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

#: Files never taken for scenario files unless named on the command line.
NOT_SCENARIOS = frozenset({"pyproject.toml"})


@dataclass
class Settings:
    """What the options asked for (``None`` in the stash: the plugin is idle)."""

    seeds: list[int]
    cache_dir: Path | None = None
    out: Path | None = None
    jitter: bool = True
    jitter_m: float = 0.0
    method: str | None = None
    patterns: list[str] = field(default_factory=lambda: ["*.toml"])
    names: dict[str, Path] = field(default_factory=dict)  # scenario name -> its file
    method_error: str | None = None  # --lasersam-method's error, once checked
    method_checked: bool = False


SETTINGS = pytest.StashKey[Settings]()


def pytest_addoption(parser: pytest.Parser) -> None:
    """The ``lasersam`` option group and the ini options."""
    g = parser.getgroup("lasersam", "LaserSAM scenario suites (scenario files as tests)")
    g.addoption("--lasersam-seeds", default=None, metavar="A:B",
                help="collect scenario files (*.toml) as tests, one item per seed: A:B runs "
                     "seeds A..B-1, also N or a list 1,4,9 (as lasersam sweep --seeds); "
                     "without it (or the lasersam_seeds ini option) nothing is collected")
    g.addoption("--lasersam-cache-dir", default=None, metavar="DIR",
                help="teach cache folder (default $LASERSAM_CACHE or ./.lasersam_cache)")
    g.addoption("--lasersam-out", default=None, metavar="DIR",
                help="keep each episode's run folder as DIR/<scenario>/seed_<n> "
                     "(metrics.json, frames.jsonl, trajectory.png)")
    g.addoption("--lasersam-jitter-m", type=float, default=0.0, metavar="M",
                help="randomise every change without a jitter_m of its own within M m, drawn "
                     "from each seed (0-10; as lasersam sweep --jitter-m)")
    g.addoption("--lasersam-no-jitter", action="store_true",
                help="place the changes exactly as written (ignore each change's jitter_m)")
    g.addoption("--lasersam-method", default=None, metavar="SPEC",
                help="drive every episode with this detector instead of LaserSAM (as "
                     "lasersam sweep --method)")
    parser.addini("lasersam_seeds", "seeds of the scenario files when --lasersam-seeds is not "
                                    "given (A:B, N or 1,4,9; empty: collect none)")
    parser.addini("lasersam_files", "file name patterns of scenario files (default *.toml)",
                  type="args", default=["*.toml"])


def pytest_configure(config: pytest.Config) -> None:
    """Read the options; a bad one is a usage error (one line) before any collection."""
    from_flag = config.getoption("lasersam_seeds")
    text = from_flag if from_flag is not None else config.getini("lasersam_seeds")
    if not text:
        return
    settings = _settings(config, str(text), "--lasersam-seeds" if from_flag is not None
                         else "lasersam_seeds")
    config.stash[SETTINGS] = settings
    config.addinivalue_line(
        "markers", "lasersam: a scenario file's episode (collected by sim.pytest_plugin)")


def _settings(config: pytest.Config, text: str, option: str) -> Settings:
    from sim.experiments.sweep.jobs import SweepError, parse_seeds
    from sim.io.outdir import OutputPathError, prepare_dir
    from sim.teach.cache import cache_root

    here = Path(config.invocation_params.dir)
    jitter_m = float(config.getoption("lasersam_jitter_m"))
    jitter = not config.getoption("lasersam_no_jitter")
    if not 0.0 <= jitter_m <= 10.0:
        raise pytest.UsageError(f"--lasersam-jitter-m must be in [0, 10] m, got {jitter_m:g}")
    if jitter_m > 0 and not jitter:
        raise pytest.UsageError("--lasersam-jitter-m and --lasersam-no-jitter contradict each "
                                "other: give one")
    cache = config.getoption("lasersam_cache_dir")
    out = config.getoption("lasersam_out")
    try:
        seeds = parse_seeds(text, option)
        cache_dir = None if cache is None else here / cache
        prepare_dir(cache_root(cache_dir), "--lasersam-cache-dir")
        out_dir = None if out is None else prepare_dir(here / out, "--lasersam-out")
    except (SweepError, OutputPathError) as exc:
        raise pytest.UsageError(str(exc)) from None
    return Settings(seeds, cache_dir, out_dir, jitter, jitter_m,
                    config.getoption("lasersam_method"), list(config.getini("lasersam_files")))


def pytest_report_header(config: pytest.Config) -> str | None:
    """One header line saying what the plugin collects (nothing when idle)."""
    s = config.stash.get(SETTINGS, None)
    if s is None:
        return None
    jitter = "as written" if not s.jitter else (
        f"jittered (--lasersam-jitter-m {s.jitter_m:g})" if s.jitter_m else "jittered")
    return (f"lasersam: scenario files {' '.join(s.patterns)}, seeds {_seed_text(s.seeds)}, "
            f"changes {jitter}" + (f", method {s.method}" if s.method else "")
            + (f", run folders in {s.out}" if s.out else ""))


def _seed_text(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 1:
        return f"{seeds[0]}..{seeds[-1]}"
    return ",".join(map(str, seeds))


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> ScenarioFile | None:
    """A scenario file, when the plugin is asked to collect and the name matches."""
    s = parent.config.stash.get(SETTINGS, None)
    if s is None:
        return None
    if not parent.session.isinitpath(file_path) and (
            file_path.name in NOT_SCENARIOS
            or not any(fnmatch.fnmatch(file_path.name, p) for p in s.patterns)):
        return None
    return ScenarioFile.from_parent(parent, path=file_path)


class ScenarioFile(pytest.File):
    """A scenario file: checked as ``lasersam check`` does, then one item per seed."""

    def collect(self) -> Iterator[ScenarioItem]:
        """Validate the file (a collection error names file, field and reason) and yield items."""
        from sim.commands.check import check_file
        from sim.config import ScenarioError
        from sim.experiments.sweep.jobs import SweepError, make_jobs

        s = self.config.stash[SETTINGS]
        try:
            sc = check_file(str(self.path))
            jobs = make_jobs([self.path], s.seeds, jitter=s.jitter, jitter_m=s.jitter_m,
                             method=s.method)
        except (ScenarioError, SweepError) as exc:
            raise self.CollectError(f"error: {exc}") from None
        other = s.names.setdefault(sc.name, self.path)
        if other != self.path:  # as lasersam sweep: one name, one folder of results
            raise self.CollectError(f"error: {self.path}: name: scenario name {sc.name!r} is "
                                    f"also used by {other}")
        if s.method is not None:
            _check_method(s, sc)
        for job in jobs:
            item = ScenarioItem.from_parent(self, name=f"seed{job.seed}", job=job)
            item.add_marker("lasersam")
            yield item


def _check_method(s: Settings, sc: Any) -> None:
    """Build --lasersam-method's detector once per session: a bad spec fails collection."""
    from lasersam.detectors import DetectorSpecError
    from sim.robot.detectors import check_methods

    if not s.method_checked:
        s.method_checked = True
        try:
            check_methods([s.method], sc.perception, sc.seed)
        except DetectorSpecError as exc:
            s.method_error = f"error: --lasersam-method: {exc}"
    if s.method_error is not None:
        raise ScenarioFile.CollectError(s.method_error)


class ScenarioItem(pytest.Item):
    """One episode: a scenario file at one seed, held to the file's ``[criteria]``."""

    def __init__(self, *, job: Any, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.job = job  # sim.experiments.sweep.jobs.EpisodeJob

    def runtest(self) -> None:
        """Run the episode; fail with the criteria verdict (or the episode's error)."""
        from lasersam.detectors import DetectorSpecError
        from sim.commands.run import summary_table
        from sim.config import ScenarioError
        from sim.experiments.sweep.jobs import episode_record
        from sim.io.outdir import OutputPathError, locked_dir
        from sim.loop.criteria import verdict_text
        from sim.loop.session import EpisodeError

        s, job = self.config.stash[SETTINGS], self.job
        run_dir = None if s.out is None else s.out / job.scenario_name / f"seed_{job.seed}"
        cache = None if s.cache_dir is None else str(s.cache_dir)
        error = None
        try:
            with (contextlib.nullcontext() if run_dir is None
                  else locked_dir(run_dir, "--lasersam-out")):
                record = episode_record(job, cache_dir=cache,
                                        runs_dir=None if s.out is None else str(s.out))
        except (ScenarioError, EpisodeError, OutputPathError, DetectorSpecError) as exc:
            error = f"error: {exc}"  # as lasersam run words it; failed outside the handler
        if error is not None:  # (so that pytest reports no chained exception)
            pytest.fail(error, pytrace=False)
        metrics = record["metrics"]
        self.user_properties.append(("end_reason", metrics.get("end_reason")))
        if run_dir is not None:
            self.user_properties.append(("run_dir", str(run_dir)))
        failures = record["criteria"]["failures"]
        if failures:
            text = [verdict_text(failures, job.scenario_name), "", summary_table(metrics)]
            if run_dir is not None:
                text.append(f"run folder: {run_dir}")
            pytest.fail("\n".join(text), pytrace=False)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        """Where the item comes from: its file, no line, ``<scenario> seed <n>``."""
        return self.path, None, f"{self.job.scenario_name} seed {self.job.seed}"
