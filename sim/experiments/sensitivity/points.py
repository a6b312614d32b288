"""A sweep's points as jobs: the scenario each one runs, its record file, and the worker body.

One job is one (axis values, scenario) point: every method of the table runs on the same frames
of that scenario with the point's perturbations (:class:`PointJob`). Its record lives at
``<out>/points/<scenario>/<axis=value+...>.json``; a valid record there (same digest: same
resolved scenario, frames, seed, methods) means the point is done (resume). :func:`run_point`
is what a worker runs; it returns the record and writes nothing (the driver writes it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import LidarConfig, Scenario, WeatherConfig, load_scenario
from sim.config.lidar_presets import LIDAR_PRESETS
from sim.config.scenario import derived_sensor
from sim.experiments.sensitivity.axes import ICP, Point, PointSettings, point_name
from sim.experiments.sensitivity.perturb import SweepPerturbation
from sim.experiments.table1.methods import (
    TABLE_METHODS,
    TEMPORAL_METHOD,
    MethodSpec,
    ablation_methods,
    sam_methods,
)
from sim.experiments.workers import THREAD_ENV

# 2: LaserSAM is told the pose-error sigma; 3: the [declutter] pre-filter; 4: told nothing
# unless the job's pose_oracle says so
RECORD_VERSION = 5
ORACLE_LABEL = " [oracle: told the injected pose sigma]"
LOCALIZATION_LABEL = " [told: the ICP estimate's covariance]"

#: lidar fields a preset sets (the rest, e.g. rate, noise and intensity model, stay the scenario's)
PATTERN_FIELDS = frozenset(k for p in LIDAR_PRESETS.values() for k in p) | {"elevations_deg"}


def table_methods(segmenter: str | None = None, detectors: Sequence[str] = (),
                  ablation: bool = False) -> list[MethodSpec]:
    """The rows every point runs: Table I's, the temporal LaserSAM-3D, SAM's, ``--method``'s.

    The SAM rows come with ``segmenter``; ``ablation`` adds the ablation rows (for geometric
    and ``segmenter``); ``detectors`` adds one row per ``--method`` spec, as ``lasersam eval``
    adds them (:func:`sim.experiments.table1.driver.detector_rows`).
    """
    from sim.experiments.table1.driver import detector_rows

    base = list(TABLE_METHODS) + [TEMPORAL_METHOD] \
        + (list(sam_methods(segmenter)) if segmenter else [])
    if ablation:
        base += ablation_methods(["geometric"] + ([segmenter] if segmenter else []))
    return base + detector_rows(base, detectors)


def point_scenario(scenario: Scenario, settings: PointSettings) -> Scenario:
    """``scenario`` with the point's scenario overrides (sensor preset, weather rate).

    ``sensor``: the scenario's beam pattern (beams, columns, elevations, range) is replaced by the
    preset's, for the teach and the repeat alike (the teach cache key holds the lidar section);
    ``weather``: ``returns_per_s`` of the scenario's precipitation kind (snow if it has none).
    """
    update: dict[str, Any] = {}
    if settings.sensor is not None:
        kept = {k: v for k, v in scenario.lidar.model_dump().items()
                if k not in PATTERN_FIELDS and k != "preset"}
        update["lidar"] = LidarConfig.model_validate({**kept, "preset": settings.sensor})
    if settings.weather_per_s is not None:
        w = scenario.weather
        update["weather"] = WeatherConfig.model_validate({
            "kind": w.kind if w.kind != "clear" else "snow",
            "returns_per_s": settings.weather_per_s, "max_range_m": w.max_range_m})
    if "lidar" in update:  # the detector's beam pattern follows the sensor
        update["perception"] = derived_sensor(scenario.perception, update["lidar"])
    return scenario.model_copy(update=update) if update else scenario


@dataclass(frozen=True, order=True)
class PointJob:
    """One point: a scenario and the values of the sweep's axes, with the evaluation settings.

    ``digest`` hashes everything the record depends on (resolved scenario of the point, frames,
    seed, clutter filter, methods); a record with another digest is stale and run again.
    """

    scenario_name: str
    point: Point
    scenario_path: str = field(compare=False)
    frames_per_scenario: int = field(compare=False, default=10)
    seed: int | None = field(compare=False, default=None)
    clutter_filter: bool = field(compare=False, default=True)
    segmenter: str | None = field(compare=False, default=None)
    checkpoint: str | None = field(compare=False, default=None)
    detectors: tuple[str, ...] = field(compare=False, default=())
    ablation: bool = field(compare=False, default=False)
    digest: str = field(compare=False, default="")
    detector_timeout_s: float | None = field(compare=False, default=None)  # not in the digest
    pose_oracle: bool = field(compare=False, default=False)

    def result_path(self, out_dir: str | Path) -> Path:
        """``<out_dir>/points/<scenario>/<axis=value+...>.json``."""
        return Path(out_dir) / "points" / self.scenario_name / f"{point_name(self.point)}.json"

    def scenario(self) -> Scenario:
        """The scenario this point runs (file + the point's overrides)."""
        return point_scenario(load_scenario(self.scenario_path), PointSettings.of(self.point))

    def with_digest(self) -> PointJob:
        """A copy of the job with its :attr:`digest` computed."""
        sc = self.scenario()
        blob = json.dumps({
            "version": RECORD_VERSION, "scenario": sc.digest_dump(),
            "point": self.point, "frames": self.frames_per_scenario, "seed": self.seed,
            "clutter_filter": self.clutter_filter, "segmenter": self.segmenter,
            "checkpoint": self.checkpoint, "pose_oracle": self.pose_oracle,
            "methods": [dataclasses.astuple(m)
                        for m in table_methods(self.segmenter, self.detectors, self.ablation)],
        }, sort_keys=True, default=str)
        return dataclasses.replace(self, digest=hashlib.sha256(blob.encode()).hexdigest()[:16])


def load_record(job: PointJob, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored record of ``job`` if its file exists, parses and has the job's digest.

    A record with a failed method (``failed`` not empty) is not done: a rerun runs it again.
    """
    try:
        data = json.loads(job.result_path(out_dir).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("digest") != job.digest \
            or not isinstance(data.get("methods"), list) or data.get("failed"):
        return None
    return data


def load_failed_record(job: PointJob, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored record of ``job`` if it has the job's digest and a failed method, else None."""
    try:
        data = json.loads(job.result_path(out_dir).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and data.get("digest") == job.digest and data.get("failed"):
        return data
    return None


def _shift_left(T: np.ndarray, offset_m: float) -> np.ndarray:
    """(4,4) ``T`` moved ``offset_m`` [m] along its own y axis (left of the heading)."""
    S = np.array(T, np.float64)
    S[:3, 3] += offset_m * S[:3, 1]
    return S


def segmenter_spec(methods: list[MethodSpec], segmenter: str) -> MethodSpec:
    """The first row that runs ``segmenter`` (the SAM rows; a ``--method`` row may follow)."""
    return next(m for m in methods if m.segmenter == segmenter)


def run_point(job: PointJob, cache_dir: str | None = None) -> dict[str, Any]:
    """Evaluate every method on the point's frames; return the record (nothing is written).

    Returns:
        ``{"version", "digest", "scenario", "axes", "seed", "frames", "methods": [{"key",
        "label", "method", "prompts", "segmenter", "counts", "runtimes_ms", "self_check", "removed",
        "row", "failed"}], "pose_error": {"translation_m", "rotation_deg"} (medians over
        frames, of the pose handed to the detectors), "icp_fallbacks", "failed", "wall_s",
        "worker_pid"}``. A method that failed (:class:`lasersam.detectors.DetectorError`:
        its factory, ``warm_up`` or a frame's ``detect``) has its failure's JSON in
        ``failed`` (and in the record's ``failed`` list); the other methods are scored as usual.
    """
    from lasersam import LaserSAM
    from sim.experiments.table1.evaluator import ScenarioEvaluator
    from sim.experiments.table1.frames import make_frames
    from sim.robot.registration import Localizer
    from sim.teach.cache import load_or_teach

    os.environ.update(THREAD_ENV)
    t0 = time.perf_counter()
    settings = PointSettings.of(job.point)
    sc = job.scenario()
    seed = sc.seed if job.seed is None else job.seed
    teach, _ = load_or_teach(sc, cache_dir=cache_dir, progress=False)
    methods = table_methods(job.segmenter, job.detectors, job.ablation)
    shared = {}
    if job.segmenter:
        cfg = segmenter_spec(methods, job.segmenter).config(sc.perception, job.checkpoint)
        shared[job.segmenter] = LaserSAM(cfg).segmenter
    localizer = None
    if settings.pose_error == ICP:
        localizer = Localizer(teach.vertex_poses, lambda k: teach.submap(k)[0],
                              teach.T_vehicle_sensor, voxel_m=sc.localization.voxel_m,
                              max_correspondence_m=sc.localization.max_correspondence_m)
    perturb = SweepPerturbation(seed, sc.name, settings.pose_error, settings.intensity_noise,
                                sc.lidar.intensity_max, localizer, oracle=job.pose_oracle,
                                pose_uncertainty=sc.perception.pose_uncertainty)
    ev = ScenarioEvaluator(sc, teach, methods, seed=seed, checkpoint=job.checkpoint,
                           segmenters=shared, clutter_filter=job.clutter_filter,
                           perturbation=perturb, detector_timeout_s=job.detector_timeout_s)
    off = settings.lateral_offset_m
    frames = make_frames(teach, sc, job.frames_per_scenario,
                         lambda T, t: ev.is_clear(_shift_left(T, off), t))
    frames = [dataclasses.replace(f, T_world_vehicle=_shift_left(f.T_world_vehicle, off))
              for f in frames]
    for fr in frames:
        ev.run_frame(fr)
    err = np.asarray(perturb.errors, np.float64).reshape(-1, 2)
    out_methods = []
    def told(m: MethodSpec) -> str:  # what a LaserSAM row is told of the pose
        if m.method != "lasersam":
            return ""
        if settings.pose_error == ICP and sc.perception.pose_uncertainty == "localization":
            return LOCALIZATION_LABEL
        return ORACLE_LABEL if job.pose_oracle else ""

    for m in methods:
        tally, seg = ev.tallies[m.key], ev.configs[m.key].segmenter
        out_methods.append({
            "key": m.key, "label": m.label + told(m),
            "method": m.method, "prompts": m.prompts,
            "segmenter": seg, "counts": tally.counts, "runtimes_ms": tally.runtimes_ms,
            "self_check": [list(x) for x in tally.self_check],
            "removed": tally.removed, "row": tally.row(m, seg),
            "failed": ev.failures[m.key].to_json() if m.key in ev.failures else None,
        })
    return {
        "version": RECORD_VERSION,
        "digest": job.digest,
        "scenario": job.scenario_name,
        "axes": dict(job.point),
        "seed": seed,
        "frames": len(frames),
        "methods": out_methods,
        "pose_error": {"translation_m": float(np.median(err[:, 0])) if len(err) else None,
                       "rotation_deg": float(np.median(err[:, 1])) if len(err) else None},
        "icp_fallbacks": perturb.icp_fallbacks,
        "failed": [e.to_json() for e in ev.failures.values()],
        "wall_s": time.perf_counter() - t0,
        "worker_pid": os.getpid(),
    }
