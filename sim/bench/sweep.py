"""``lasersam bench sweep``: the same episodes with 1 worker and with 2, same results.

Runs ``repeats`` episodes (default 8 seeds, from ``seed``, of ``cones_lot``: a 30 m avoidance
run) once on one worker and once on two (process backend, fresh output folders), after
computing every episode's teach (one per seed: the seed also seeds the world) so that neither
timed run pays for it. Reports both wall times and their ratio, measured in this one run, and
whether every episode's result is identical in both runs (wall-clock fields aside,
:func:`sim.loop.metrics.strip_wall_time`). ``ray=True`` also runs the Ray backend on two
workers and checks that it gives the same results. The speed-up needs two idle cores: the
load average at the start and end is reported with it.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sim.config import load_scenario
from sim.experiments.sweep import (
    DEFAULT_EPISODE_FN,
    Backend,
    EpisodeJob,
    episode_scenario,
    make_jobs,
    run_sweep,
)
from sim.loop.metrics import strip_wall_time
from sim.scenarios import find_scenario
from sim.teach.cache import teach_all

DEFAULT_SCENARIO = "cones_lot"
DEFAULT_EPISODES = 8


def _results(out: Path, jobs: list[EpisodeJob]) -> dict[tuple[str, int], Any]:
    return {
        (j.scenario_name, j.seed): strip_wall_time(json.loads(j.result_path(out).read_text()))
        for j in jobs
        if j.result_path(out).exists()
    }


def diff_paths(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Leaf paths where two JSON structures differ (for the report of a mismatch)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += diff_paths(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [f"{prefix}: {a!r} != {b!r}"]


def _timed_sweep(
    scenario: Path, seeds: list[int], out: Path, workers: int, backend: Backend, **common: Any
) -> dict[str, Any]:
    """One sweep into ``out``; its wall time, failures, results and concurrency."""
    jobs = make_jobs([scenario], seeds)
    t0 = time.perf_counter()
    outcome = run_sweep([scenario], seeds, out, workers=workers, backend=backend, **common)
    wall = time.perf_counter() - t0
    episode_s = sum(
        float(json.loads(j.result_path(out).read_text())["wall_s"])
        for j in jobs
        if j.result_path(out).exists()
    )
    return {
        "wall_s": wall,
        "failed": len(outcome.failed),
        "results": _results(out, jobs),
        # episodes running at once on average: ~workers when the pool is kept busy
        "concurrency": episode_s / wall,
        "episode_s_mean": episode_s / max(len(jobs), 1),
    }


def run_benchmark(
    *,
    repeats: int | None = None,
    seed: int = 0,
    scenario: str | None = None,
    ray: bool = False,
    cache_dir: str | None = None,
    episode_fn: str = DEFAULT_EPISODE_FN,
) -> dict[str, Any]:
    """Time the sweep of ``repeats`` episodes (seeds ``seed`` ..) on 1 and 2 workers.

    Args:
        repeats: episodes (default :data:`DEFAULT_EPISODES`).
        seed: first seed.
        scenario: scenario file or name (default :data:`DEFAULT_SCENARIO`).
        ray: also run the Ray backend on 2 workers.
        cache_dir: teach cache (default: the runner's).
        episode_fn: episode function spec (tests use a cheap one; its teaches are skipped).

    Returns:
        Flat figures: ``workers_1_s``, ``workers_2_s``, ``speedup``, ``identical_results``,
        ``failed`` (episodes that raised, both runs), load averages, and the Ray figures.
        Differences between runs are printed to stderr.
    """
    path = find_scenario(scenario or DEFAULT_SCENARIO)
    seeds = list(range(seed, seed + (repeats or DEFAULT_EPISODES)))
    jobs = make_jobs([path], seeds)
    if episode_fn == DEFAULT_EPISODE_FN:
        teach_all([episode_scenario(j) for j in jobs], 2, cache_dir)  # not part of the timing
    common = dict(episode_fn=episode_fn, cache_dir=cache_dir, progress=False, prefetch_teach=False)
    configs: list[tuple[str, int, Backend]] = [
        ("workers_1", 1, "process"),
        ("workers_2", 2, "process"),
    ]
    if ray:
        configs.append(("ray_2", 2, "ray"))
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        runs = {
            name: _timed_sweep(path, seeds, Path(tmp) / name, workers, backend, **common)
            for name, workers, backend in configs
        }
    ref = runs["workers_1"]["results"]
    same = {name: r["results"] == ref and len(ref) == len(jobs) for name, r in runs.items()}
    for name, r in runs.items():
        for key in sorted(set(ref) | set(r["results"])):
            for line in diff_paths(ref.get(key), r["results"].get(key))[:5]:
                print(f"differs ({name} vs workers_1, {key[0]} seed {key[1]}): {line}",
                      file=sys.stderr)
    figures: dict[str, Any] = {
        "scenario": load_scenario(path).name,
        "episodes": len(jobs),
        "workers_1_s": round(runs["workers_1"]["wall_s"], 2),
        "workers_2_s": round(runs["workers_2"]["wall_s"], 2),
        "speedup": round(runs["workers_1"]["wall_s"] / runs["workers_2"]["wall_s"], 3),
        "identical_results": bool(same["workers_2"]),
        "episode_s_mean_workers_1": round(runs["workers_1"]["episode_s_mean"], 2),
        "episode_s_mean_workers_2": round(runs["workers_2"]["episode_s_mean"], 2),
        "concurrency_workers_2": round(runs["workers_2"]["concurrency"], 2),
        "cpu_count": os.cpu_count(),
        "load_avg_1min_start": round(load_start, 2),
        "load_avg_1min_end": round(os.getloadavg()[0], 2),
        "failed": sum(r["failed"] for r in runs.values()),
    }
    if ray:
        figures["ray_2_s"] = round(runs["ray_2"]["wall_s"], 2)
        figures["ray_identical_results"] = bool(same["ray_2"])
    return figures
