"""Teach records cached on disk by ``Scenario.teach_hash()``.

Layout: ``<cache>/teach-<hash>/`` holds one saved :class:`~sim.teach.record.TeachRecord`.
The cache folder is ``$LASERSAM_CACHE`` if set, else ``.lasersam_cache/`` in the working
directory. Two processes may ask for the same teach at once: an exclusive ``flock`` on
``teach-<hash>.lock`` makes the second wait for the first instead of teaching twice, and the
record is written into a private temporary folder that is renamed into place (atomic), so a
reader never sees a half-written record. A record that fails to load is taught again. The
record returned is always the one on disk (read by window, :mod:`sim.teach.record`).
:func:`teach_all` fills the cache for many scenarios at once on spawned worker processes
(:mod:`sim.experiments.workers`: they exit when the caller dies).

The teach always runs in clear weather (weather is repeat-only and not part of the hash).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from sim.config import Scenario, WeatherConfig
from sim.experiments.workers import worker_pool
from sim.progress import progress_bar

if TYPE_CHECKING:
    from sim.teach.record import TeachRecord

CACHE_ENV = "LASERSAM_CACHE"
DEFAULT_CACHE_DIR = ".lasersam_cache"


def cache_root(cache_dir: str | Path | None = None) -> Path:
    """The cache folder: ``cache_dir``, else ``$LASERSAM_CACHE``, else ``./.lasersam_cache``."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.cwd() / DEFAULT_CACHE_DIR


def teach_scenario(scenario: Scenario) -> Scenario:
    """The scenario the teach pass runs: same world, route and sensors, clear weather."""
    return scenario.model_copy(update={"weather": WeatherConfig()})


def cached_teach_dir(scenario: Scenario, cache_dir: str | Path | None = None) -> Path:
    """Where the teach record of ``scenario`` lives (may not exist yet)."""
    return cache_root(cache_dir) / f"teach-{scenario.teach_hash()}"


def load_or_teach(
    scenario: Scenario,
    *,
    cache_dir: str | Path | None = None,
    progress: bool = False,
    teach_fn: Callable[..., TeachRecord] | None = None,
) -> tuple[TeachRecord, bool]:
    """Return the teach record of ``scenario`` and whether it came from the cache.

    Args:
        scenario: the scenario (its ``teach_hash()`` is the key).
        cache_dir: cache folder (default: see :func:`cache_root`).
        progress: show the teach progress bar when teaching.
        teach_fn: ``teach_fn(scenario, progress=...) -> TeachRecord`` (default
            :func:`sim.teach.drive.run_teach`).
    """
    from sim.teach.record import TeachRecord

    final = cached_teach_dir(scenario, cache_dir)
    final.parent.mkdir(parents=True, exist_ok=True)
    record = _try_load(final, TeachRecord)
    if record is not None:
        return record, True
    lock_path = final.parent / f"{final.name}.lock"
    with open(lock_path, "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        record = _try_load(final, TeachRecord)  # another process may have taught meanwhile
        if record is not None:
            return record, True
        if teach_fn is None:
            from sim.teach.drive import run_teach as teach_fn
        record = teach_fn(teach_scenario(scenario), progress=progress)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
        try:
            record.save(tmp)
            if final.exists():  # a stale, unreadable record
                shutil.rmtree(final, ignore_errors=True)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        # the saved record, read by window from disk: the taught one holds every keyframe's
        # blob in memory (the same arrays either way, bit for bit)
        record = TeachRecord.load(final)
    return record, False


def _try_load(path: Path, cls: type) -> TeachRecord | None:
    if not path.is_dir():
        return None
    try:
        return cls.load(path)
    except Exception:  # noqa: BLE001 - any unreadable record is re-taught
        return None


def _teach_in_worker(scenario_json: str, cache_dir: str | None) -> None:
    """Worker body of :func:`teach_all` (the scenario travels as JSON: nothing heavy pickled)."""
    load_or_teach(Scenario.model_validate_json(scenario_json), cache_dir=cache_dir)


def teach_all(
    scenarios: Sequence[Scenario],
    workers: int = 1,
    cache_dir: str | Path | None = None,
    progress: bool = False,
) -> int:
    """Teach the scenarios whose teach is not in the cache yet; returns how many were taught.

    Scenarios with the same ``teach_hash()`` are taught once. With ``workers`` > 1 (and more than
    one teach to do) the teaches run on that many spawned processes
    (:func:`sim.experiments.workers.worker_pool`), else one after the other in this process.
    The cache's lock and atomic rename make concurrent teaches safe (of the same scenario too:
    the second waits for the first). ``progress`` shows a bar over the teaches (stderr).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    todo = {s.teach_hash(): s for s in scenarios if not cached_teach_dir(s, cache_dir).is_dir()}
    if not todo:
        return 0
    cache = None if cache_dir is None else str(cache_dir)
    with progress_bar(total=len(todo), unit="teach", desc="teach", disable=not progress) as bar:
        if workers == 1 or len(todo) == 1:
            for sc in todo.values():
                load_or_teach(sc, cache_dir=cache)
                bar.update(1)
        else:
            with worker_pool(min(workers, len(todo))) as pool:
                futures = [pool.submit(_teach_in_worker, s.model_dump_json(), cache)
                           for s in todo.values()]
                for fut in futures:
                    fut.result()
                    bar.update(1)
    return len(todo)
