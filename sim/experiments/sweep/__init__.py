"""Seeded episode sweeps in parallel, resumable, with an aggregate and confidence intervals.

A sweep is a list of jobs ``(scenario file, seed)``; each runs one closed-loop episode
(:func:`sim.loop.session.run_episode` by default) in a worker, and the driver writes each result
to ``<out>/episodes/<scenario name>/seed_<n>.json`` as it arrives. The parts:

- :mod:`~sim.experiments.sweep.jobs`: seed selections, jobs, result files (resume), the worker body;
- :mod:`~sim.experiments.sweep.backends`: a spawn process pool or Ray tasks;
- :mod:`~sim.experiments.sweep.driver`: :func:`run_sweep` (resume, progress, Ctrl-C);
- :mod:`~sim.experiments.sweep.stats`: Wilson, t and bootstrap intervals, the aggregate;
- :mod:`~sim.experiments.sweep.report`: the aggregate as a table.

The episode function is named by an import spec ``"module:function"`` (resolved inside the
worker, so nothing heavy is pickled) with the signature of ``run_episode``:
``fn(scenario, *, seed, out_dir, progress, frame_panels, cache_dir) -> dict`` (metrics.json).
``run_episode(seed=n)`` runs the scenario with ``seed = n``, which also seeds the procedural
world, so every seed has its own world and teach (taught by its worker, cached by
``teach_hash``); teaches that several jobs share are computed once before dispatch.
Per-episode results must be deterministic; the fields that hold wall-clock measurements are
:data:`sim.loop.metrics.WALL_TIME_KEYS` (compare with :func:`sim.loop.metrics.strip_wall_time`).
"""

from sim.experiments.sweep.backends import MAX_POOL_RESTARTS
from sim.experiments.sweep.driver import Backend, SweepOutcome, run_sweep
from sim.experiments.sweep.jobs import (
    DEFAULT_EPISODE_FN,
    RESULT_VERSION,
    EpisodeJob,
    SweepError,
    episode_scenario,
    load_failed,
    load_result,
    make_jobs,
    parse_seeds,
    pending_jobs,
    resolve_episode_fn,
    run_job,
    scenario_digest,
    shared_teaches,
)
from sim.experiments.sweep.report import format_aggregate
from sim.experiments.sweep.stats import (
    CONFIDENCE,
    aggregate,
    bootstrap_interval,
    poisson_interval,
    summarize,
    t_interval,
    wilson_interval,
)

__all__ = [
    "CONFIDENCE",
    "DEFAULT_EPISODE_FN",
    "MAX_POOL_RESTARTS",
    "RESULT_VERSION",
    "Backend",
    "EpisodeJob",
    "SweepError",
    "SweepOutcome",
    "aggregate",
    "bootstrap_interval",
    "episode_scenario",
    "format_aggregate",
    "load_failed",
    "load_result",
    "make_jobs",
    "parse_seeds",
    "pending_jobs",
    "poisson_interval",
    "resolve_episode_fn",
    "run_job",
    "run_sweep",
    "scenario_digest",
    "shared_teaches",
    "summarize",
    "t_interval",
    "wilson_interval",
]
