"""Scale benchmark: teach and repeat seeded routes of growing length; memory, time, record size.

``lasersam bench scale`` (not part of ``bench all``: a 1 km route takes minutes) makes a forest
and a lot route of each length (:mod:`sim.bench.scale_routes`: a change every 25 m; 100 m and
1 km unless told), teaches it and repeats it once, each in a fresh spawned process, so that one
length's memory does not colour the next's. Per route it reports the repeat's wall time per
metre driven, its real-time factor (sim time / wall time), its process's peak resident memory
(the RSS high-water, ``getrusage(RUSAGE_SELF).ru_maxrss`` of the repeat's process: imports,
world, teach record window and the episode) and the teach record's size on disk per km of
route. The figures rated (:data:`sim.bench.targets.TARGETS`): ``peak_rss_ratio``, the longest
route's peak over the shortest's (the worse kind); ``wall_per_m_ratio``, the slowest length's
wall time per metre over the fastest's (the worse kind); ``record_mb_per_km_max``, the largest
record per km. Ratios need two lengths (None with one).
"""

from __future__ import annotations

import math
import os
import resource
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from sim.bench.scale_routes import KINDS, MAX_LENGTH_M, MIN_LENGTH_M, scale_scenario

DEFAULT_LENGTHS_M = (100.0, 1000.0)
TARGET_PEAK_RATIO = 1.3
TARGET_WALL_RATIO = 1.2
TARGET_RECORD_MB_PER_KM = 100.0
MB = 1e6  # record sizes in MB (10^6 bytes); memory in MiB as the other benchmarks

Job = Callable[..., dict[str, Any]]
Runner = Callable[..., dict[str, Any]]


def _dir_bytes(d: Path) -> int:
    return sum(f.stat().st_size for f in d.iterdir() if f.is_file())


def teach_job(scenario: dict[str, Any], cache: str) -> dict[str, Any]:
    """Child process: teach ``scenario`` into the cache ``cache``; record size and teach time."""
    from sim.config import parse_scenario
    from sim.teach.cache import cached_teach_dir, load_or_teach

    sc = parse_scenario(scenario, f"<bench scale {scenario['name']}>")
    t0 = time.perf_counter()
    record, _ = load_or_teach(sc, cache_dir=cache)
    wall = time.perf_counter() - t0
    route_m = float(sum(math.dist(a, b) for a, b in zip(record.route_xy[:-1],
                                                         record.route_xy[1:], strict=True)))
    return {"teach_wall_s": round(wall, 2), "route_m": round(route_m, 1),
            "vertices": record.num_vertices,
            "record_bytes": _dir_bytes(cached_teach_dir(sc, cache)),
            "teach_reached_goal": bool(record.manifest.get("reached_goal"))}


def repeat_job(scenario: dict[str, Any], cache: str) -> dict[str, Any]:
    """Child process: repeat ``scenario`` once (taught record from ``cache``); its figures."""
    from sim.config import parse_scenario
    from sim.loop.runner import run_episode

    sc = parse_scenario(scenario, f"<bench scale {scenario['name']}>")
    m = run_episode(sc, out_dir=None, progress=False, cache_dir=cache, jitter=False)
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # Linux: KiB
    ch = m.get("changes") or {}
    return {"wall_s": round(float(m["wall_time_s"]), 2), "sim_time_s": round(m["sim_time_s"], 2),
            "realtime_factor": round(float(m["realtime_factor"]), 3),
            "distance_m": round(float(m["distance_m"]), 1), "reached_goal": m["reached_goal"],
            "end_reason": m["end_reason"], "changes": ch.get("total"),
            "changes_avoided": ch.get("avoided"), "collisions": m.get("collisions"),
            "peak_rss_mb": round(peak_kib / 1024.0, 1)}


def in_fresh_process(job: Job, *args: Any) -> dict[str, Any]:
    """Run ``job(*args)`` in a new spawned process (its own memory high-water) and return."""
    from sim.experiments.workers import init_worker

    with ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=init_worker,
                             initargs=(os.getpid(),)) as pool:
        return pool.submit(job, *args).result()


def check_lengths(lengths_m: Sequence[float]) -> list[float]:
    """The route lengths, checked: sorted, unique, each in the generator's range [m]."""
    out = sorted({float(x) for x in lengths_m})
    if not out:
        raise ValueError("no route length given")
    for x in out:
        if not (math.isfinite(x) and MIN_LENGTH_M <= x <= MAX_LENGTH_M):
            raise ValueError(f"route length {x:g} m is outside [{MIN_LENGTH_M:g}, "
                             f"{MAX_LENGTH_M:g}] m")
    return out


def run_row(kind: str, length_m: float, seed: int, runner: Runner = in_fresh_process,
            record_quantum_m: float | None = None) -> dict[str, Any]:
    """Teach and repeat one route (each in a fresh process through ``runner``); its row.

    ``record_quantum_m``: the route's ``[teach] record_quantum_m`` (None: the default).
    """
    scenario = scale_scenario(kind, length_m, seed)
    if record_quantum_m is not None:
        scenario["teach"]["record_quantum_m"] = float(record_quantum_m)
    with tempfile.TemporaryDirectory(prefix="lasersam-scale-") as cache:
        taught = runner(teach_job, scenario, cache)
        rep = runner(repeat_job, scenario, cache)
    return summarise_row(kind, length_m, len(scenario["changes"]), taught, rep)


def summarise_row(kind: str, length_m: float, changes: int, taught: dict[str, Any],
                  rep: dict[str, Any]) -> dict[str, Any]:
    """One route's row from its teach and repeat figures (wall per metre, record per km)."""
    dist = float(rep["distance_m"])
    route_km = float(taught["route_m"]) / 1000.0
    return {"kind": kind, "length_m": length_m, "changes_placed": changes, **taught, **rep,
            "wall_ms_per_m": round(1000.0 * rep["wall_s"] / dist, 1) if dist > 0 else None,
            "record_mb": round(taught["record_bytes"] / MB, 2),
            "record_mb_per_km": round(taught["record_bytes"] / MB / route_km, 1)}


def _ratio(hi: float | None, lo: float | None) -> float | None:
    if hi is None or lo is None or lo <= 0:
        return None
    return round(hi / lo, 3)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The rated figures over the rows (see the module docstring), worst kind of each."""
    kinds = sorted({r["kind"] for r in rows})
    peak, wall = [], []
    for kind in kinds:
        mine = sorted((r for r in rows if r["kind"] == kind), key=lambda r: r["length_m"])
        if len(mine) < 2:
            continue
        peak.append(_ratio(mine[-1]["peak_rss_mb"], mine[0]["peak_rss_mb"]))
        per_m = [r["wall_ms_per_m"] for r in mine if r["wall_ms_per_m"] is not None]
        wall.append(_ratio(max(per_m), min(per_m)) if len(per_m) >= 2 else None)

    def worst(values: list[float | None]) -> float | None:
        known = [v for v in values if v is not None]
        return max(known) if known else None

    return {
        "peak_rss_ratio": worst(peak),
        "wall_per_m_ratio": worst(wall),
        "record_mb_per_km_max": worst([r["record_mb_per_km"] for r in rows]),
        "peak_rss_mb_max": worst([r["peak_rss_mb"] for r in rows]),
        "realtime_factor_min": min((r["realtime_factor"] for r in rows), default=None),
        "target_peak_rss_ratio": TARGET_PEAK_RATIO,
        "target_wall_per_m_ratio": TARGET_WALL_RATIO,
        "target_record_mb_per_km": TARGET_RECORD_MB_PER_KM,
    }


def run_benchmark(
    *,
    repeats: int | None = None,
    seed: int = 0,
    lengths_m: Sequence[float] | None = None,
    kinds: Sequence[str] = KINDS,
    progress: Callable[[str], None] | None = None,
    runner: Runner = in_fresh_process,
    record_quantum_m: float | None = None,
) -> dict[str, Any]:
    """Teach and repeat a route of each kind and length; the rows and the rated figures.

    Args:
        repeats: unused (one episode per route; accepted as every benchmark's).
        seed: seed of the routes and of every teach and repeat.
        lengths_m: route lengths [m] (default :data:`DEFAULT_LENGTHS_M`).
        kinds: route kinds (``forest``, ``lot``).
        progress: called with a line before and after each teach and repeat.
        runner: ``runner(job, *args) -> dict`` runs a job (default: a fresh process each).
        record_quantum_m: every route's ``[teach] record_quantum_m`` (None: the default, 0:
            exact records; 0.02 m: the compact ones).

    Returns:
        :func:`summarise`'s figures, ``lengths_m``, ``kinds``, ``seed``, ``wall_s`` and
        ``runs`` (one row per route: kind, length_m, route_m, vertices, teach_wall_s,
        record_bytes / record_mb / record_mb_per_km, wall_s, sim_time_s, realtime_factor,
        distance_m, wall_ms_per_m, peak_rss_mb, reached_goal, end_reason, changes, ...).
    """
    lengths = check_lengths(DEFAULT_LENGTHS_M if lengths_m is None else lengths_m)
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise ValueError(f"route kinds must be among {', '.join(KINDS)}, got "
                         f"{', '.join(bad) or 'none'}")
    from sim.config import parse_scenario

    for length in lengths:  # every route checked before any work (a budget: one clear line)
        for kind in kinds:
            parse_scenario(scale_scenario(kind, length, seed), f"<bench scale {kind} {length:g} m>")
    say = progress or (lambda line: None)
    rows = []
    t0 = time.perf_counter()
    for length in lengths:
        for kind in kinds:
            say(f"scale {kind} {length:g} m: teach and repeat (fresh processes) ...")
            row = run_row(kind, length, seed, runner, record_quantum_m)
            say(f"scale {kind} {length:g} m: {row['wall_ms_per_m']} ms/m, real-time factor "
                f"{row['realtime_factor']}, peak {row['peak_rss_mb']} MiB, record "
                f"{row['record_mb_per_km']} MB/km ({row['end_reason']})")
            rows.append(row)
    return {**summarise(rows), "lengths_m": lengths, "kinds": list(kinds), "seed": seed,
            "record_quantum_m": record_quantum_m,
            "wall_s": round(time.perf_counter() - t0, 1), "runs": rows}


ROW_COLUMNS = (("kind", "kind"), ("length_m", "length m"), ("route_m", "route m"),
               ("distance_m", "driven m"), ("wall_ms_per_m", "wall ms/m"),
               ("realtime_factor", "RTF"), ("peak_rss_mb", "peak MiB"),
               ("record_mb_per_km", "record MB/km"), ("teach_wall_s", "teach s"),
               ("end_reason", "end"), ("changes_avoided", "avoided"), ("changes", "changes"))


def format_runs_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a plain-text table, one line per route."""
    table = [tuple(h for _, h in ROW_COLUMNS)]
    table += [tuple("-" if r.get(k) is None else f"{r[k]}" for k, _ in ROW_COLUMNS) for r in rows]
    widths = [max(len(t[i]) for t in table) for i in range(len(ROW_COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(t, widths, strict=True)).rstrip()
             for t in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
