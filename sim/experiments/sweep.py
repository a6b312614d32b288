"""Seeded episode sweeps in parallel, resumable, with an aggregate and confidence intervals.

A sweep is a list of jobs ``(scenario file, seed)``. Each job runs one closed-loop episode
(:func:`sim.loop.runner.run_episode` by default) in a worker; the driver writes each result to
``<out>/episodes/<scenario name>/seed_<n>.json`` atomically (temp file + ``os.replace``) as soon
as it arrives, so a sweep killed at any moment leaves only complete result files, and a rerun
skips the jobs whose result file is present and valid (resume). The aggregate is computed from
the result files sorted by (scenario, seed), so it does not depend on completion order, on the
backend or on how many reruns it took.

Backends:

- ``process``: :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` context
  (MuJoCo and OMPL state must never be forked mid-use); workers run with one BLAS/OpenMP thread
  and ignore SIGINT so that Ctrl-C is handled once, by the driver.
- ``ray``: an optional extra (``pip install -e ".[ray]"``); one ``@ray.remote`` task per job
  calling the same worker function, results collected with ``ray.wait`` and written by the
  driver, so a sweep runs unchanged on a cluster (``--ray-address``).

The episode function is named by an import spec ``"module:function"`` (resolved inside the
worker, so nothing heavy is pickled) with the signature of ``run_episode``:
``fn(scenario, *, seed, out_dir, progress, frame_panels, cache_dir) -> dict`` (metrics.json).
``run_episode(seed=n)`` runs the scenario with ``seed = n``, which also seeds the procedural
world, so every seed has its own world and teach (taught by its worker, cached by
``teach_hash``); teaches that several jobs share are computed once before dispatch.
Per-episode results must be deterministic; fields that hold wall-clock measurements are listed
in :data:`WALL_TIME_KEYS` and are left out of comparisons and of the aggregate's figures.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sim.config import Scenario, load_scenario
from sim.io.results import to_jsonable, write_json_atomic

DEFAULT_EPISODE_FN = "sim.loop.runner:run_episode"
Backend = Literal["process", "ray"]
RESULT_VERSION = 1
CONFIDENCE = 0.95

# Environment for single-threaded numeric libraries inside workers (set before they import).
THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
}

# metrics.json keys that hold wall-clock or host facts: excluded from determinism comparisons.
WALL_TIME_KEYS: frozenset[str] = frozenset(
    {
        "timing_ms",
        "timing",
        "realtime_factor",
        "wall_time_s",
        "wall_s",
        "worker_pid",
        "teach_from_cache",  # whether this run found the teach cached: a host fact
    }
)


class SweepError(ValueError):
    """Bad sweep input (seed range, duplicate scenario names, unknown backend). Exit code 2."""


# --------------------------------------------------------------------------- jobs
@dataclass(frozen=True, order=True)
class EpisodeJob:
    """One episode to run: a scenario file and a seed.

    ``scenario_name`` is the scenario's ``name`` field (it names the result folder);
    ``scenario_digest`` is a hash of the resolved scenario, stored with the result so that a
    rerun after the scenario file changed runs the job again instead of reusing a stale result.
    """

    scenario_name: str
    seed: int
    scenario_path: str = field(compare=False)
    scenario_digest: str = field(compare=False, default="")

    def result_path(self, out_dir: str | Path) -> Path:
        """``<out_dir>/episodes/<scenario_name>/seed_<seed>.json``."""
        return Path(out_dir) / "episodes" / self.scenario_name / f"seed_{self.seed}.json"


def parse_seeds(text: str) -> list[int]:
    """Parse a seed selection: ``"A:B"`` (``range(A, B)``, B excluded), ``"N"`` or ``"1,4,9"``.

    Raises :class:`SweepError` (one line) on anything else, on negative seeds, on an empty
    range and on duplicates.
    """
    s = text.strip()
    if re.fullmatch(r"\d+:\d+", s):
        a, b = (int(x) for x in s.split(":"))
        if b <= a:
            raise SweepError(f"--seeds {text!r}: empty range (A:B runs seeds A..B-1, so B > A)")
        return list(range(a, b))
    if re.fullmatch(r"\d+(,\d+)*", s):
        seeds = [int(x) for x in s.split(",")]
        if len(set(seeds)) != len(seeds):
            raise SweepError(f"--seeds {text!r}: repeated seed")
        return seeds
    raise SweepError(f"--seeds {text!r}: expected A:B (seeds A..B-1), N, or a list like 1,4,9")


def scenario_digest(scenario: Scenario) -> str:
    """SHA-256 (16 hex digits) of the resolved scenario, as JSON with sorted keys."""
    blob = json.dumps(scenario.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_jobs(scenario_paths: Sequence[str | Path], seeds: Sequence[int]) -> list[EpisodeJob]:
    """One job per (scenario, seed), sorted by (scenario name, seed).

    Each file is loaded and validated first (a :class:`~sim.config.ScenarioError` names a bad
    one); two files with the same scenario ``name`` are an error (they would share a folder).
    """
    if not scenario_paths:
        raise SweepError("no scenario files given")
    if not seeds:
        raise SweepError("no seeds given")
    jobs: list[EpisodeJob] = []
    names: dict[str, str] = {}
    from sim.scenarios import find_scenario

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
        digest = scenario_digest(sc)
        jobs += [EpisodeJob(sc.name, int(s), str(path), digest) for s in seeds]
    return sorted(jobs)


def load_result(job: EpisodeJob, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored result of ``job`` if its file exists and is valid, else None.

    Valid: parses as JSON, names the same scenario, seed and scenario digest, and holds a
    complete metrics dict (an episode marked ``"complete": false`` is run again).
    """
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


def strip_wall_time(value: Any) -> Any:
    """A copy of a result/metrics structure without the :data:`WALL_TIME_KEYS` (recursive)."""
    if isinstance(value, dict):
        return {k: strip_wall_time(v) for k, v in value.items() if k not in WALL_TIME_KEYS}
    if isinstance(value, list):
        return [strip_wall_time(v) for v in value]
    return value


# --------------------------------------------------------------------------- worker side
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


def _init_worker() -> None:
    """Process-pool initializer: one numeric thread, Ctrl-C handled by the driver only."""
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_job(
    job: EpisodeJob,
    episode_fn: str = DEFAULT_EPISODE_FN,
    cache_dir: str | None = None,
    runs_dir: str | None = None,
) -> dict[str, Any]:
    """Run one episode and return its result record (JSON types only; nothing is written here).

    Args:
        job: the scenario file and seed.
        episode_fn: import spec of the episode function (signature of ``run_episode``).
        cache_dir: teach cache folder passed through to the episode function.
        runs_dir: if given, the episode's own output folder is ``<runs_dir>/<name>/seed_<n>``
            (frames.jsonl, metrics.json, trajectory.png); else the episode writes nothing.

    Returns:
        ``{"version", "scenario", "seed", "scenario_path", "scenario_digest", "metrics",
        "wall_s", "worker_pid"}``; ``wall_s`` and ``worker_pid`` are wall-clock/host facts.
    """
    os.environ.update(THREAD_ENV)
    fn = resolve_episode_fn(episode_fn)
    scenario = load_scenario(job.scenario_path)
    out = None if runs_dir is None else Path(runs_dir) / job.scenario_name / f"seed_{job.seed}"
    t0 = time.perf_counter()
    metrics = fn(
        scenario,
        seed=job.seed,
        out_dir=out,
        progress=False,
        frame_panels=False,
        cache_dir=cache_dir,
    )
    wall = time.perf_counter() - t0
    if not isinstance(metrics, dict):
        raise TypeError(f"{episode_fn} returned {type(metrics).__name__}, expected a metrics dict")
    return {
        "version": RESULT_VERSION,
        "scenario": job.scenario_name,
        "seed": job.seed,
        "scenario_path": job.scenario_path,
        "scenario_digest": job.scenario_digest,
        "metrics": to_jsonable(metrics),
        "wall_s": wall,
        "worker_pid": os.getpid(),
    }


# --------------------------------------------------------------------------- teach prefetch
def episode_scenario(job: EpisodeJob) -> Scenario:
    """The scenario the episode of ``job`` runs: ``run_episode(seed=n)`` sets ``seed = n``."""
    return load_scenario(job.scenario_path).model_copy(update={"seed": job.seed})


def prepare_teach(job: EpisodeJob, cache_dir: str | None) -> None:
    """Compute (or find) the teach of ``job``'s episode in the teach cache, in this process."""
    from sim.teach.cache import load_or_teach

    load_or_teach(episode_scenario(job), cache_dir=cache_dir, progress=False)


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


# --------------------------------------------------------------------------- sweep driver
@dataclass
class SweepOutcome:
    """What one call of :func:`run_sweep` did.

    ran: jobs run in this call (in completion order); skipped: jobs whose valid result was
    already on disk; failed: (job, one-line error) of episodes that raised (no result file is
    written for them, so a rerun tries them again); aggregate: the aggregate of all results on
    disk for the sweep's jobs; wall_s: this call's wall time.
    """

    ran: list[EpisodeJob]
    skipped: list[EpisodeJob]
    failed: list[tuple[EpisodeJob, str]]
    aggregate: dict[str, Any]
    wall_s: float


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """Set :data:`THREAD_ENV` in this process's environment (inherited by spawned workers)."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


MAX_POOL_RESTARTS = 2  # a worker that dies (segfault, OOM kill) breaks the pool: retry its jobs


def _run_process_backend(
    jobs: Sequence[EpisodeJob],
    workers: int,
    job_args: tuple[str, str | None, str | None],
    on_done: Callable[[EpisodeJob, dict[str, Any] | None, str | None], None],
) -> None:
    """Run ``jobs`` on a spawn process pool; call ``on_done(job, result, error)`` as each ends.

    A worker process that dies mid-episode breaks the whole pool (every unfinished future
    fails with ``BrokenProcessPool``, guilty or not); those jobs are run again on a fresh pool,
    up to :data:`MAX_POOL_RESTARTS` times, and finally each on a pool of its own, so that only
    the job that really kills its worker is reported failed.
    """
    todo = list(jobs)
    for _ in range(MAX_POOL_RESTARTS):
        todo = _run_pool_once(todo, workers, job_args, on_done, last=False)
        if not todo:
            return
    for job in todo:
        _run_pool_once([job], 1, job_args, on_done, last=True)


def _run_pool_once(
    jobs: Sequence[EpisodeJob],
    workers: int,
    job_args: tuple[str, str | None, str | None],
    on_done: Callable[[EpisodeJob, dict[str, Any] | None, str | None], None],
    last: bool,
) -> list[EpisodeJob]:
    """One pool over ``jobs``; returns the jobs lost to a broken pool (if not ``last``)."""
    broken: list[EpisodeJob] = []
    with _thread_env():
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_init_worker
        )
        futures: dict[Future[dict[str, Any]], EpisodeJob] = {}
        try:
            futures = {pool.submit(run_job, job, *job_args): job for job in jobs}
            remaining = set(futures)
            while remaining:
                done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=lambda f: futures[f]):
                    exc = fut.exception()
                    if exc is None:
                        on_done(futures[fut], fut.result(), None)
                    elif isinstance(exc, BrokenProcessPool) and not last:
                        broken.append(futures[fut])
                    else:
                        on_done(futures[fut], None, f"{type(exc).__name__}: {exc}")
        except BaseException:
            # Ctrl-C or a driver error: drop queued jobs and stop the running ones now; the
            # results already written stay on disk.
            for fut in futures:
                fut.cancel()
            procs = list(getattr(pool, "_processes", {}).values())  # no public API for this
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(timeout=5)
            raise
        pool.shutdown(wait=True)
    return sorted(broken)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SweepError(
            'the ray backend needs Ray: pip install -e ".[ray]" (or use --backend process)'
        ) from None
    return ray


def _ray_run_job(
    job: EpisodeJob, episode_fn: str, cache_dir: str | None, runs_dir: str | None
) -> dict[str, Any]:
    """Body of the Ray task: the same worker function as the process backend."""
    return run_job(job, episode_fn, cache_dir, runs_dir)


def _run_ray_backend(
    jobs: Sequence[EpisodeJob],
    workers: int,
    job_args: tuple[str, str | None, str | None],
    on_done: Callable[[EpisodeJob, dict[str, Any] | None, str | None], None],
    address: str | None,
) -> None:
    """Run ``jobs`` as Ray tasks (local single node, or the cluster at ``address``)."""
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            # Local workers get the driver's import path, as spawned processes do.
            env = {**THREAD_ENV, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": env},
            )
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_run_job)
    refs: dict[Any, EpisodeJob] = {}
    try:
        refs = {task.remote(job, *job_args): job for job in jobs}
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1)
            for ref in done:
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:  # task raised, or its worker died
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    on_done(refs[ref], None, f"{type(cause).__name__}: {cause}")
                else:
                    on_done(refs[ref], result, None)
    except BaseException:
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()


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
) -> SweepOutcome:
    """Run every (scenario, seed) episode that has no valid result under ``out_dir`` yet.

    Each result is written atomically as it arrives; at the end (also after a partial run that
    ends normally) ``<out_dir>/aggregate.json`` is rewritten from all results on disk. On
    Ctrl-C the finished results stay on disk and ``KeyboardInterrupt`` propagates (the CLI
    exits 130). See the module docstring for the backends and ``run_job`` for the arguments;
    ``prefetch_teach`` computes the teaches that several jobs share before dispatch
    (:func:`shared_teaches`).
    """
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    if backend not in ("process", "ray"):
        raise SweepError(f"unknown backend {backend!r} (process or ray)")
    if backend == "ray":
        _import_ray()  # fail before any work, with the install hint
    resolve_episode_fn(episode_fn)  # fail early on a bad spec
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    jobs = make_jobs(scenario_paths, seeds)
    todo = pending_jobs(jobs, out_dir)
    todo_set = set(todo)
    skipped = [j for j in jobs if j not in todo_set]
    cache = None if cache_dir is None else str(cache_dir)
    runs = None if runs_dir is None else str(runs_dir)
    ran: list[EpisodeJob] = []
    failed: list[tuple[EpisodeJob, str]] = []

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), initial=len(skipped), unit="ep", desc="sweep", file=sys.stderr)

    def on_done(job: EpisodeJob, result: dict[str, Any] | None, error: str | None) -> None:
        if result is not None:
            write_json_atomic(job.result_path(out_dir), result)
            ran.append(job)
        else:
            failed.append((job, str(error).splitlines()[0] if error else "unknown error"))
            if bar is not None:
                bar.write(f"episode {job.scenario_name} seed {job.seed} failed: {failed[-1][1]}")
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=len(failed))

    try:
        if todo:
            if prefetch_teach:
                for job in shared_teaches(todo):
                    prepare_teach(job, cache)
            job_args = (episode_fn, cache, runs)
            if backend == "process":
                _run_process_backend(todo, workers, job_args, on_done)
            else:
                _run_ray_backend(todo, workers, job_args, on_done, ray_address)
    finally:
        if bar is not None:
            bar.close()
    results = [r for r in (load_result(j, out_dir) for j in jobs) if r is not None]
    agg = aggregate(results, expected=jobs)
    write_json_atomic(out_dir / "aggregate.json", agg)
    return SweepOutcome(ran, skipped, failed, agg, time.perf_counter() - t0)


# --------------------------------------------------------------------------- statistics
def _z_value(confidence: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + confidence / 2))


def wilson_interval(
    successes: int, n: int, confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate ``successes / n``; None when ``n == 0``.

    ``centre = (p + z^2/2n) / (1 + z^2/n)``, ``half = z/(1 + z^2/n) sqrt(p(1-p)/n + z^2/4n^2)``.
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return None
    z = _z_value(confidence)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def t_interval(
    values: Sequence[float], confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """Student-t interval of the mean: ``mean +- t_{n-1} s / sqrt(n)``; None when n < 2."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return None
    from scipy.stats import t

    half = float(t.ppf(0.5 + confidence / 2, x.size - 1)) * float(x.std(ddof=1)) / math.sqrt(x.size)
    m = float(x.mean())
    return m - half, m + half


def bootstrap_interval(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    *,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean, from a seeded generator; None when n < 2."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return None
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - confidence / 2, 0.5 + confidence / 2])
    return float(lo), float(hi)


def _rate(k: int, n: int) -> dict[str, Any]:
    ci = wilson_interval(k, n)
    return {"k": k, "n": n, "rate": (k / n) if n else None, "ci": list(ci) if ci else None}


def _mean(values: list[float], seed: int) -> dict[str, Any]:
    ci = bootstrap_interval(values, seed=seed)
    return {
        "n": len(values),
        "mean": float(np.mean(values)) if values else None,
        "ci": list(ci) if ci else None,
    }


def _get(d: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)  # type: ignore[assignment]
    return d


def _numbers(metrics: list[dict[str, Any]], *keys: str) -> list[float]:
    out = []
    for m in metrics:
        v = _get(m, *keys)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def summarize(metrics: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures with 95% intervals over a list of episode metrics dicts (metrics.json content).

    Rates (Wilson): ``success``, ``reached_goal``, ``changes_avoided`` (pooled avoided/total over
    episodes), ``collision_free`` (episodes with zero collisions). Means (seeded percentile
    bootstrap over episodes): ``collisions`` per episode, perception ``iou``, ``precision``,
    ``recall``, ``corridor_iou``, ``min_clearance_m``, ``max_lateral_deviation_m``,
    ``false_evasions``. Perception means skip episodes whose figure is undefined (None).
    Also ``perception_pooled`` (point counts TP/FP/FN summed over episodes, then the ratios)
    and ``end_reasons`` (count per reason).
    """
    n = len(metrics)
    collisions = [int(_get(m, "collisions") or 0) for m in metrics]
    avoided = sum(int(_get(m, "changes", "avoided") or 0) for m in metrics)
    total = sum(int(_get(m, "changes", "total") or 0) for m in metrics)
    reasons: dict[str, int] = {}
    for m in metrics:
        r = str(_get(m, "end_reason"))
        reasons[r] = reasons.get(r, 0) + 1
    means = {
        "collisions": [float(c) for c in collisions],
        "iou": _numbers(metrics, "perception", "iou"),
        "precision": _numbers(metrics, "perception", "precision"),
        "recall": _numbers(metrics, "perception", "recall"),
        "corridor_iou": _numbers(metrics, "perception", "corridor", "iou"),
        "min_clearance_m": _numbers(metrics, "min_clearance_m"),
        "max_lateral_deviation_m": _numbers(metrics, "max_lateral_deviation_m"),
        "false_evasions": _numbers(metrics, "false_evasions"),
    }
    out: dict[str, Any] = {
        "episodes": n,
        "success": _rate(sum(bool(_get(m, "success")) for m in metrics), n),
        "reached_goal": _rate(sum(bool(_get(m, "reached_goal")) for m in metrics), n),
        "changes_avoided": _rate(avoided, total),
        "collision_free": _rate(sum(c == 0 for c in collisions), n),
    }
    for i, (k, v) in enumerate(means.items()):
        out[k] = _mean(v, seed=i)  # fixed seeds: the aggregate is reproducible
    tp, fp, fn = (
        sum(int(_get(m, "perception", k) or 0) for m in metrics) for k in ("tp", "fp", "fn")
    )
    out["perception_pooled"] = {
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "iou": tp / (tp + fp + fn) if tp + fp + fn else None,
        "precision": tp / (tp + fp) if tp + fp else None,
        "recall": tp / (tp + fn) if tp + fn else None,
    }
    out["end_reasons"] = dict(sorted(reasons.items()))
    return out


def aggregate(
    results: Sequence[dict[str, Any]], expected: Sequence[EpisodeJob] | None = None
) -> dict[str, Any]:
    """Aggregate of result records (``run_job`` output): per scenario and overall.

    Records are sorted by (scenario, seed) first, so the aggregate depends only on the set of
    results. Wall-clock figures (realtime factor, episode wall time) go under ``"timing"``,
    kept apart because they differ between identical runs.
    """
    recs = sorted(results, key=lambda r: (str(r["scenario"]), int(r["seed"])))
    by_name: dict[str, list[dict[str, Any]]] = {}
    for r in recs:
        by_name.setdefault(str(r["scenario"]), []).append(r)
    have = {(str(r["scenario"]), int(r["seed"])) for r in recs}
    missing = [
        {"scenario": j.scenario_name, "seed": j.seed}
        for j in (expected or [])
        if (j.scenario_name, j.seed) not in have
    ]
    timing: dict[str, Any] = {}
    for name, rs in by_name.items():
        ms = [r["metrics"] for r in rs]
        timing[name] = {
            "realtime_factor_mean": _mean_or_none(_numbers(ms, "realtime_factor")),
            "episode_wall_s_mean": _mean_or_none([float(r.get("wall_s", 0.0)) for r in rs]),
        }
    return {
        "version": RESULT_VERSION,
        "confidence": CONFIDENCE,
        "intervals": "rates: Wilson score; means: percentile bootstrap over episodes (seeded)",
        "episodes": len(recs),
        "expected": len(expected) if expected is not None else len(recs),
        "missing": missing,
        "seeds": {name: [int(r["seed"]) for r in rs] for name, rs in by_name.items()},
        "scenarios": {name: summarize([r["metrics"] for r in rs]) for name, rs in by_name.items()},
        "overall": summarize([r["metrics"] for r in recs]),
        "timing": timing,
    }


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


# --------------------------------------------------------------------------- printing
def _fmt_rate(r: dict[str, Any]) -> str:
    if r["rate"] is None:
        return "-"
    lo, hi = r["ci"]
    return f"{100 * r['rate']:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}] ({r['k']}/{r['n']})"


def _fmt_mean(m: dict[str, Any], scale: float = 1.0, unit: str = "") -> str:
    if m["mean"] is None:
        return "-"
    if m["ci"] is None:
        return f"{scale * m['mean']:.2f}{unit}"
    lo, hi = m["ci"]
    return f"{scale * m['mean']:.2f}{unit} [{scale * lo:.2f}-{scale * hi:.2f}]"


def format_aggregate(agg: dict[str, Any]) -> str:
    """A plain-text table of the aggregate: one row per scenario and one overall row."""
    header = ("scenario", "n", "success", "changes avoided", "collisions/ep", "IoU")
    rows = [header]
    items = [*agg["scenarios"].items(), ("overall", agg["overall"])]
    for name, s in items:
        rows.append(
            (
                name,
                str(s["episodes"]),
                _fmt_rate(s["success"]),
                _fmt_rate(s["changes_avoided"]),
                _fmt_mean(s["collisions"]),
                _fmt_mean(s["iou"]),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    note = f"{int(100 * agg['confidence'])}% intervals in brackets ({agg['intervals']})"
    if agg["missing"]:
        note += f"; {len(agg['missing'])} of {agg['expected']} episodes missing (rerun to resume)"
    return "\n".join([*lines, note])
