"""The sensitivity driver: the points of a sweep, run on a backend, each record written as it ends.

Records are written atomically (temp file + ``os.replace``) as each point finishes, so a sweep
stopped at any moment leaves only complete records, and a rerun runs only the points without a
valid one (resume). The outputs (:mod:`~sim.experiments.sensitivity.report`) are then drawn from
every record on disk. ``workers=1`` with the process backend runs the points in this process
(run times measured without a pool beside them); otherwise they run on the backends of
``lasersam sweep`` (:mod:`sim.experiments.sweep.backends`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.config import load_scenario
from sim.experiments.sensitivity.axes import point_name, sweep_points
from sim.experiments.sensitivity.points import (
    PointJob,
    load_failed_record,
    load_record,
    run_point,
)
from sim.experiments.sensitivity.report import write_outputs
from sim.experiments.sweep.backends import import_ray, run_process_backend, run_ray_backend
from sim.experiments.table1.methods import EvaluationError
from sim.io.results import write_json_atomic
from sim.progress import progress_bar
from sim.scenarios import find_scenario
from sim.teach.cache import teach_all


@dataclass
class SensitivityOutcome:
    """What one call of :func:`run_sensitivity` did: points run, skipped (done), failed.

    ``failed``: (job, one line) of the points that raised, and of those whose record holds a
    failed method (one entry per failed method: its reason); ``records`` includes the latter.
    """

    ran: list[PointJob]
    skipped: list[PointJob]
    failed: list[tuple[PointJob, str]]
    records: list[dict[str, Any]]
    written: list[Path]
    wall_s: float


def make_point_jobs(scenario_paths: Sequence[str | Path], axes: dict[str, tuple[str, ...]], *,
                    frames_per_scenario: int, seed: int | None, clutter_filter: bool,
                    segmenter: str | None, checkpoint: str | None,
                    detectors: Sequence[str] = (), ablation: bool = False,
                    detector_timeout_s: float | None = None,
                    pose_oracle: bool = False) -> list[PointJob]:
    """One job per (point, scenario), sorted by (scenario, point); each with its digest."""
    if not scenario_paths:
        raise EvaluationError("no scenario files given")
    if frames_per_scenario < 0:
        raise EvaluationError(f"--frames-per-scenario must be >= 0, got {frames_per_scenario}")
    jobs: list[PointJob] = []
    names: dict[str, str] = {}
    for arg in scenario_paths:
        path = find_scenario(arg)
        sc = load_scenario(path)
        if sc.name in names:
            raise EvaluationError(f"scenario {sc.name!r} given twice ({names[sc.name]}, {path})")
        names[sc.name] = str(path)
        for point in sweep_points(axes):
            job = PointJob(sc.name, point, str(path), frames_per_scenario, seed,
                           clutter_filter, segmenter, checkpoint, tuple(detectors), ablation,
                           detector_timeout_s=detector_timeout_s, pose_oracle=pose_oracle)
            jobs.append(job.with_digest())
    return sorted(jobs)


def run_sensitivity(
    scenario_paths: Sequence[str | Path],
    axes: dict[str, tuple[str, ...]],
    out_dir: str | Path,
    *,
    frames_per_scenario: int = 10,
    seed: int | None = None,
    clutter_filter: bool = True,
    segmenter: str | None = None,
    checkpoint: str | None = None,
    detectors: Sequence[str] = (),
    ablation: bool = False,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    detector_timeout_s: float | None = None,
    pose_oracle: bool = False,
) -> SensitivityOutcome:
    """Run every point of the sweep without a valid record under ``out_dir``; write outputs.

    Args:
        scenario_paths: scenario files or shipped names.
        axes: ``{axis: (values...)}`` (:func:`~sim.experiments.sensitivity.axes.parse_vary`);
            their product is swept.
        out_dir: the sweep's folder (records under ``points/``, outputs beside them).
        frames_per_scenario: frames per scenario and point (0: every LiDAR period).
        seed: LiDAR noise and perturbation seed (default: each scenario's).
        clutter_filter: drop the returns the scenario's [declutter] pre-filter calls clutter
            before detection, as the loop does.
        segmenter: also run the SAM rows with this segmenter.
        checkpoint: the checkpoint file of ``segmenter``.
        detectors: ``--method`` specs, one more row each (:mod:`lasersam.detectors`).
        ablation: add the ablation rows (``--ablation``).
        workers: points in parallel (1 with ``process``: in this process).
        backend: ``process`` (spawn pool) or ``ray``.
        ray_address: the Ray cluster to join (default: a local Ray).
        cache_dir: teach cache folder.
        progress: a progress bar over the points (stderr).
        detector_timeout_s: stop waiting for a method's ``detect`` after this long [s]
            (``--detector-timeout-s``): the method fails at that point. None: wait.
        pose_oracle: tell LaserSAM the sigma of the pose error the sweep injects
            (``--pose-oracle``; an oracle no robot has: its rows are labelled so). Off: the
            detectors get the perturbed pose and nothing else, as in the loop.

    A point whose record holds a failed method is written (the other methods' figures are
    in it, the failed one is marked in the tables and ``sensitivity.json``) and counted in
    ``failed``; a rerun runs it again.
    """
    if workers < 1:
        raise EvaluationError(f"--workers must be >= 1, got {workers}")
    if backend not in ("process", "ray"):
        raise EvaluationError(f"unknown backend {backend!r} (process or ray)")
    if backend == "ray":
        import_ray()
    t0 = time.perf_counter()
    out = Path(out_dir)
    jobs = make_point_jobs(scenario_paths, axes, frames_per_scenario=frames_per_scenario,
                           seed=seed, clutter_filter=clutter_filter, segmenter=segmenter,
                           checkpoint=checkpoint, detectors=detectors, ablation=ablation,
                           detector_timeout_s=detector_timeout_s, pose_oracle=pose_oracle)
    todo = [j for j in jobs if load_record(j, out) is None]
    skipped = [j for j in jobs if j not in set(todo)]
    ran: list[PointJob] = []
    failed: list[tuple[PointJob, str]] = []
    cache = None if cache_dir is None else str(cache_dir)
    bar = progress_bar(total=len(jobs), initial=len(skipped), unit="point", desc="vary",
                       file=sys.stderr, dynamic_ncols=True, disable=not progress)

    def on_done(job: PointJob, record: dict[str, Any] | None, error: str | None) -> None:
        if record is not None:
            write_json_atomic(job.result_path(out), record)
            ran.append(job)
            for f in record.get("failed") or []:
                failed.append((job, f["reason"]))
                bar.write(f"point {job.scenario_name} {point_name(job.point)}: {f['reason']}")
        else:
            failed.append((job, (error or "unknown error").splitlines()[0]))
            bar.write(f"point {job.scenario_name} {point_name(job.point)} failed: "
                      f"{failed[-1][1]}")
        bar.update(1)

    try:
        if todo:  # each distinct teach once, before the points that share it
            teach_all(list({j.scenario().teach_hash(): j.scenario() for j in todo}.values()),
                      workers, cache)
        if todo and backend == "process" and workers == 1:
            for job in todo:
                bar.set_description(f"vary {job.scenario_name} {point_name(job.point)}")
                try:
                    record = run_point(job, cache)
                except (EvaluationError, ValueError) as exc:
                    on_done(job, None, f"{type(exc).__name__}: {exc}")
                else:
                    on_done(job, record, None)
        elif todo and backend == "process":
            run_process_backend(todo, workers, (cache,), on_done, worker=run_point)
        elif todo:
            run_ray_backend(todo, workers, (cache,), on_done, ray_address, worker=run_point)
    finally:
        bar.close()
    records = [r for r in (load_record(j, out) or load_failed_record(j, out) for j in jobs)
               if r is not None]
    settings = {
        "frames_per_scenario": frames_per_scenario or "LiDAR rate",
        "seed": "scenario seed" if seed is None else seed,
        "clutter_filter": clutter_filter,
        "pose_oracle": pose_oracle,
        "segmenter": segmenter,
        "scenarios": sorted({j.scenario_name for j in jobs}),
        "points": len(jobs),
    }
    points = sweep_points(axes)
    written = write_outputs(out, axes, points, records, settings)
    return SensitivityOutcome(ran, skipped, failed, records, written, time.perf_counter() - t0)
