"""Sweep speedup: the same episodes with ``--workers 1`` and ``--workers 2``, same results.

Usage::

    python benchmarks/bench_sweep.py [SCENARIO] [--seeds 0:8] [--ray] [--json]

Runs the episodes (default: 8 seeds of ``cones_lot``, a 30 m avoidance run) once on one worker and
once on two (process backend, fresh output folders), after computing every episode's teach
(one per seed: the seed also seeds the world) so that neither timed run pays for it. Prints
both wall times and their ratio, measured in this one run, and checks that every episode's
result is identical in both runs (wall-clock fields aside).
``--ray`` also runs the Ray backend on two workers and checks it gives the same results.
Exit status 1 if any result differs or an episode failed.
"""

from __future__ import annotations

import argparse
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
    episode_scenario,
    make_jobs,
    parse_seeds,
    run_sweep,
)
from sim.loop.metrics import strip_wall_time
from sim.teach.cache import teach_all
from sim.scenarios import find_scenario

DEFAULT_SCENARIO = "cones_lot"


def _results(out: Path, jobs: list[Any]) -> dict[tuple[str, int], Any]:
    return {
        (j.scenario_name, j.seed): strip_wall_time(json.loads(j.result_path(out).read_text()))
        for j in jobs
        if j.result_path(out).exists()
    }


def _diff_paths(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Leaf paths where two JSON structures differ (for the report of a mismatch)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += _diff_paths(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    return [] if a == b else [f"{prefix}: {a!r} != {b!r}"]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the figures (or one JSON object with ``--json``)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default=None, help=f"default: {DEFAULT_SCENARIO}")
    p.add_argument("--seeds", default="0:8", help="episodes: seeds A..B-1 (default 0:8)")
    p.add_argument("--ray", action="store_true", help="also check the Ray backend")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--cache-dir", default=None, help="teach cache (default: the runner's)")
    p.add_argument("--episode-fn", default=DEFAULT_EPISODE_FN, help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    scenario = find_scenario(args.scenario or DEFAULT_SCENARIO)
    seeds = parse_seeds(args.seeds)
    jobs = make_jobs([scenario], seeds)
    if args.episode_fn == DEFAULT_EPISODE_FN:
        # each seed has its own world and teach: not part of either timing
        teach_all([episode_scenario(j) for j in jobs], 2, args.cache_dir)
    common = dict(
        episode_fn=args.episode_fn, cache_dir=args.cache_dir, progress=False, prefetch_teach=False
    )
    runs: dict[str, dict[str, Any]] = {}
    load_start = os.getloadavg()[0]  # the speedup needs 2 idle cores: say how busy they were
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        configs = [("workers_1", 1, "process"), ("workers_2", 2, "process")]
        if args.ray:
            configs.append(("ray_2", 2, "ray"))
        for name, workers, backend in configs:
            out = Path(tmp) / name
            t0 = time.perf_counter()
            outcome = run_sweep([scenario], seeds, out, workers=workers, backend=backend, **common)  # type: ignore[arg-type]
            wall = time.perf_counter() - t0
            episode_s = sum(
                float(json.loads(j.result_path(out).read_text())["wall_s"])
                for j in jobs
                if j.result_path(out).exists()
            )
            runs[name] = {
                "wall_s": wall,
                "failed": len(outcome.failed),
                "results": _results(out, jobs),
                # episodes running at once on average: ~workers when the pool is kept busy
                "concurrency": episode_s / wall,
                "episode_s_mean": episode_s / max(len(jobs), 1),
            }
        ref = runs["workers_1"]["results"]
        same = {name: r["results"] == ref and len(ref) == len(jobs) for name, r in runs.items()}
        for name, r in runs.items():
            for key in sorted(set(ref) | set(r["results"])):
                for line in _diff_paths(ref.get(key), r["results"].get(key))[:5]:
                    print(
                        f"differs ({name} vs workers_1, {key[0]} seed {key[1]}): {line}",
                        file=sys.stderr,
                    )
    figures: dict[str, Any] = {
        "scenario": load_scenario(scenario).name,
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
    if args.ray:
        figures["ray_2_s"] = round(runs["ray_2"]["wall_s"], 2)
        figures["ray_identical_results"] = bool(same["ray_2"])
    if args.json:
        print(json.dumps(figures))
    else:
        width = max(len(k) for k in figures)
        for k, v in figures.items():
            print(f"{k:<{width}}  {v}")
    ok = all(same.values()) and figures["failed"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
