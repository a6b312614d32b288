"""Run one repeat episode end to end: files, progress bar, Ctrl-C, panels, observers.

:func:`run_episode` steps a :class:`~sim.loop.session.RepeatSession` to its end and reports to
:class:`EpisodeObserver` objects: the run's own files (:class:`RunFiles`) and progress bar are
observers, and callers add theirs (e.g. a recorder) with ``observers=``.

Files (with ``out_dir``), written as the run goes: ``config.json`` (resolved scenario),
``frames.jsonl`` (one line per LiDAR frame, flushed), ``metrics.json`` (rewritten every
``METRICS_EVERY_FRAMES`` frames with ``complete: false``, and at the end), and at the end
``trajectory.png`` and up to ``MAX_PANELS`` frame panels under ``panels/`` (drawn by
:mod:`sim.viz.figures`; this module collects their data).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from sim.config import Scenario, load_scenario, parse_scenario
from sim.io.results import JsonlWriter, read_jsonl, write_json_atomic
from sim.loop.session import RepeatSession, StepInfo
from sim.progress import progress_bar
from sim.scenarios import jittered_episode
from sim.teach.record import TeachRecord
from sim.viz.figures import ChangeMarker, plot_frame_panel, plot_trajectory

METRICS_EVERY_FRAMES = 20  # metrics.json rewritten (complete: false) this often
MAX_PANELS = 6
PANEL_SPACING_S = 2.0
PANEL_MIN_CHANGED_POINTS = 20  # a frame without instances is worth a panel above this
MAX_DETECTED_POINTS = 20000  # kept for the trajectory figure
DETECTED_POINTS_PER_FRAME = 200  # about this many of each frame's obstacle points are kept


@runtime_checkable
class EpisodeObserver(Protocol):
    """Watches one episode run by :func:`run_episode`; called in the order given.

    - ``on_reset(session)``: once, after :meth:`RepeatSession.reset` (the world is built, the
      vehicle is at the route start, ``session.time`` is the start time).
    - ``on_step(session, info)``: after every :meth:`RepeatSession.step`, with its
      :class:`~sim.loop.session.StepInfo`; ``session`` holds the step's state
      (``last_scan``, ``last_frame`` with its ``last_frame_scan``, ``plan``, ``truth``...).
      The last call has ``info.end_reason`` set.
    - ``on_end(session, metrics)``: once, when the episode ends: with the final metrics dict
      (``complete: true``), or, on Ctrl-C / SIGTERM (a ``KeyboardInterrupt``), with the
      partial metrics (``complete: false``, ``end_reason`` ``"interrupted"`` or the
      exception's ``end_reason``) before the exception propagates. Not called when the episode
      fails with another exception or is interrupted before ``on_reset``.

    Observers must not change the session: the run stays deterministic with or without them.
    """

    def on_reset(self, session: RepeatSession) -> None:
        """The episode has been reset."""

    def on_step(self, session: RepeatSession, info: StepInfo) -> None:
        """One step has run."""

    def on_end(self, session: RepeatSession, metrics: dict) -> None:
        """The episode has ended with these metrics."""


# --------------------------------------------------------------------------- run_episode
def run_episode(
    scenario: Scenario | Mapping[str, Any] | str | os.PathLike[str],
    *,
    seed: int | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    frame_panels: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
    teach: TeachRecord | None = None,
    observers: Sequence[EpisodeObserver] = (),
    jitter: bool = True,
    method: str | None = None,
    detector_timeout_s: float | None = None,
) -> dict:
    """Teach (cached) and repeat ``scenario`` once; return the metrics dict.

    Args:
        scenario: a :class:`~sim.config.Scenario`, a mapping (validated as a scenario file's
            contents) or the path of a scenario TOML file.
        seed: overrides ``scenario.seed`` (an int >= 0).
        out_dir: folder for the run's files (see the module docstring); None writes nothing.
        progress: show progress bars (teach and repeat).
        frame_panels: draw the frame panels (with ``out_dir``).
        cache_dir: teach cache folder.
        teach: a teach record to use instead of the cache.
        observers: :class:`EpisodeObserver` objects, called after the run's own.
        jitter: move each change within its ``jitter_m`` first, drawn from the episode seed
            (:func:`sim.scenarios.jittered_episode`; ``config.json`` holds the placements that
            ran); False: the placements as written.
        method: a detector's method spec (``dufomap``, ``pkg.mod:factory``; see
            :mod:`lasersam.detectors`) used instead of LaserSAM; None: LaserSAM. The metrics
            then say ``"method"``.
        detector_timeout_s: stop waiting for a frame's ``detect`` after this long [s]
            (``--detector-timeout-s``); None: wait.

    A detector that fails (raises, breaks the detector contract, overruns the timeout; its
    factory or ``warm_up`` raises) ends the episode with ``end_reason`` ``"detector_error"``:
    the files are written as for any other end (``metrics.json`` ``complete: true`` with the
    metrics up to that frame and ``detector_error``: method, frame, message), and the metrics
    are returned (:class:`~sim.loop.session.RepeatSession`).

    On a ``KeyboardInterrupt`` (or a subclass: its ``end_reason`` attribute, default
    ``"interrupted"``, becomes the episode's end reason) the partial metrics are written with
    ``complete: false`` and the exception propagates.

    Raises:
        TypeError: an argument of the wrong type (the message names it and the expected type).
        ValueError: a negative seed; :class:`~sim.config.ScenarioError` for a bad scenario.
    """
    sc, out, cache, extra = _checked_args(scenario, seed, out_dir, cache_dir, teach, observers)
    if jitter:
        sc = jittered_episode(sc)
    if method is not None and not isinstance(method, str):
        raise TypeError(f"method must be None or a str, got {type(method).__name__}")
    session = RepeatSession(sc, teach=teach, cache_dir=cache, progress=progress, method=method,
                            detector_timeout_s=detector_timeout_s)
    own: list[RunFiles | ProgressBar] = []
    if out is not None:
        own.append(RunFiles(out, sc, frame_panels))
    if progress:
        own.append(ProgressBar(sc.name))
    everyone: list[EpisodeObserver] = [*own, *extra]
    reset = False
    try:
        session.reset()
        reset = True
        for obs in everyone:
            obs.on_reset(session)
        while not session.done:
            info = session.step()
            for obs in everyone:
                obs.on_step(session, info)
    except KeyboardInterrupt as exc:
        if reset:
            session.stop(getattr(exc, "end_reason", "interrupted"))
            partial = session.metrics(complete=False)
            for obs in everyone:
                obs.on_end(session, partial)
        raise
    finally:
        session.close()  # the perception worker
        for obs in own:
            obs.close()
    metrics = session.metrics(complete=True)
    metrics["teach_from_cache"] = bool(session.teach_from_cache)
    if method is not None:
        metrics["method"] = method
    for obs in everyone:
        obs.on_end(session, metrics)
    return metrics


def _checked_args(
    scenario: object, seed: object, out_dir: object, cache_dir: object, teach: object,
    observers: object,
) -> tuple[Scenario, Path | None, Path | None, list[EpisodeObserver]]:
    """Validate :func:`run_episode`'s arguments: the scenario with ``seed`` applied, paths."""
    if isinstance(scenario, Scenario):
        sc = scenario
    elif isinstance(scenario, Mapping):
        sc = parse_scenario(dict(scenario), "<mapping>")
    elif isinstance(scenario, (str, os.PathLike)):
        sc = load_scenario(Path(scenario))
    else:
        raise TypeError("scenario must be a Scenario, a mapping or a path (str or os.PathLike),"
                        f" got {type(scenario).__name__}")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be an int >= 0 or None, got {type(seed).__name__}")
        if seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {seed}")
        sc = sc.model_copy(update={"seed": int(seed)})
    if teach is not None and not isinstance(teach, TeachRecord):
        raise TypeError(f"teach must be a TeachRecord or None, got {type(teach).__name__}")
    if isinstance(observers, (str, bytes)) or not isinstance(observers, Sequence):
        raise TypeError("observers must be a sequence of EpisodeObserver, got "
                        f"{type(observers).__name__}")
    for i, obs in enumerate(observers):
        if not isinstance(obs, EpisodeObserver):
            raise TypeError(f"observers[{i}] must be an EpisodeObserver (on_reset, on_step, "
                            f"on_end), got {type(obs).__name__}")
    return sc, _path_or_none(out_dir, "out_dir"), _path_or_none(cache_dir, "cache_dir"), \
        list(observers)


def _path_or_none(value: object, name: str) -> Path | None:
    if value is None:
        return None
    if isinstance(value, (str, os.PathLike)):
        return Path(value)
    raise TypeError(f"{name} must be a path (str or os.PathLike) or None, "
                    f"got {type(value).__name__}")


# --------------------------------------------------------------------------- own observers
class RunFiles:
    """The run's files in ``out`` (see the module docstring); an :class:`EpisodeObserver`."""

    def __init__(self, out: Path, scenario: Scenario, frame_panels: bool) -> None:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", scenario.model_dump(mode="json"))
        self.out = out
        self.frame_panels = frame_panels
        self.writer: JsonlWriter | None = JsonlWriter(out / "frames.jsonl")
        self.panels: list[dict[str, Any]] = []
        self._last_panel_t = -1e9
        self.detected_xy: list[np.ndarray] = []  # obstacle points, for the trajectory figure

    def on_reset(self, session: RepeatSession) -> None:
        """Nothing to write at reset."""

    def on_step(self, session: RepeatSession, info: StepInfo) -> None:
        """Append the frame line; rewrite metrics.json now and then; keep panel data."""
        if self.writer is not None:
            self.writer.write(frame_record(session, info))
        if session.frame_index % METRICS_EVERY_FRAMES == 0:
            write_json_atomic(self.out / "metrics.json", session.metrics(complete=False))
        pts = info.changed_points_xy
        if len(pts):
            self.detected_xy.append(pts[:: max(1, len(pts) // DETECTED_POINTS_PER_FRAME)])
        if self.frame_panels and info.perception_ran and len(self.panels) < MAX_PANELS and \
                info.time - self._last_panel_t >= PANEL_SPACING_S and panel_worthy(session):
            self.panels.append(panel_data(session))  # drawn at the end
            self._last_panel_t = info.time

    def on_end(self, session: RepeatSession, metrics: dict) -> None:
        """Write metrics.json; a complete run also gets its trajectory figure and panels."""
        self.close()
        write_json_atomic(self.out / "metrics.json", metrics)
        if not metrics["complete"]:
            return
        write_trajectory(session, self.out / "trajectory.png", metrics, self.detected_xy)
        for data in self.panels:
            data = dict(data)
            plot_frame_panel(self.out / "panels" / data.pop("name"), **data)

    def close(self) -> None:
        """Close frames.jsonl (idempotent)."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class ProgressBar:
    """A bar over the route's length (:func:`sim.progress.progress_bar`); an observer."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.bar: Any = None

    def on_reset(self, session: RepeatSession) -> None:
        """Open the bar."""
        self.bar = progress_bar(total=round(session.frame.length, 1), unit="m",
                                desc=self.name, leave=False)

    def on_step(self, session: RepeatSession, info: StepInfo) -> None:
        """Show the arc length reached, sim time and plan status."""
        if self.bar is not None:
            self.bar.n = round(min(max(info.p, 0.0), session.frame.length), 1)
            self.bar.set_postfix_str(f"t={info.time:.1f}s {info.plan_status}", refresh=False)
            self.bar.refresh()

    def on_end(self, session: RepeatSession, metrics: dict) -> None:
        """Close the bar."""
        self.close()

    def close(self) -> None:
        """Close the bar (idempotent)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# --------------------------------------------------------------------------- file contents
def frame_record(session: RepeatSession, info: StepInfo) -> dict[str, Any]:
    """The ``frames.jsonl`` line of a step."""
    rec: dict[str, Any] = {
        "frame": session.frame_index,
        "t": round(info.time, 6),
        "pose": [round(v, 5) for v in info.pose2d],
        "est": [round(v, 5) for v in info.estimated_pose2d],
        "p": round(info.p, 4),
        "q": round(info.q, 4),
        "speed": round(info.speed, 4),
        "cmd": [round(c, 4) for c in session.world.vehicle.command],
        "plan": info.plan_status,
        "collisions": info.collisions,
        "scan_points": 0 if session.last_scan is None else len(session.last_scan),
        "perception": info.perception_ran,
        "end_reason": info.end_reason,
        "timing_ms": {k: round(v, 3) for k, v in info.timings.items()},
    }
    counts = session.truth.frame_counts
    if info.perception_ran and counts is not None:
        tp, fp, fn = counts
        rec.update(changed_points=len(info.changed_points_xy), tp=tp, fp=fp, fn=fn)
    frame, health = session.last_frame, session.robot.health
    if frame is not None and health is not None:  # the robot's perception health
        rec.update(clutter_fraction=round(frame.clutter_fraction, 5), swamped=health.swamped)
    aligned = None if frame is None or not info.perception_ran else frame.detection.alignment
    if aligned is not None:  # LaserSAM's own self-check of the pose it was handed
        rec["self_check"] = {k: v for k, v in aligned.to_json().items()
                             if k != "time_ms"}  # its time: in timing_ms' perception
    estimate = session.robot.estimate
    loc = None if estimate is None else estimate.registration
    if loc is not None:
        rec["loc"] = {"fallback": loc.fallback, "inliers": round(loc.inlier_ratio, 3),
                      "corr_m": round(loc.correction_m, 4), "health": (round(loc.health, 3)
                                                          if math.isfinite(loc.health) else None),
                      "degenerate_dims": loc.degenerate_dims, "remapped": loc.remapped}
        if estimate.cov_xy_yaw is not None:  # [m^2, m rad, rad^2], world x, y, yaw
            rec["loc"]["cov_xy_yaw"] = [[float(f"{v:.4g}") for v in row]
                                        for row in estimate.cov_xy_yaw.tolist()]
    return rec


def panel_worthy(session: RepeatSession) -> bool:
    """The step's perception frame found an object, or many truly changed points are in view."""
    frame, scan = session.last_frame, session.last_frame_scan
    if frame is None or scan is None or frame.detection.live_view is None:
        return False
    det = frame.detection
    return bool(len(det.instances) or
                np.count_nonzero(scan.changed & det.in_view) > PANEL_MIN_CHANGED_POINTS)


def panel_data(session: RepeatSession) -> dict[str, Any]:
    """Copy what a frame panel needs from the step's perception frame (drawn at the end)."""
    frame, scan = session.last_frame, session.last_frame_scan
    assert frame is not None and scan is not None and frame.detection.live_view is not None
    det, sub, view = frame.detection, frame.index, frame.detection.live_view
    h, w = view.valid.shape
    truth = np.zeros(h * w, bool)
    found = np.zeros(h * w, bool)
    px = view.point_pixel  # per point of the frustum subset handed to the detector
    ok = px >= 0
    truth[px[ok & scan.changed[sub]]] = True
    found[px[ok & det.changed[sub]]] = True
    k = len(det.prompts)
    masks = np.zeros((k, 2, h, w), bool)
    if k and det.map_masks is not None and det.live_masks is not None:
        masks[:, 0], masks[:, 1] = det.map_masks, det.live_masks
    map_rgb = det.map_image if det.map_image is not None else np.zeros((h, w, 3), np.uint8)
    return {
        "name": f"frame_{session.frame_index:05d}.png",
        "map_rgb": map_rgb.copy(),
        "live_rgb": det.live_image.copy(),
        "prompts_uv": det.prompts.copy(),
        "masks": masks,
        "mask_changed": det.mask_changed.copy(),
        "truth_image": truth.reshape(h, w),
        "detected_image": found.reshape(h, w),
        "title": f"{session.scenario.name}  t={session.time:.1f} s  frame {session.frame_index}",
    }


def write_trajectory(session: RepeatSession, path: Path, metrics: dict,
                     detected_xy: list[np.ndarray]) -> None:
    """The top-down trajectory figure: teach path, driven path, changes, obstacle points."""
    truth = session.truth
    frames = read_jsonl(path.parent / "frames.jsonl")
    repeat_xy = np.array([f["pose"][:2] for f in frames], np.float64).reshape(-1, 2)
    acc = truth.metrics
    positions = truth.change_positions(session.time)
    changes = []
    for inst in session.world.info.instances:
        if inst.changed and inst.id in truth.change_ids:  # not the drivable ones
            xy = positions[truth.change_ids.index(inst.id)]
            changes.append(ChangeMarker((float(xy[0]), float(xy[1])), inst.radius_m, inst.cls,
                                        inst.id in acc.passed and inst.id not in acc.collided_with))
    det = np.vstack(detected_xy) if detected_xy else np.zeros((0, 2))
    plot_trajectory(
        path,
        teach_xy=session.teach_path_xy,
        repeat_xy=repeat_xy,
        changes=changes,
        detected_xy=det[:MAX_DETECTED_POINTS],
        corridor_half_width_m=session.scenario.planner.q_max_m,
        safety_stops_xy=np.array(session.truth.metrics.safety_stop_xy).reshape(-1, 2),
        title=(f"{metrics['scenario']}: {metrics['end_reason']}, "
               f"{metrics['changes']['avoided']}/{metrics['changes']['total']} avoided, "
               f"{metrics['collisions']} collisions"),
    )
