"""Change detection scored over time: ``lasersam eval SCENARIO... --sequence``.

Frames: the repeat driven open-loop along the teach path at the target speed, one frame per
perception period (``repeat.perception_hz``), pedestrians where they are at each frame's time
(:class:`~sim.experiments.table1.evaluator.ScenarioEvaluator`); a frame where the vehicle
would overlap a change is left out (the sequence then has a gap: those two frames are not
consecutive).

Rows: ``lasersam_3d`` (LaserSAM with 3D prompts, each frame alone: its instances get a new id
every frame) and ``lasersam_3d_temporal`` (:class:`lasersam.temporal.TemporalLaserSAM`:
tracks and track prompts; an instance of a confirmed track carries the track's id, the others
a new one). A detector with the optional track output is scored on its tracks, one without on
its per-frame instances.

Ground truth per frame: the changed objects (scan instance ids) with at least
``MIN_GT_POINTS`` changed points in the camera view. A hypothesis matches an object when the
IoU of their point sets (the in-view live points) is at least 0.5. The CLEAR MOT figures (MOTA,
MOTP as the mean ``1 - IoU`` of the matches), IDF1 and the identity switches are
:mod:`motmetrics`'s. **Flicker** (:func:`flicker`): of the objects visible in two consecutive
frames and found (matched) in the first, the share missed in the second. IoU / precision /
recall are the point-wise ones pooled over the frames (as Table I's "full" view). **HOTA** is
TrackEval's (:class:`trackeval.metrics.HOTA`, the mean over its localisation thresholds, on the
same point-set IoU as similarity) when the ``trackeval`` package is installed; ``hota`` is null
without it. It is not a dependency: its wheel requires ``opencv-python``, which clashes with the
project's ``opencv-python-headless``; ``pip install --no-deps trackeval`` and then ``pip install
pycocotools tabulate`` (what it imports beside numpy and scipy) add it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import motmetrics as mm
import numpy as np

from sim.experiments.table1.driver import _load_scenarios
from sim.experiments.table1.evaluator import ScenarioEvaluator
from sim.experiments.table1.frames import EvalFrame, poses_along
from sim.experiments.table1.methods import TEMPORAL_METHOD, EvaluationError, MethodSpec
from sim.experiments.table1.tally import MethodTally
from sim.progress import progress_bar
from sim.teach.cache import load_or_teach

MIN_GT_POINTS = 10
MATCH_IOU = 0.5
SEQUENCE_METHODS = (
    MethodSpec("lasersam_3d", "LaserSAM-3D, each frame alone", "lasersam", "3d"),
    TEMPORAL_METHOD,
)


def flicker(visible: Sequence[set[Any]], found: Sequence[set[Any]],
            consecutive: Sequence[bool] | None = None) -> float | None:
    """Of the objects visible in frames k and k+1 and found in k, the share missed in k+1.

    ``visible[k]``, ``found[k]``: object ids per frame; ``consecutive[k]``: frames k and k+1
    follow each other (default all). None when no object was seen and found so.
    """
    pairs = missed = 0
    for k in range(len(visible) - 1):
        if consecutive is not None and not consecutive[k]:
            continue
        both = visible[k] & visible[k + 1] & found[k]
        pairs += len(both)
        missed += len(both - found[k + 1])
    return missed / pairs if pairs else None


def sequence_frames(ev: ScenarioEvaluator) -> list[EvalFrame]:
    """The scenario's clear frames, one per perception period along the teach path."""
    sc, V = ev.scenario, ev.teach.vertex_poses
    length = float(np.linalg.norm(np.diff(V[:, :2, 3], axis=0), axis=1).sum())
    speed, rate = float(sc.planner.target_speed_mps), float(sc.repeat.perception_hz)
    times = np.arange(0.0, length / speed, 1.0 / rate)
    poses = poses_along(V, times * speed)
    out = [EvalFrame(k, float(t * speed), float(t), P, ev.teach.nearest_vertex(P[:2, 3]))
           for k, (t, P) in enumerate(zip(times, poses, strict=True)) if ev.is_clear(P, float(t))]
    if not out:
        raise EvaluationError(f"{sc.name}: no frame along the teach path is clear")
    return out


class SequenceScore:
    """One method's events over the frames of one or more sequences."""

    def __init__(self) -> None:
        self.acc = mm.MOTAccumulator(auto_id=False)
        self.visible: list[set[Any]] = []
        self.found: list[set[Any]] = []
        self.consecutive: list[bool] = []
        self._frame = 0
        self._last: tuple[str, int] | None = None
        self._ids: dict[tuple[str, str, Any], int] = {}  # motmetrics wants numeric ids
        self._hota_frames: list[tuple[list[int], list[int], np.ndarray]] = []

    def _id(self, key: tuple[str, str, Any]) -> int:
        return self._ids.setdefault(key, len(self._ids) + 1)

    def add(self, seq: str, k: int, gt: dict[Any, np.ndarray], hyp: dict[Any, np.ndarray]
            ) -> None:
        """Frame ``k`` of sequence ``seq``: object id -> its point indices, for both sides."""
        g_ids, h_ids = list(gt), list(hyp)
        sim = np.zeros((len(g_ids), len(h_ids)))
        for i, g in enumerate(g_ids):
            for j, h in enumerate(h_ids):
                inter = len(np.intersect1d(gt[g], hyp[h], assume_unique=True))
                sim[i, j] = inter / (len(gt[g]) + len(hyp[h]) - inter) if inter else 0.0
        dist = np.where(sim >= MATCH_IOU, 1.0 - sim, np.nan)
        o_ids = [self._id(("o", seq, g)) for g in g_ids]
        t_ids = [self._id(("h", seq, h)) for h in h_ids]
        self.acc.update(o_ids, t_ids, dist, frameid=self._frame)
        self._hota_frames.append((o_ids, t_ids, sim))
        self._frame += 1
        if self.visible:
            self.consecutive.append(self._last == (seq, k - 1))
        self._last = (seq, k)
        self.visible.append(set(g_ids))
        self.found.append({g for i, g in enumerate(g_ids) if np.isfinite(dist[i]).any()})

    def summary(self) -> dict[str, Any]:
        """MOTA, MOTP, IDF1, identity switches, flicker (None where undefined)."""
        m = mm.metrics.create().compute(self.acc, metrics=["mota", "motp", "idf1",
                                                           "num_switches"], name="m")
        def val(name: str) -> float | None:
            v = float(m[name].iloc[0])
            return v if np.isfinite(v) else None

        return {"mota": val("mota"), "motp": val("motp"), "idf1": val("idf1"),
                "hota": self.hota(),
                "id_switches": int(m["num_switches"].iloc[0]),
                "flicker": flicker(self.visible, self.found, self.consecutive)}


    def hota(self) -> float | None:
        """TrackEval's HOTA over the frames (None without ``trackeval`` or without frames)."""
        try:
            from trackeval.metrics import HOTA
        except ImportError:
            return None
        if not self._hota_frames:
            return None
        g_map: dict[int, int] = {}
        t_map: dict[int, int] = {}
        gt_ids, tr_ids, sims = [], [], []
        for o, t, sim in self._hota_frames:
            gt_ids.append(np.array([g_map.setdefault(i, len(g_map)) for i in o], int))
            tr_ids.append(np.array([t_map.setdefault(i, len(t_map)) for i in t], int))
            sims.append(sim)
        data = {"num_timesteps": len(sims), "num_gt_ids": len(g_map),
                "num_tracker_ids": len(t_map), "num_gt_dets": sum(len(g) for g in gt_ids),
                "num_tracker_dets": sum(len(t) for t in tr_ids), "gt_ids": gt_ids,
                "tracker_ids": tr_ids, "similarity_scores": sims}
        v = float(np.mean(HOTA().eval_sequence(data)["HOTA"]))
        return v if np.isfinite(v) else None


def frame_objects(ev: ScenarioEvaluator, spec: MethodSpec, k: int
                  ) -> tuple[dict[Any, np.ndarray], dict[Any, np.ndarray]] | None:
    """(truth objects, hypotheses) of ``ev``'s last frame for one method (None: no detection).

    Point indices into the scan, in the live camera's view.
    """
    scan, keep, dets = ev.last_frame
    det = dets.get(spec.key)
    if det is None:
        return None
    view = ev.last_in_view
    truth = np.asarray(scan.changed, bool) & view
    inst = np.asarray(scan.instance)
    ids, counts = np.unique(inst[truth], return_counts=True)
    gt = {int(i): np.flatnonzero(truth & (inst == i)) for i, c in zip(ids, counts, strict=True)
          if c >= MIN_GT_POINTS}
    track_of = {k_.instance: k_.id for k_ in (det.tracks or []) if k_.instance >= 0}
    hyp = {}
    for i, ci in enumerate(det.instances):
        if det.tracks is not None and i not in track_of:
            continue  # a tracker reports its confirmed tracks only
        pts = keep[np.asarray(ci.points, np.int64)]
        pts = np.unique(pts[view[pts]])
        if len(pts):
            hyp[f"t{track_of[i]}" if i in track_of else f"f{k}.{i}"] = pts
    return gt, hyp


def evaluate_sequence(scenario_paths: Sequence[str | Path], *, seed: int | None = None,
                      cache_dir: str | Path | None = None, progress: bool = True,
                      methods: Sequence[MethodSpec] = SEQUENCE_METHODS) -> dict[str, Any]:
    """Score ``methods`` over each scenario's frame sequence (see the module).

    Returns ``{"methods": [{"key", "label", "mota", "motp", "idf1", "hota", "id_switches",
    "flicker", "iou", "precision", "recall", "frames"}], "scenarios": {name: frames},
    "settings": {...}}``.
    """
    scenarios = _load_scenarios(scenario_paths)
    scores = {m.key: SequenceScore() for m in methods}
    tallies = {m.key: MethodTally() for m in methods}
    per_scenario: dict[str, int] = {}
    failed: dict[str, dict[str, Any]] = {}
    t0 = time.perf_counter()
    with progress_bar(total=len(scenarios), unit="frame", desc="eval --sequence",
                      dynamic_ncols=True, disable=not progress) as bar:
        for sc in scenarios:
            teach, _ = load_or_teach(sc, cache_dir=cache_dir, progress=False)
            ev = ScenarioEvaluator(sc, teach, methods, seed=seed, skip=list(failed))
            frames = sequence_frames(ev)
            bar.total += len(frames) - 1
            bar.set_description(f"eval --sequence {sc.name}")
            for fr in frames:
                ev.run_frame(fr)
                for m in methods:
                    got = frame_objects(ev, m, fr.index)
                    if got is not None:
                        scores[m.key].add(sc.name, fr.index, *got)
                bar.update(1)
            for key, exc in ev.failures.items():
                failed.setdefault(key, exc.to_json())
            for m in methods:
                tallies[m.key].merge(ev.tallies[m.key])
            per_scenario[sc.name] = len(frames)
    rows = []
    for m in methods:
        full = tallies[m.key].row(m, "-")["full"]
        rows.append({"key": m.key, "label": m.label, **scores[m.key].summary(),
                     "iou": full["iou"], "precision": full["precision"],
                     "recall": full["recall"], "frames": len(scores[m.key].visible),
                     "failed": failed.get(m.key)})
    return {"methods": rows, "scenarios": per_scenario,
            "settings": {"frames": "one per perception period along the teach path; truth poses",
                         "match_iou": MATCH_IOU, "min_gt_points": MIN_GT_POINTS,
                         "seed": "scenario seed" if seed is None else seed,
                         "hota": hota_note(),
                         "wall_s": round(time.perf_counter() - t0, 1)},
            "failed": list(failed.values())}


def hota_note() -> str:
    """Where the HOTA column comes from (or why it is empty)."""
    try:
        import trackeval  # noqa: F401
    except ImportError:
        return ("not computed: trackeval is not installed (pip install --no-deps trackeval, then "
                "pip install pycocotools tabulate: its opencv-python requirement clashes with "
                "opencv-python-headless)")
    return "trackeval.metrics.HOTA, mean over its alpha thresholds, point-set IoU similarity"


def tracking_markdown(result: dict[str, Any]) -> str:
    """The rows of :func:`evaluate_sequence` as a markdown table."""
    def f(v: Any, pct: bool = False) -> str:
        if v is None:
            return "-"
        return f"{100 * v:.1f}" if pct else (str(v) if isinstance(v, int) else f"{v:.3f}")

    lines = ["| method | MOTA | MOTP | IDF1 | HOTA | ID sw. | flicker | IoU | P | R | frames |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["methods"]:
        lines.append(f"| {r['label']} (`{r['key']}`) | {f(r['mota'])} | {f(r['motp'])} | "
                     f"{f(r['idf1'])} | {f(r['hota'])} | {r['id_switches']} | "
                     f"{f(r['flicker'])} | {f(r['iou'])} | {f(r['precision'])} | "
                     f"{f(r['recall'])} | {r['frames']} |")
    return "\n".join(lines) + "\n"
