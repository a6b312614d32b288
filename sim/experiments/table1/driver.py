"""Table I over many scenarios: :func:`evaluate` (what ``lasersam eval`` runs)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from lasersam import LaserSAM, Segmenter
from sim.config import Scenario, ScenarioError, load_scenario
from sim.experiments.table1.evaluator import ScenarioEvaluator
from sim.experiments.table1.frames import EvalFrame, make_frames
from sim.experiments.table1.methods import (
    TABLE_METHODS,
    EvaluationError,
    MethodSpec,
    ablation_methods,
    detector_method,
    sam_methods,
)
from sim.experiments.table1.tally import MethodTally
from sim.progress import progress_bar
from sim.scenarios import find_scenario
from sim.teach.cache import load_or_teach, teach_all

FrameHook = Callable[[ScenarioEvaluator, EvalFrame], None]

DEFAULT_FRAMES_PER_SCENARIO = 20

NOTES = [
    "Figures are pooled over frames: TP/FP/FN summed over all frames and scenarios.",
    "Undefined ratios (zero denominator) are shown as '-'.",
    "Run time: wall time of each detector's detect per frame on this machine's CPU "
    "(a detector's once-per-teach warm_up, e.g. DUFOMap integrating the keyframes, not "
    "counted).",
    "The paper's figures (in brackets) come from SAM on real OS1-128 data; ours are "
    "simulated scans with the segmenter named in each row.",
]


def _load_scenarios(scenario_paths: Sequence[str | Path]) -> list[Scenario]:
    if not scenario_paths:
        raise EvaluationError("no scenario files given")
    scenarios = [load_scenario(find_scenario(p)) for p in scenario_paths]
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ScenarioError(scenario_paths[0], "name", f"duplicate scenario names in {names}")
    return scenarios


def _evaluate_scenario(ev: ScenarioEvaluator, frames_per_scenario: int, bar: Any,
                       frame_hook: FrameHook | None = None) -> int:
    """Run every frame of one scenario (tallies kept in ``ev``); returns the frame count."""
    frames = make_frames(ev.teach, ev.scenario, frames_per_scenario, ev.is_clear)
    bar.total += len(frames) - 1
    bar.set_description(f"eval {ev.scenario.name}")
    bar.refresh()
    for fr in frames:
        ev.run_frame(fr)
        if frame_hook is not None:
            frame_hook(ev, fr)
        bar.update(1)
    return len(frames)


def evaluate(
    scenario_paths: Sequence[str | Path],
    *,
    frames_per_scenario: int = DEFAULT_FRAMES_PER_SCENARIO,
    segmenter: str | None = None,
    checkpoint: str | None = None,
    seed: int | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    teach_workers: int = 1,
    clutter_filter: bool = True,
    frame_hook: FrameHook | None = None,
    detectors: Sequence[str] = (),
    ablation: bool = False,
    camera_at: str | None = None,
    detector_timeout_s: float | None = None,
) -> dict[str, Any]:
    """Table I over the repeat frames of each scenario (see :mod:`sim.experiments.table1`).

    Args:
        scenario_paths: scenario files (or names of shipped scenarios).
        frames_per_scenario: frames per scenario (0: every LiDAR period of the repeat).
        segmenter: also run the two LaserSAM rows with this segmenter (e.g. ``sam_vit_b``).
        checkpoint: checkpoint file for ``segmenter``.
        seed: LiDAR noise seed for every scenario (default: each scenario's seed).
        cache_dir: teach cache folder (default: the runner's).
        progress: show a progress bar (stderr).
        teach_workers: teach the scenarios that are not cached yet in this many processes
            first (the evaluation itself then runs in this process, so run times are not
            measured beside other work of ours).
        clutter_filter: drop the returns the scenario's [declutter] pre-filter calls clutter
            before detection, as the loop does.
        frame_hook: called after each frame with the evaluator (``ev.last_frame`` = scan,
            indices handed to the detectors, detections by method key) and the frame.
        detectors: method specs (``--method``: ``dufomap``, ``pkg.mod:factory``; see
            :mod:`lasersam.detectors`), each one more row, built by its factory per scenario.
        ablation: add the ablation rows (:func:`~sim.experiments.table1.methods.ablation_methods`)
            for ``geometric`` and, when given, ``segmenter``.
        camera_at: ``"live"`` or ``"vertex"``: every scenario's ``[perception] camera_at``
            replaced by it (where the virtual camera sits); None: each scenario's own.
        detector_timeout_s: stop waiting for a method's ``detect`` on a frame after this
            long [s] (``--detector-timeout-s``); the row then fails. None: wait.

    A method that fails (its factory or ``warm_up`` raises; its ``detect`` raises, breaks the
    detector contract or overruns the timeout: :class:`lasersam.detectors.DetectorError`) is
    not run again, in this scenario or the next: its rows (pooled and per scenario) hold
    ``"failed"`` (the error's JSON: method, scenario, frame, message, reason) and the figures
    of the frames it finished; ``result["failed"]`` lists the failures. Every other row is
    computed as if it were not there.

    Returns:
        The evaluation result dict described in :mod:`sim.experiments.paper_table` (pooled
        rows, per-scenario rows, settings, notes, failed); write it with
        :func:`sim.experiments.paper_table.write_tables`.
    """
    if frames_per_scenario < 0:
        raise EvaluationError(f"--frames-per-scenario must be >= 0, got {frames_per_scenario}")
    if detector_timeout_s is not None and not detector_timeout_s > 0:
        raise EvaluationError(f"--detector-timeout-s must be > 0, got {detector_timeout_s}")
    scenarios = [with_camera_at(sc, camera_at) for sc in _load_scenarios(scenario_paths)]
    methods: list[MethodSpec] = list(TABLE_METHODS)
    shared: dict[str, Segmenter] = {}
    if segmenter:  # built once, before any teach: an unknown name or bad checkpoint fails now
        methods += sam_methods(segmenter)
        spec = sam_methods(segmenter)[0]
        shared[segmenter] = LaserSAM(spec.config(scenarios[0].perception, checkpoint)).segmenter
    if ablation:
        methods += ablation_methods(["geometric"] + ([segmenter] if segmenter else []))
    methods += detector_rows(methods, detectors)
    if teach_workers > 1:
        teach_all(scenarios, teach_workers, cache_dir)
    pooled = {m.key: MethodTally() for m in methods}
    per_scenario: dict[str, Any] = {}
    segmenters: dict[str, str] = {}
    failed: dict[str, dict[str, Any]] = {}  # method key -> its first failure (JSON)
    t_start = time.perf_counter()
    with progress_bar(
        total=len(scenarios), unit="frame", desc="eval", dynamic_ncols=True, disable=not progress
    ) as bar:
        for sc in scenarios:
            bar.set_description(f"eval {sc.name}: teach")
            teach, _ = load_or_teach(sc, cache_dir=cache_dir, progress=False)
            ev = ScenarioEvaluator(
                sc, teach, methods, seed=seed, checkpoint=checkpoint, segmenters=shared,
                clutter_filter=clutter_filter, detector_timeout_s=detector_timeout_s,
                skip=list(failed),
            )
            n = _evaluate_scenario(ev, frames_per_scenario, bar, frame_hook)
            for key, exc in ev.failures.items():
                failed.setdefault(key, exc.to_json())
                bar.write(f"eval: {exc}")
            rows = []
            for m in methods:
                segmenters.setdefault(m.key, ev.configs[m.key].segmenter)
                rows.append(_marked(ev.tallies[m.key].row(m, ev.configs[m.key].segmenter),
                                    failed.get(m.key)))
                pooled[m.key].merge(ev.tallies[m.key])
            per_scenario[sc.name] = {"frames": n, "rows": rows}
    settings = {
        "frames_per_scenario": frames_per_scenario or "LiDAR rate",
        "frame_poses": "evenly spaced along the teach path, between vertices; truth poses",
        "map": "nearest teach vertex submap",
        "corridor": "|q| <= planner.q_max_m, at most planner.window_m ahead",
        "clutter_filter": clutter_filter,
        "camera_at": ", ".join(sorted({sc.perception.camera_at for sc in scenarios})),
        "seed": "scenario seed" if seed is None else seed,
        "wall_s": round(time.perf_counter() - t_start, 1),
    }
    return {
        "rows": [_marked(pooled[m.key].row(m, segmenters.get(m.key, "-")), failed.get(m.key))
                 for m in methods],
        "scenarios": per_scenario,
        "frames": sum(s["frames"] for s in per_scenario.values()),
        "settings": settings,
        "notes": list(NOTES),
        "failed": list(failed.values()),
    }


def _marked(row: dict[str, Any], failure: dict[str, Any] | None) -> dict[str, Any]:
    """``row`` with ``"failed"``: the method's failure (JSON), or None."""
    return {**row, "failed": failure}


def with_camera_at(scenario: Scenario, camera_at: str | None) -> Scenario:
    """``scenario`` with ``[perception] camera_at`` set (None: as it is); a bad value raises."""
    if camera_at is None:
        return scenario
    if camera_at not in ("live", "vertex"):
        raise EvaluationError(f"camera_at must be 'live' or 'vertex', got {camera_at!r}")
    perception = scenario.perception.model_copy(update={"camera_at": camera_at})
    return scenario.model_copy(update={"perception": perception})


def detector_rows(methods: Sequence[MethodSpec], detectors: Sequence[str]) -> list[MethodSpec]:
    """One row per method spec, keyed apart from ``methods`` (``method_<key>`` on a clash)."""
    taken = {m.key for m in methods}
    rows = []
    for spec in detectors:
        row = detector_method(spec)
        if row.key in taken:
            row = replace(row, key=f"method_{row.key}")
        if row.key in taken:
            raise EvaluationError(f"--method {spec!r} is given twice")
        taken.add(row.key)
        rows.append(row)
    return rows


def frames_note(frames_per_scenario: int) -> str:
    """One line saying how frames were subsampled (for the CLI)."""
    if frames_per_scenario == 0:
        return "frames: every LiDAR period along the teach path"
    return f"frames: {frames_per_scenario} per scenario, evenly spaced along the teach path"
