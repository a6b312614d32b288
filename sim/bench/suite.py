"""Every benchmark by name, and ``lasersam bench all``: each one light, one table, JSON as it goes.

Each benchmark module has ``run_benchmark(*, repeats=None, seed=0, ...) -> dict`` of flat
figures; the perception and planner ones live with their packages (:mod:`lasersam.bench`,
:mod:`planner.bench`). :func:`run_all` runs them all with :data:`ALL_REPEATS` and
:data:`ALL_OPTIONS` (light: the whole run is budgeted to 5 minutes on 2 quiet cores, see
:data:`ALL_REPEATS`), rates the figures against :data:`sim.bench.targets.TARGETS` and, given a
``json_out`` file, rewrites that file atomically after each benchmark, so that a run stopped
part-way keeps what it measured. A benchmark that raises is recorded under ``errors`` and the
others still run.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from sim.bench.targets import target_rows
from sim.io.results import write_json_atomic

# benchmark -> module with run_benchmark (imported when run: mujoco only where it is needed)
BENCHMARKS: dict[str, str] = {
    "lidar": "sim.bench.lidar",
    "perception": "lasersam.bench",
    "planner": "planner.bench",
    "env": "sim.bench.env",
    "sweep": "sim.bench.sweep",
    "memory": "sim.bench.memory",
    "tracking": "sim.bench.tracking",
    "declutter": "sim.bench.declutter",
    "localization": "sim.bench.localization",
}
# benchmarks too long for `bench all` (run by name only)
LONG_BENCHMARKS: dict[str, str] = {
    "scale": "sim.bench.scale",  # 100 m and 1 km routes taught and repeated: a 1 km one 10+ min
}

# repeats of each benchmark in `bench all` (None: the benchmark's own default), budgeted to 5
# minutes on 2 quiet cores. Measured on 2 cores shared with other work (1-min load 3.4-6):
# lidar 10.5 s, perception 6.6, planner 13.4, env 38.0, sweep 210.2, memory 78.2, tracking 4.1,
# declutter 1.0, localization 48.0: 410 s in all; quiet, the README's sweep of 8 took 125 s +
# 67 s, so these 4 take ~100 s and the whole about 200 s. Each benchmark alone
# (`lasersam bench NAME`) runs its heavier default.
ALL_REPEATS: dict[str, int | None] = {
    "lidar": 5,  # timed scans (the MuJoCo reference is timed 3 times regardless)
    "perception": 5,  # timed detections
    "planner": 60,  # layouts: a success rate of 0.98 needs that many to mean anything
    "env": None,  # timing steps only, no full episodes
    "sweep": 4,  # episodes on 1 and on 2 workers (alone: 8)
    "memory": 15,  # episodes; the growth over 50 is projected from their trend (alone: 50)
    "tracking": 1,  # jittered copies of each detour layout per speed
    "declutter": 20,  # timed calls of each filter
    "localization": 3,  # scans per scenario, every mode on each (alone: 12)
}
# other keyword arguments of each benchmark in `bench all`
ALL_OPTIONS: dict[str, dict[str, Any]] = {
    "env": {"steps": 100},  # timed steps per policy (alone: 200)
}

Runner = Callable[..., dict[str, Any]]


def runner(name: str) -> Runner:
    """The ``run_benchmark`` of benchmark ``name`` (:data:`BENCHMARKS`, :data:`LONG_BENCHMARKS`)."""
    return importlib.import_module({**BENCHMARKS, **LONG_BENCHMARKS}[name]).run_benchmark


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def run_all(
    *,
    repeats: int | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    done: Callable[[str, float], None] | None = None,
    json_out: str | Path | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Run every benchmark; their results, the target table and each one's wall time.

    Args:
        repeats: repeats of every benchmark (default: :data:`ALL_REPEATS`).
        seed: seed of every benchmark.
        progress: called with each benchmark's name before it runs.
        done: called with each benchmark's name and wall time [s] after it ran.
        json_out: a file rewritten atomically after each benchmark with the result so far
            (``complete`` false until the last one ran).
        options: more keyword arguments per benchmark (over :data:`ALL_OPTIONS`).

    Returns:
        ``{"complete", "stopped_in", "results": {name: figures}, "targets": rows of
        sim.bench.targets.target_rows (a failed benchmark's: measured None), "wall_s":
        {name: seconds}, "total_wall_s", "repeats": {name: repeats passed}, "errors":
        {name: one line}, "load_avg_1min": {"start", "end"}, "cpu_count"}``; a benchmark
        that raised has an ``errors`` line and no ``results`` entry. ``KeyboardInterrupt`` (and
        any other
        ``BaseException``) stops the run: ``json_out`` then holds the finished benchmarks and
        names the one it stopped in (``stopped_in``; None otherwise).
    """
    results: dict[str, dict[str, Any]] = {}
    wall: dict[str, float] = {}
    errors: dict[str, str] = {}
    used: dict[str, int | None] = {}
    load_start = _load()
    t_all = time.perf_counter()

    def snapshot(complete: bool, stopped_in: str | None = None) -> dict[str, Any]:
        rated = {**{name: {} for name in errors}, **results}  # a failed one's figures: missing
        return {"complete": complete, "stopped_in": stopped_in, "results": results,
                "targets": target_rows(rated),
                "wall_s": wall, "total_wall_s": round(time.perf_counter() - t_all, 1),
                "repeats": used, "errors": errors,
                "load_avg_1min": {"start": load_start, "end": _load()},
                "cpu_count": os.cpu_count()}

    for name in BENCHMARKS:
        if progress is not None:
            progress(name)
        used[name] = repeats or ALL_REPEATS[name]
        kwargs = {**ALL_OPTIONS.get(name, {}), **(options or {}).get(name, {})}
        t0 = time.perf_counter()
        try:
            results[name] = runner(name)(repeats=used[name], seed=seed, **kwargs)
        except Exception as exc:  # one broken benchmark does not lose the others
            text = " ".join(str(exc).split()) or "(no message)"
            errors[name] = f"{type(exc).__name__}: {text}"
        except BaseException:  # Ctrl-C, SIGTERM: say where it stopped, keep what was measured
            if json_out is not None:
                write_json_atomic(json_out, snapshot(False, stopped_in=name))
            raise
        wall[name] = round(time.perf_counter() - t0, 1)
        if done is not None:
            done(name, wall[name])
        if json_out is not None:
            write_json_atomic(json_out, snapshot(False))
    out = snapshot(True)
    if json_out is not None:
        write_json_atomic(json_out, out)
    return out


def format_wall_table(out: dict[str, Any]) -> str:
    """Each benchmark's repeats and wall time, and the total, as a plain-text table."""
    rows = [("benchmark", "repeats", "wall")]
    for name, s in out["wall_s"].items():
        reps = out.get("repeats", {}).get(name)
        state = " (failed)" if name in out.get("errors", {}) else ""
        rows.append((name, "default" if reps is None else str(reps), f"{s:.1f} s{state}"))
    load = out.get("load_avg_1min", {})
    rows.append(("all", "", f"{out['total_wall_s']:.1f} s"))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if load:
        lines.append(f"load average (1 min): {load['start']} at the start, {load['end']} at the "
                     f"end, on {out.get('cpu_count')} cores")
    return "\n".join(lines)


def broken(results: dict[str, dict[str, Any]], errors: Mapping[str, str] | None = None
           ) -> list[str]:
    """Why the results are wrong, not just slow (one line each, for stderr).

    A benchmark raised (``errors``: benchmark -> line), sweep episodes failed, or the sweep's
    runs disagree.
    """
    out = [f"bench {name} failed: {line}" for name, line in (errors or {}).items()]
    sweep = results.get("sweep")
    if sweep is None:
        return out
    if sweep.get("failed"):
        out.append(f"sweep: {sweep['failed']} episode(s) failed")
    if not sweep.get("identical_results", True) or not sweep.get("ray_identical_results", True):
        out.append("sweep: results differ between runs (see the lines above)")
    return out
