"""A sweep's jobs: seed selections, (scenario, seed) jobs, their result files and the worker body.

A job's result record also holds whether the scenario's own ``[criteria]`` held
(``criteria: {"passed", "failures"}``, from :func:`~sim.loop.criteria.check_criteria`). Each
episode jitters its changes from its seed (``jitter_m``) unless the job says ``jitter=False``.

A job's result lives at ``<out>/episodes/<scenario name>/seed_<n>.json``; a valid file there
means the job is done (resume). An episode whose detector failed (``end_reason``
``"detector_error"``: it raised, broke the detector contract, ran past
``--detector-timeout-s``, or its factory or ``warm_up`` failed) is recorded there too, with
``"failed": {"kind": "detector_error", "reason": ...}`` beside its metrics; such a record is
counted as failed by the aggregate, and a rerun runs the episode again. :func:`run_job` is
what a worker runs for one job, on either backend: it returns the result record and writes
nothing (the driver writes it).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.config import Scenario, load_scenario
from sim.experiments.sweep.vary import Point, VaryError, apply_point, point_name
from sim.experiments.workers import THREAD_ENV
from sim.io.results import to_jsonable
from sim.logs import collect_warnings
from sim.scenarios import find_scenario, with_default_jitter

DEFAULT_EPISODE_FN = "sim.loop.runner:run_episode"
RESULT_VERSION = 2  # 2: the criteria verdict, jitter


class SweepError(ValueError):
    """Bad sweep input (seed range, duplicate scenario names, unknown backend). Exit code 2."""


@dataclass(frozen=True, order=True)
class EpisodeJob:
    """One episode to run: a scenario file and a seed.

    ``scenario_name`` is the scenario's ``name`` field (it names the result folder);
    ``scenario_digest`` is a hash of the resolved scenario (and of ``jitter``), stored with the
    result so that a rerun after the scenario file changed runs the job again instead of reusing
    a stale result. ``jitter``: the episode jitters its changes (``jitter_m``) from its seed;
    ``jitter_m``: the jitter radius [m] of the changes that have none of their own
    (``--jitter-m``; 0: as written). ``method``: the detector's method spec (``--method``,
    a string resolved in the worker; :mod:`lasersam.detectors`), None for LaserSAM.
    ``point``: the ``--vary`` fields set on the scenario (:mod:`sim.experiments.sweep.vary`;
    ``scenario_name`` then names the point too). ``detector_timeout_s``: the episode's
    ``--detector-timeout-s`` (not in the digest: it changes no result that finishes).
    """

    scenario_name: str
    seed: int
    scenario_path: str = field(compare=False)
    scenario_digest: str = field(compare=False, default="")
    jitter: bool = field(compare=False, default=True)
    jitter_m: float = field(compare=False, default=0.0)
    method: str | None = field(compare=False, default=None)
    point: Point = field(compare=False, default=())
    detector_timeout_s: float | None = field(compare=False, default=None)

    def result_path(self, out_dir: str | Path) -> Path:
        """``<out_dir>/episodes/<scenario_name>/seed_<seed>.json``."""
        return Path(out_dir) / "episodes" / self.scenario_name / f"seed_{self.seed}.json"


def parse_seeds(text: str, option: str = "--seeds") -> list[int]:
    """Parse a seed selection: ``"A:B"`` (``range(A, B)``, B excluded), ``"N"`` or ``"1,4,9"``.

    Raises :class:`SweepError` (one line, naming ``option``: how the user gave it) on anything
    else, on negative seeds, on an empty range and on duplicates.
    """
    s = text.strip()
    if re.fullmatch(r"\d+:\d+", s):
        a, b = (int(x) for x in s.split(":"))
        if b <= a:
            raise SweepError(f"{option} {text!r}: empty range (A:B runs seeds A..B-1, so B > A)")
        return list(range(a, b))
    if re.fullmatch(r"\d+(,\d+)*", s):
        seeds = [int(x) for x in s.split(",")]
        if len(set(seeds)) != len(seeds):
            raise SweepError(f"{option} {text!r}: repeated seed")
        return seeds
    raise SweepError(f"{option} {text!r}: expected A:B (seeds A..B-1), N, or a list like 1,4,9")


def scenario_digest(scenario: Scenario) -> str:
    """SHA-256 (16 hex digits) of the resolved scenario, as JSON with sorted keys."""
    blob = json.dumps(scenario.digest_dump(), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_jobs(scenario_paths: Sequence[str | Path], seeds: Sequence[int], *,
              jitter: bool = True, jitter_m: float = 0.0,
              method: str | None = None, vary: Sequence[Point] = ((),),
              detector_timeout_s: float | None = None) -> list[EpisodeJob]:
    """One job per (scenario, ``--vary`` point, seed), sorted by (scenario name, seed).

    ``jitter=False`` runs the placements as written (``--no-jitter``); ``jitter_m`` > 0 jitters
    every change without its own ``jitter_m`` within that radius [m] (``--jitter-m``);
    ``method``: the detector's method spec (``--method``). All three are part of the digest.

    Each file is loaded and validated first (a :class:`~sim.config.ScenarioError` names a bad
    one); two files with the same scenario ``name`` are an error (they would share a folder).
    """
    if not scenario_paths:
        raise SweepError("no scenario files given")
    if not seeds:
        raise SweepError("no seeds given")
    if not 0.0 <= jitter_m <= 10.0:
        raise SweepError(f"--jitter-m must be in [0, 10] m, got {jitter_m}")
    if jitter_m > 0 and not jitter:
        raise SweepError("--jitter-m and --no-jitter contradict each other: give one")
    jobs: list[EpisodeJob] = []
    names: dict[str, str] = {}
    for arg in scenario_paths:
        path = find_scenario(arg)  # a file, or the name of a shipped scenario
        sc = load_scenario(path)
        if sc.name in names and names[sc.name] != str(path):
            raise SweepError(
                f"scenario name {sc.name!r} is used by both {names[sc.name]} and {path}"
            )
        if sc.name in names:
            continue
        names[sc.name] = str(path)
        for point in vary:
            try:
                sc_p = apply_point(sc, point, str(path))
            except VaryError as exc:
                raise SweepError(str(exc)) from None
            digest = scenario_digest(sc_p) + ("" if jitter else "-nojitter") + (
                f"-jitter{jitter_m:g}" if jitter_m > 0 else "") + (
                f"-method-{method}" if method is not None else "")
            jobs += [EpisodeJob(point_name(sc.name, point), int(s), str(path), digest, jitter,
                                float(jitter_m), method, point, detector_timeout_s)
                     for s in seeds]
    return sorted(jobs)


def load_result(job: EpisodeJob, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored result of ``job`` if its file exists and is valid, else None.

    Valid: parses as JSON, names the same scenario, seed and scenario digest, and holds a
    complete metrics dict (an episode marked ``"complete": false`` is run again) and no
    ``"failed"`` (a failed episode is run again; :func:`load_failed`).
    """
    data = _read_record(job, out_dir)
    if data is None or data.get("failed"):
        return None
    return data


def load_failed(job: EpisodeJob, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored record of ``job`` if it is valid but records a failure (``"failed"``)."""
    data = _read_record(job, out_dir)
    return data if data is not None and data.get("failed") else None


def _read_record(job: EpisodeJob, out_dir: str | Path) -> dict[str, Any] | None:
    path = job.result_path(out_dir)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("metrics"), dict):
        return None
    if (data.get("scenario"), data.get("seed")) != (job.scenario_name, job.seed):
        return None
    if job.scenario_digest and data.get("scenario_digest") != job.scenario_digest:
        return None
    if data["metrics"].get("complete") is False:
        return None
    return data


def pending_jobs(jobs: Sequence[EpisodeJob], out_dir: str | Path) -> list[EpisodeJob]:
    """The jobs that have no valid result file under ``out_dir`` yet."""
    return [j for j in jobs if load_result(j, out_dir) is None]


def episode_scenario(job: EpisodeJob) -> Scenario:
    """The scenario the episode of ``job`` runs: ``run_episode(seed=n)`` sets ``seed = n``."""
    return job_scenario(job).model_copy(update={"seed": job.seed})


def job_scenario(job: EpisodeJob) -> Scenario:
    """The job's scenario file with its ``--vary`` point and ``--jitter-m`` (seed as written)."""
    sc = apply_point(load_scenario(job.scenario_path), job.point, job.scenario_path)
    return with_default_jitter(sc, job.jitter_m) if job.jitter and job.jitter_m > 0 else sc


def shared_teaches(jobs: Sequence[EpisodeJob]) -> list[EpisodeJob]:
    """One job per teach that two or more of ``jobs`` need (same ``teach_hash``).

    Those teaches are computed once before dispatch so that workers do not wait on each
    other's teach (the cache's lock would make them). A teach needed by one job only is left to
    its worker, where it runs in parallel with the others.
    """
    by_hash: dict[str, list[EpisodeJob]] = {}
    for job in jobs:
        by_hash.setdefault(episode_scenario(job).teach_hash(), []).append(job)
    return [group[0] for group in by_hash.values() if len(group) > 1]


def criteria_verdict(metrics: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
    """``{"passed": bool, "failures": [str, ...]}``: the scenario's ``[criteria]`` on metrics."""
    from sim.loop.criteria import check_criteria

    failures = check_criteria(metrics, scenario.criteria)
    return {"passed": not failures, "failures": failures}


def resolve_episode_fn(spec: str) -> Callable[..., dict[str, Any]]:
    """Import ``"package.module:function"`` and return the function (SweepError if not found)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise SweepError(f"episode function {spec!r}: expected 'module:function'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise SweepError(
            f"episode function {spec!r}: cannot import {module_name} ({exc})"
        ) from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise SweepError(f"episode function {spec!r}: {module_name} has no function {attr!r}")
    return fn


def run_job(
    job: EpisodeJob,
    episode_fn: str = DEFAULT_EPISODE_FN,
    cache_dir: str | None = None,
    runs_dir: str | None = None,
) -> dict[str, Any]:
    """Run one episode and return its result record (JSON types only; nothing is written here).

    A worker's body: it sets :data:`~sim.experiments.workers.THREAD_ENV` (one BLAS thread) in
    the process's environment first; :func:`episode_record` is the rest.

    Args:
        job: the scenario file and seed.
        episode_fn: import spec of the episode function (signature of ``run_episode``).
        cache_dir: teach cache folder passed through to the episode function.
        runs_dir: if given, the episode's own output folder is ``<runs_dir>/<name>/seed_<n>``
            (frames.jsonl, metrics.json, trajectory.png); else the episode writes nothing.

    Returns:
        ``{"version", "scenario", "seed", "scenario_path", "scenario_digest", "metrics",
        "criteria", "wall_s", "worker_pid", "warnings"}`` (and ``"vary"``, ``{field: value}``,
        for a job of a ``--vary`` point; ``"failed"``, ``{"kind": "detector_error", "reason"}``,
        for an episode that ended with ``"detector_error"``); ``criteria`` is
        :func:`criteria_verdict`; ``wall_s`` and ``worker_pid`` are wall-clock/host facts;
        ``warnings``: the episode's warnings, ``[{"message", "count"}]`` per kind
        (:func:`sim.logs.collect_warnings`), which the sweep does not print.
    """
    os.environ.update(THREAD_ENV)
    return episode_record(job, episode_fn, cache_dir, runs_dir)


def episode_record(
    job: EpisodeJob,
    episode_fn: str = DEFAULT_EPISODE_FN,
    cache_dir: str | None = None,
    runs_dir: str | None = None,
) -> dict[str, Any]:
    """:func:`run_job` in the calling process as it is: its environment is left alone.

    What the pytest plugin (:mod:`sim.pytest_plugin`) runs for each item.
    """
    fn = resolve_episode_fn(episode_fn)
    scenario = job_scenario(job)
    out = None if runs_dir is None else Path(runs_dir) / job.scenario_name / f"seed_{job.seed}"
    t0 = time.perf_counter()
    # jitter (method) is passed only when off (set), so an episode function without the
    # argument still works
    with collect_warnings() as caught:  # into the record, not onto the sweep's stderr
        metrics = fn(
            scenario,
            seed=job.seed,
            out_dir=out,
            progress=False,
            frame_panels=False,
            cache_dir=cache_dir,
            **({} if job.jitter else {"jitter": False}),
            **({} if job.method is None else {"method": job.method}),
            **({} if job.detector_timeout_s is None
               else {"detector_timeout_s": job.detector_timeout_s}),
        )
    wall = time.perf_counter() - t0
    if not isinstance(metrics, dict):
        raise TypeError(f"{episode_fn} returned {type(metrics).__name__}, expected a metrics dict")
    failed = None
    if metrics.get("end_reason") == "detector_error":
        err = metrics.get("detector_error") or {}
        failed = {"kind": "detector_error",
                  "reason": str(err.get("reason", "the detector failed"))}
    return {
        "version": RESULT_VERSION,
        "scenario": job.scenario_name,
        "seed": job.seed,
        "scenario_path": job.scenario_path,
        "scenario_digest": job.scenario_digest,
        "metrics": to_jsonable(metrics),
        "criteria": criteria_verdict(to_jsonable(metrics), scenario),
        "wall_s": wall,
        "worker_pid": os.getpid(),
        "warnings": caught.records(),
        **({} if job.method is None else {"method": job.method}),
        **({"vary": dict(job.point)} if job.point else {}),
        **({} if failed is None else {"failed": failed}),
    }
