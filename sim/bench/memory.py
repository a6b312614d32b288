"""Memory benchmark: one process runs many episodes in a row; its resident memory must not grow.

A sweep worker runs episode after episode in one process, so anything an episode leaves behind
(MuJoCo models, ray-casting scenes, caches, matplotlib figures) adds up. :func:`run_benchmark`
runs ``episodes`` repeats of a tiny scenario (teach cached once, loaded from the cache by each
episode as a sweep worker does; seeds 0, 1, ...; each episode writing its result files into the
same temporary folder, figures included) and reads the process's resident set size
(``VmRSS`` in ``/proc/self/status``) after each. The growth is measured from the end of the
first episode (which pays the one-time imports and allocations) to the end of the last.
Target: under 50 MB over 50 episodes; a run of fewer episodes (``lasersam bench all``) reports
``growth_50_mb`` projected from its trend (:func:`growth_over`).

Each episode's sim time is capped at :data:`EPISODE_TIMEOUT_S` (``repeat.timeout_s``): on the
tiny lot the change cone blocks the route's end, and some seeds would otherwise stall until
the 300 s timeout (3000 periods, a minute or more of wall time instead of a few seconds).
"""

from __future__ import annotations

import gc
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import Scenario, load_scenario, parse_scenario

TARGET_GROWTH_MB = 50.0
TARGET_EPISODES = 50  # the target is stated for this many episodes
EPISODE_TIMEOUT_S = 20.0  # sim time [s] per episode at most (the blocked seeds end at 12.9 s)

# A 6 m straight route on a small flat lot, a cone change, a 16 x 64 LiDAR (about 1 s/episode).
TINY_SCENARIO = {
    "name": "memory_tiny",
    "seed": 3,
    "world": {"extent_m": [30.0, 20.0], "objects": [{"type": "cone", "along": [3.0, 3.0]}]},
    "route": {"waypoints": [[-4.0, 0.0], [2.0, 0.0]]},
    "lidar": {"beams": 16, "columns": 64},
    "teach": {"keyframe_spacing_m": 1.0, "submap_neighbours": 1, "submap_voxel_m": 0.2},
    "changes": [{"type": "cone", "along": [4.0, 0.3]}],
}


def rss_mb() -> float:
    """Resident set size of this process [MiB] (``VmRSS`` of ``/proc/self/status``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise OSError("no VmRSS in /proc/self/status (not Linux?)")


def growth_over(rss: list[float], episodes: int = TARGET_EPISODES) -> float:
    """Resident memory growth over ``episodes`` episodes [MiB], projected when fewer ran.

    ``rss``: the RSS after each episode. With ``episodes`` or more: ``rss[episodes-1] - rss[0]``.
    With fewer: the growth measured so far plus the least-squares slope of the second half
    times the episodes still missing (an allocator's one-off warm-up is in the first half).
    """
    if len(rss) >= episodes:
        return round(rss[episodes - 1] - rss[0], 1)
    half = np.arange(len(rss) // 2, len(rss))
    slope = float(np.polyfit(half, np.asarray(rss)[half], 1)[0]) if len(half) >= 2 else 0.0
    return round(rss[-1] - rss[0] + slope * (episodes - len(rss)), 1)


def run_benchmark(
    *,
    repeats: int | None = None,
    seed: int = 0,
    scenario: Scenario | str | Path | None = None,
    write_files: bool = True,
    cache_dir: str | Path | None = None,
    timeout_s: float | None = EPISODE_TIMEOUT_S,
) -> dict[str, Any]:
    """Run ``episodes`` episodes in this process and report its memory after each.

    Args:
        repeats: episodes to run (>= 2; default 50).
        seed: seed of the first episode (episode i runs with seed ``seed + i``).
        scenario: the scenario, a scenario file, or None for :data:`TINY_SCENARIO`.
        write_files: each episode writes its ``--out`` files (frames, metrics, trajectory and
            panel figures) into one temporary folder, as ``lasersam run`` does.
        cache_dir: teach cache folder (default: a temporary one, taught once).
        timeout_s: each episode's sim time at most [s] (``repeat.timeout_s``, lowered to it;
            None: the scenario's own).

    Returns:
        ``episodes``, ``rss_mb`` (after each episode), ``rss_first_mb``, ``rss_last_mb``,
        ``growth_mb`` (last - first), ``growth_50_mb`` (:func:`growth_over`: over 50
        episodes, projected when fewer ran), ``median_growth_mb`` (median of the last fifth of
        the episodes - median of the first fifth), ``slope_kb_per_episode`` (least-squares
        over the second half), ``target_growth_mb``, ``ok`` (``growth_50_mb`` below the
        target), ``episode_timeout_s``, ``wall_s``.
    """
    from sim.loop.runner import run_episode
    from sim.teach.cache import load_or_teach

    episodes = 50 if repeats is None else int(repeats)
    if episodes < 2:
        raise ValueError(f"episodes must be >= 2, got {episodes}")
    if scenario is None:
        sc = parse_scenario(TINY_SCENARIO, "<memory benchmark>")
    elif isinstance(scenario, Scenario):
        sc = scenario
    else:
        sc = load_scenario(scenario)
    if timeout_s is not None and sc.repeat.timeout_s > timeout_s:
        sc = sc.model_copy(update={"repeat": sc.repeat.model_copy(update={"timeout_s": timeout_s})})
    with tempfile.TemporaryDirectory(prefix="lasersam-memory-") as tmp:
        cache = Path(cache_dir) if cache_dir is not None else Path(tmp) / "cache"
        load_or_teach(sc, cache_dir=cache)  # taught once; each episode loads it from the cache
        out = Path(tmp) / "out" if write_files else None
        rss: list[float] = []
        t0 = time.perf_counter()
        for i in range(episodes):
            run_episode(sc, seed=seed + i, out_dir=out, progress=False, frame_panels=write_files,
                        cache_dir=cache)
            gc.collect()
            rss.append(round(rss_mb(), 1))
        wall = time.perf_counter() - t0
    half = np.arange(episodes // 2, episodes)
    slope = float(np.polyfit(half, np.asarray(rss)[half], 1)[0]) if len(half) >= 2 else 0.0
    growth = round(rss[-1] - rss[0], 1)
    growth_50 = growth_over(rss)
    k = max(1, episodes // 5)  # medians of the first and last fifth: robust to one-off buffers
    median_growth = round(float(np.median(rss[-k:]) - np.median(rss[:k])), 1)
    return {
        "episodes": episodes,
        "scenario": sc.name,
        "write_files": write_files,
        "rss_first_mb": rss[0],
        "rss_last_mb": rss[-1],
        "growth_mb": growth,
        "growth_50_mb": growth_50,
        "median_growth_mb": median_growth,
        "slope_kb_per_episode": round(slope * 1024.0, 1),
        "target_growth_mb": TARGET_GROWTH_MB,
        "ok": growth_50 < TARGET_GROWTH_MB,
        "episode_timeout_s": sc.repeat.timeout_s,
        "wall_s": round(wall, 1),
        "rss_mb": rss,
    }
