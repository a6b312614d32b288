"""The sweep driver: run the pending jobs on a backend, write each result as it arrives.

Results are written atomically (temp file + ``os.replace``), so a sweep stopped at any moment
(Ctrl-C, SIGKILL, a crash) leaves only complete result files, and a rerun runs only the jobs
without one (resume). ``<out>/aggregate.json`` is rewritten at the end from all results on disk.
An episode whose detector failed is written with its ``"failed"`` reason and counted failed
(:mod:`~sim.experiments.sweep.jobs`); one that raised writes nothing; both are run again by a
rerun.
A JUnit report (``junit_xml``, :mod:`sim.experiments.sweep.junit`) is rewritten after each
episode and at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from sim.experiments.sweep.backends import import_ray, run_process_backend, run_ray_backend
from sim.experiments.sweep.jobs import (
    DEFAULT_EPISODE_FN,
    EpisodeJob,
    SweepError,
    episode_scenario,
    load_failed,
    load_result,
    make_jobs,
    pending_jobs,
    resolve_episode_fn,
    shared_teaches,
)
from sim.experiments.sweep.junit import JUnitReport
from sim.experiments.sweep.stats import aggregate
from sim.experiments.sweep.vary import Point
from sim.io.results import write_json_atomic
from sim.progress import progress_bar
from sim.teach.cache import teach_all

Backend = Literal["process", "ray"]


@dataclass
class SweepOutcome:
    """What one call of :func:`run_sweep` did.

    ran: jobs run in this call (in completion order); skipped: jobs whose valid result was
    already on disk; failed: (job, one-line error) of episodes that raised (no result file is
    written for them) or whose detector failed (their record says ``"failed"``): a rerun tries
    them again; aggregate: the aggregate of all results on disk for the sweep's jobs; wall_s:
    this call's wall time.
    """

    ran: list[EpisodeJob]
    skipped: list[EpisodeJob]
    failed: list[tuple[EpisodeJob, str]]
    aggregate: dict[str, Any]
    wall_s: float


class _Recorder:
    """Writes each result as it arrives and keeps the tally (and the progress bar)."""

    def __init__(self, out_dir: Path, bar: Any, junit: JUnitReport | None = None) -> None:
        self.out_dir, self.bar, self.junit = out_dir, bar, junit
        self.ran: list[EpisodeJob] = []
        self.failed: list[tuple[EpisodeJob, str]] = []

    def __call__(self, job: EpisodeJob, result: dict[str, Any] | None, error: str | None) -> None:
        if result is not None and result.get("failed"):  # recorded, counted failed
            write_json_atomic(job.result_path(self.out_dir), result)
            self.failed.append((job, str(result["failed"]["reason"])))
            if self.bar is not None:
                self.bar.write(f"episode {job.scenario_name} seed {job.seed} failed: "
                               f"{self.failed[-1][1]}")
        elif result is not None:
            write_json_atomic(job.result_path(self.out_dir), result)
            self.ran.append(job)
        else:
            self.failed.append((job, str(error).splitlines()[0] if error else "unknown error"))
            if self.bar is not None:
                msg = f"episode {job.scenario_name} seed {job.seed} failed: {self.failed[-1][1]}"
                self.bar.write(msg)
        if self.junit is not None:
            self.junit.add(job, result, self.failed[-1][1] if result is None else None)
            self.junit.write()
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(failed=len(self.failed))


def run_sweep(
    scenario_paths: Sequence[str | Path],
    seeds: Sequence[int],
    out_dir: str | Path,
    *,
    workers: int = 1,
    backend: Backend = "process",
    ray_address: str | None = None,
    episode_fn: str = DEFAULT_EPISODE_FN,
    cache_dir: str | Path | None = None,
    runs_dir: str | Path | None = None,
    progress: bool = True,
    prefetch_teach: bool = True,
    jitter: bool = True,
    jitter_m: float = 0.0,
    method: str | None = None,
    vary: Sequence[Point] = ((),),
    detector_timeout_s: float | None = None,
    junit_xml: str | Path | None = None,
) -> SweepOutcome:
    """Run every (scenario, seed) episode that has no valid result under ``out_dir`` yet.

    Each result is written atomically as it arrives; at the end (also after a partial run that
    ends normally) ``<out_dir>/aggregate.json`` is rewritten from all results on disk. On
    Ctrl-C the finished results stay on disk and ``KeyboardInterrupt`` propagates (the CLI
    exits 130). Backends: :mod:`sim.experiments.sweep.backends`; the arguments of each job:
    :func:`~sim.experiments.sweep.jobs.run_job`. ``prefetch_teach`` computes the teaches that
    several jobs share before dispatch (:func:`~sim.experiments.sweep.jobs.shared_teaches`),
    on up to ``workers`` processes. ``jitter=False``: the changes as written (``--no-jitter``);
    ``jitter_m``: the jitter radius of changes without their own (``--jitter-m``);
    ``method``: the detector's method spec (``--method``), resolved in each worker; ``vary``:
    the ``--vary`` points (:mod:`sim.experiments.sweep.vary`), each scenario run at each;
    ``detector_timeout_s``: each frame's ``detect`` is waited for at most this long [s]
    (``--detector-timeout-s``): a stuck one fails its episode, the others go on.
    ``junit_xml``: a JUnit report of every episode (:mod:`sim.experiments.sweep.junit`),
    rewritten after each and at the end (also on Ctrl-C).
    """
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    if detector_timeout_s is not None and not detector_timeout_s > 0:
        raise SweepError(f"--detector-timeout-s must be > 0, got {detector_timeout_s}")
    if backend not in ("process", "ray"):
        raise SweepError(f"unknown backend {backend!r} (process or ray)")
    if backend == "ray":
        import_ray()  # fail before any work, with the install hint
    resolve_episode_fn(episode_fn)  # fail early on a bad spec
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    jobs = make_jobs(scenario_paths, seeds, jitter=jitter, jitter_m=jitter_m, method=method,
                     vary=vary, detector_timeout_s=detector_timeout_s)
    todo = pending_jobs(jobs, out_dir)
    todo_set = set(todo)
    skipped = [j for j in jobs if j not in todo_set]
    cache = None if cache_dir is None else str(cache_dir)
    runs = None if runs_dir is None else str(runs_dir)
    bar = None
    if progress:
        bar = progress_bar(total=len(jobs), initial=len(skipped), unit="ep", desc="sweep",
                           file=sys.stderr)
    junit = None if junit_xml is None else JUnitReport(junit_xml, jobs)
    if junit is not None:
        for job in skipped:
            junit.add(job, load_result(job, out_dir), None)
        junit.write()
    record = _Recorder(out_dir, bar, junit)
    try:
        if todo and prefetch_teach:
            teach_all([episode_scenario(j) for j in shared_teaches(todo)], workers, cache)
        if todo and backend == "process":
            run_process_backend(todo, workers, (episode_fn, cache, runs), record)
        elif todo:
            run_ray_backend(todo, workers, (episode_fn, cache, runs), record, ray_address)
    finally:
        if bar is not None:
            bar.close()
        if junit is not None:
            junit.write()
    results = [r for r in (load_result(j, out_dir) for j in jobs) if r is not None]
    failed = [r for r in (load_failed(j, out_dir) for j in jobs) if r is not None]
    agg = aggregate(results, expected=jobs, failed=failed)
    write_json_atomic(out_dir / "aggregate.json", agg)
    return SweepOutcome(record.ran, skipped, record.failed, agg, time.perf_counter() - t0)
