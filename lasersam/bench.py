"""``lasersam bench perception``: median per-stage times of one LaserSAM detection.

A deterministic synthetic forest (ground, trees, a wall, an enclosing ring so every ray
returns) is scanned by a 128 x 1024 LiDAR: the live scan has 131072 points, the map is the
teach scans accumulated and subsampled to 300000 points; the live scene holds 3 new objects.
The map index and culling grid are built once (a warm-up call, as in a repeat run that
reuses a submap), then ``repeats`` detections are timed (wall clock per stage, medians; plus
the median process CPU time per detection). A second detector with the visibility evidence
off (``visibility.enabled`` and ``visibility.removed`` false) runs interleaved with the first,
on the same frame, so that on a shared machine both see the same load: ``*_no_visibility``
figures and ``visibility_ms`` (median of the per-repeat differences; the visibility test's
cost). The prompts stage is also given in its parts: ``prompts_visibility_ms`` (the visibility
test), ``prompts_difference_ms`` (the 3D difference: its map lookups run on the worker thread
beside the visibility test, so this is what is left of them after it, plus the components) and
``prompts_points_ms`` (the prompt points). Pin to one core for the one-core figure:
``taskset -c 0 lasersam bench perception --json``.

With ``--segmenter mobile_sam`` (or ``mobile_sam_eager``) the default repeats drop to 3 and
the result adds ``baseline`` (the same stages with ``mobile_sam_eager``, segment_anything's
``SamPredictor`` in eager torch, measured in the same run) and ``levers``: the segment stage
(both views, the frame's prompts) of each speed switch of
:class:`lasersam.segmenters.mobile_sam.MobileSamOptions` alone and of the chosen defaults,
as a ratio to the eager baseline, with the mask IoU against the baseline's masks. All variants
are timed in interleaved rounds, so a shared machine's load shifts them alike; compare ratios.
With ``mobile_sam`` the result also has ``flops`` (GFLOP per frame, counted on the encoder,
the achieved GFLOP/s over the segment stage, and the nominal peak of the CPU's flags and clock:
:func:`lasersam.segmenters.mobile_sam.flops.frame_flops`) and ``map_reused``: the whole
frame with both views encoded against the frame with the map view's embedding reused
(``[perception] camera_at = "vertex"``: the map view is the same for every frame at a teach
vertex, so only the live view is encoded), in interleaved rounds on the same detector;
``--no-levers`` skips the eager baseline and the levers (minutes on a loaded 2-core CPU).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from lasersam.change import LaserSAM, mask_iou
from lasersam.config import LaserSAMConfig
from lasersam.detection import STAGES
from lasersam.metrics import pointwise_metrics
from lasersam.synthetic import (
    Box,
    Cylinder,
    camera_poses,
    forest_scene,
    perturb_pose,
    sensor_pose,
    teach_map,
)
from lasersam.types import T_cam_vehicle

LIVE_POINTS = 128 * 1024
MAP_POINTS = 300_000


def bench_scene(seed: int = 0) -> dict[str, Any]:
    """The benchmark's map, live scan, camera poses and ground truth (deterministic)."""
    rng = np.random.default_rng(seed)
    scene = forest_scene(rng, n_trees=40, ring_radius=60.0)
    teach = [sensor_pose(x, 0.0) for x in np.arange(-3.0, 14.0, 3.5)]
    map_cloud = teach_map(scene, teach, rng, max_points=MAP_POINTS)
    live_scene = scene.with_new(
        Box((9.0, -0.6, 0.0), (9.6, 0.4, 0.9), 200, 70.0),
        Cylinder(13.0, 1.2, 0.25, 1.8, 201, 50.0),
        Box((16.0, -3.0, 0.0), (16.5, -2.4, 0.7), 202, 90.0),
    )
    T_ws = sensor_pose(4.0, 0.0)
    live = live_scene.scan(perturb_pose(T_ws, rng, 0.02, 0.1), rng)
    T_cam_map, T_cam_live = camera_poses(T_ws, T_cam_vehicle())
    return {
        "map": map_cloud,
        "live": live,
        "T_cam_map": T_cam_map,
        "T_cam_live": T_cam_live,
        "truth": live_scene.changed_mask(live),
    }


SAM_REPEATS = 3
# the prompts stage's parts: the visibility test, the 3D difference (the map lookups, beside
# the visibility test on the worker thread, and the components), the prompt points
PROMPT_PARTS = ("prompts_visibility", "prompts_difference", "prompts_points")


def temporal_cost(scene: dict[str, Any], repeats: int, total_single_ms: float,
                  seed: int = 0) -> dict[str, Any]:
    """The temporal LaserSAM's cost on the bench scene, as a sequence of frames at 3 Hz.

    The scene's frame seen again and again (a robot standing before three new objects): three
    warm-up frames confirm their tracks, then ``repeats`` timed frames run with three track
    prompts each. ``tracking_ms``: the median of the temporal module's own work
    (``timings["track"]``: the tracks' prompts, duplicates, the tracker's update);
    ``temporal_overhead_ms``: its median frame less the single-frame one
    (``total_single_ms``, same run), track prompts' segmentation included.
    """
    from lasersam.temporal import TemporalLaserSAM

    det = TemporalLaserSAM(LaserSAMConfig(), period_s=1.0 / 3.0)
    args = (scene["map"], scene["live"], scene["T_cam_map"], scene["T_cam_live"])
    for _ in range(3):
        first = det.detect(*args)
    runs = [det.detect(*args) for _ in range(repeats)]
    total = float(np.median([r.timings["total"] for r in runs]))
    m = pointwise_metrics(runs[-1].changed, scene["truth"], runs[-1].in_view)
    return {
        "temporal_total_ms": round(total, 3),
        "tracking_ms": round(float(np.median([r.timings["track"] for r in runs])), 3),
        "temporal_overhead_ms": round(total - total_single_ms, 3),
        "temporal_track_prompts": int(runs[-1].track_prompts),
        "temporal_tracks": len(first.tracks or []),
        "temporal_point_iou": round(m["iou"], 4),
    }


def _detect_timings(
    det: LaserSAM, scene: dict[str, Any], repeats: int
) -> tuple[Any, list[dict[str, float]], list[float]]:
    """Warm-up detection, then ``repeats`` timed ones -> (first detection, timings, CPU ms)."""
    args = (scene["map"], scene["live"], scene["T_cam_map"], scene["T_cam_live"])
    first = det.detect(*args)
    runs, cpu = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        timings = det.detect(*args).timings
        cpu.append((time.process_time() - c0) * 1e3)
        parts = getattr(det, "prompt_parts", {})  # LaserSAM's prompts stage, in its parts
        runs.append({**timings, **{f"prompts_{k}": v for k, v in parts.items()}})
    return first, runs, cpu


def _stage_medians(runs: list[dict[str, float]], cpu: list[float]) -> dict[str, float]:
    med = {f"{k}_ms": round(float(np.median([r[k] for r in runs])), 2 if k == "self_check" else 1)
           for k in STAGES}
    for k in PROMPT_PARTS:  # where the prompts stage goes (when the detector reports it)
        if all(k in r for r in runs):
            med[f"{k}_ms"] = round(float(np.median([r[k] for r in runs])), 1)
    med["total_min_ms"] = round(float(min(r["total"] for r in runs)), 1)
    # CPU time of this process per detection: on a shared, oversubscribed machine the
    # wall-clock figures include waiting for a core
    med["total_cpu_ms"] = round(float(np.median(cpu)), 1)
    return med


def _no_content_cache(segmenter: Any) -> None:
    """Turn a MobileSAM segmenter's content cache off (the bench repeats the same views)."""
    opts = getattr(segmenter, "options", None)
    if opts is not None and hasattr(opts, "content_cache"):
        segmenter.options = opts.with_(content_cache=0)


def _map_reused(det: LaserSAM, scene: dict[str, Any], repeats: int) -> dict[str, Any]:
    """Per-frame medians [ms] with both views encoded and with the map embedding reused.

    The reuse goes through a ``map_key`` (the segmenter's content cache is off here; with the
    camera at the vertex the content cache finds the same map image, at one ~0.1 ms digest
    per view more). Interleaved rounds, so both see the same load.
    """
    args = (scene["map"], scene["live"], scene["T_cam_map"], scene["T_cam_live"])
    key = "bench-vertex"
    det.detect(*args, map_key=key)  # the map view's embedding, once per vertex
    both: list[dict[str, float]] = []
    reused: list[dict[str, float]] = []
    for _ in range(repeats):
        both.append(det.detect(*args).timings)
        reused.append(det.detect(*args, map_key=key).timings)

    def med(runs: list[dict[str, float]], stage: str) -> float:
        return round(float(np.median([r[stage] for r in runs])), 1)

    return {
        "total_ms_both_encoded": med(both, "total"),
        "segment_ms_both_encoded": med(both, "segment"),
        "total_ms": med(reused, "total"),
        "segment_ms": med(reused, "segment"),
        "ratio": round(med(reused, "total") / med(both, "total"), 3),
    }


def lever_variants(bf16: bool = True) -> dict[str, dict[str, Any]]:
    """MobileSAM speed switches measured against the eager baseline: name -> options.

    ``none`` is the fast segmenter with every switch off (the eager computation through this
    code); each ``+name`` turns one switch on; ``default`` is :class:`MobileSamOptions()`;
    ``default+map_cache`` adds a map embedding reused under one ``map_key`` (cache hit);
    ``default+int8`` adds the INT8 encoder, ``default_torch`` is the default without OpenVINO.
    ``bf16``: include the bfloat16 levers (False where the CPU has no bf16 hardware: there
    they are emulated, several times slower than eager, and never a default).
    """
    off = dict(batch_views=False, crop_padding=False, low_res_masks=False, bfloat16=False,
               decoder_bfloat16=False, channels_last=False, cache_size=0, input_long_side=1024,
               encoder="torch", decoder="torch", int8=False)
    variants = {
        "none": off,
        "+batch_views": {**off, "batch_views": True},
        "+low_res_masks": {**off, "low_res_masks": True},
        "+crop_padding": {**off, "crop_padding": True},
        "+bfloat16": {**off, "bfloat16": True},
        "+channels_last": {**off, "channels_last": True},
        "+one_thread": {**off, "threads": 1},
        "+input_long_side_512": {**off, "input_long_side": 512},
        "+openvino_encoder": {**off, "encoder": "openvino"},
        "+openvino_encoder_bf16": {**off, "encoder": "openvino", "bfloat16": True},
        "+openvino_encoder_int8": {**off, "encoder": "openvino", "int8": True},
        "+openvino_decoder": {**off, "decoder": "openvino"},
        "+openvino_decoder_bf16": {**off, "decoder": "openvino", "decoder_bfloat16": True},
        "default_torch": {"encoder": "torch", "decoder": "torch"},
        "default+int8": {"int8": True},
        "default": {},
        "default+map_cache": {"_map_key": "bench-vertex"},
    }
    if not bf16:
        variants = {k: v for k, v in variants.items() if "bf16" not in k and "bfloat16" not in k}
    return variants


def _lever_study(
    det: LaserSAM, first: Any, repeats: int, checkpoint: str | None
) -> dict[str, Any]:
    """Segment-stage time of each lever vs ``mobile_sam_eager``, interleaved rounds."""
    import torch

    from lasersam.segmenters import make_segmenter
    from lasersam.segmenters.mobile_sam import MobileSamOptions, MobileSamSegmenter
    from lasersam.segmenters.mobile_sam.cpu import has_bf16

    live, mview, prompts = first.live_view, first.map_view, first.prompts
    eager = make_segmenter("mobile_sam_eager", checkpoint=checkpoint)
    model = eager.model  # type: ignore[attr-defined]
    threads0 = torch.get_num_threads()
    split: dict[str, dict[str, float]] = {}  # variant -> encoder/decoder ms of its last call

    def eager_call() -> Any:
        t0 = time.perf_counter()
        eager.set_view(live)
        t1 = time.perf_counter()
        a = eager.predict(prompts)
        t2 = time.perf_counter()
        eager.set_view(mview)
        t3 = time.perf_counter()
        b = eager.predict(prompts)
        t4 = time.perf_counter()
        split["eager"] = {"encoder": (t1 - t0 + t3 - t2) * 1e3, "decoder": (t2 - t1 + t4 - t3)
                          * 1e3}
        return a, b

    calls: dict[str, Callable[[], Any]] = {"eager": eager_call}
    for name, opts in lever_variants(bf16=has_bf16()).items():
        o = {"content_cache": 0, **opts}  # the same views each round: no reuse by content
        key = o.pop("_map_key", None)
        threads = o.pop("threads", None)
        seg = MobileSamSegmenter(options=MobileSamOptions(**o), model=model)

        def call(seg: MobileSamSegmenter = seg, key: Any = key, threads: Any = threads,
                 name: str = name) -> Any:
            if threads:
                torch.set_num_threads(threads)
            try:
                return seg.segment_pair(live, mview, prompts, map_key=key)
            finally:
                torch.set_num_threads(threads0)
                split[name] = seg.last_ms

        calls[name] = call
    masks = {name: fn() for name, fn in calls.items()}  # warm-up (fills the map cache)
    wall: dict[str, list[float]] = {n: [] for n in calls}
    cpu: dict[str, list[float]] = {n: [] for n in calls}
    parts: dict[str, dict[str, list[float]]] = {n: {"encoder": [], "decoder": []} for n in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append((time.perf_counter() - t0) * 1e3)
            cpu[name].append((time.process_time() - c0) * 1e3)
            for part in ("encoder", "decoder"):
                parts[name][part].append(split[name][part])
    ref = np.concatenate(masks["eager"])
    base_ms = float(np.median(wall["eager"]))
    base_cpu = float(np.median(cpu["eager"]))
    out: dict[str, Any] = {}
    for name in calls:
        m = np.concatenate(masks[name])
        ious = [mask_iou(a, b) for a, b in zip(m, ref, strict=True)]
        ms, c = float(np.median(wall[name])), float(np.median(cpu[name]))
        out[name] = {
            "segment_ms": round(ms, 1),
            "encoder_ms": round(float(np.median(parts[name]["encoder"])), 1),
            "decoder_ms": round(float(np.median(parts[name]["decoder"])), 1),
            "ratio": round(ms / base_ms, 3),
            "cpu_ms": round(c, 1),
            "cpu_ratio": round(c / base_cpu, 3),
            "mask_iou_mean": round(float(np.mean(ious)), 4) if ious else None,
            "mask_iou_min": round(float(np.min(ious)), 4) if ious else None,
        }
    return out


def format_lever_table(result: dict[str, Any]) -> str:
    """The CPU (model, SIMD flags, bf16) and the lever table of a ``mobile_sam`` bench result.

    One row per variant: segment time [ms] (both views, the frame's prompts), its encoder and
    decoder parts, process CPU time, the ratio to eager, the mask IoU against eager's f32 masks.
    """
    cpu = result.get("cpu", {})
    lines = [f"CPU: {cpu.get('model', '?')}, {result.get('cpu_count')} cores, flags "
             f"{' '.join(cpu.get('flags', [])) or '-'}; bf16 hardware: "
             f"{'yes' if cpu.get('bf16') else 'no (bf16 levers not run, never a default)'}; "
             f"INT8 (VNNI) hardware: {'yes (INT8 on by default)' if cpu.get('int8') else 'no'}; "
             f"OpenVINO: {' '.join(cpu.get('openvino') or []) or '-'}"]
    fl = result.get("flops")
    if fl:
        def g(v: Any, unit: str) -> str:
            return "-" if v is None else f"{v:g} {unit}"

        lines.append(
            f"work: {fl['gflop_per_frame']:g} GFLOP per frame ({fl['images_per_frame']:g} "
            f"encoder passes at {fl['encoder_input'][0]} x {fl['encoder_input'][1]}, "
            f"{fl['encoder_gflop_per_image']:g} GFLOP each); achieved "
            f"{g(fl['achieved_gflops'], 'GFLOP/s')} over the segment stage; nominal peak "
            f"of {fl['cores']} cores at {g(fl['clock_ghz'], 'GHz')}: fp32 "
            f"{g(fl['peak_fp32_gflops'], 'GFLOP/s')}, bf16 {g(fl['peak_bf16_gflops'], 'GFLOP/s')}"
            f", int8 {g(fl['peak_int8_gops'], 'GOP/s')}")
    if not result.get("levers"):
        return "\n".join(lines)
    head = ("lever", "segment ms", "encoder", "decoder", "cpu ms", "x eager", "IoU mean",
            "IoU min")
    rows = [head]
    for name, r in result.get("levers", {}).items():
        rows.append((name, f"{r['segment_ms']}", f"{r['encoder_ms']}", f"{r['decoder_ms']}",
                     f"{r['cpu_ms']}", f"{r['ratio']:.3f}", f"{r['mask_iou_mean']}",
                     f"{r['mask_iou_min']}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    for r in rows:
        lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(r, widths, strict=True))))
    return "\n".join(lines)


def run_benchmark(
    *,
    repeats: int | None = None,
    seed: int = 0,
    segmenter: str = "geometric",
    checkpoint: str | None = None,
    levers: bool = True,
) -> dict[str, Any]:
    """Time LaserSAM on the bench scene; medians per stage [ms] and the point IoU.

    Args:
        repeats: timed detections (default 30; 3 for MobileSAM/SAM segmenters).
        seed: scene and noise seed.
        segmenter: registry name (``geometric``, ``mobile_sam``, ``sam_vit_b``, ...).
        checkpoint: checkpoint file for SAM segmenters (default: their own lookup).
        levers: for ``mobile_sam``: also measure the eager baseline and each speed switch.
    """
    sam_like = segmenter != "geometric"
    repeats = repeats or (SAM_REPEATS if sam_like else 30)
    checkpoint = checkpoint or os.environ.get("LASERSAM_SAM_CHECKPOINT")
    scene = bench_scene(seed)
    det = LaserSAM(LaserSAMConfig(segmenter=segmenter, checkpoint=checkpoint))
    t0 = time.perf_counter()
    _ = det.segmenter
    t_load = (time.perf_counter() - t0) * 1e3
    _no_content_cache(det.segmenter)  # every timed detection encodes its views
    encoded0 = getattr(det.segmenter, "encoded_images", None)
    first, runs, cpu = _detect_timings(det, scene, repeats)
    m = pointwise_metrics(first.changed, scene["truth"], first.in_view)
    result: dict[str, Any] = {
        "live_points": len(scene["live"]),
        "map_points": len(scene["map"]),
        **_stage_medians(runs, cpu),
        "first_call_ms": round(first.timings["total"], 1),
        # the first call builds the self-check's map target (once per map object)
        "self_check_map_ms": round(first.timings.get("self_check", 0.0)
                                   - float(np.median([r["self_check"] for r in runs])), 1),
        "self_check_applied": bool(first.alignment is not None and first.alignment.applied),
        "segmenter": segmenter,
        "repeats": repeats,
        "prompts": len(first.prompts),
        "instances": len(first.instances),
        "point_iou": round(m["iou"], 4),
    }
    if not sam_like:  # the visibility test's cost: the same detector without it, in this run
        cfg = det.config
        off = cfg.model_copy(update={"visibility": cfg.visibility.model_copy(
            update={"enabled": False, "removed": False})})
        first_off, runs_off, cpu_off = _detect_timings(LaserSAM(off), scene, repeats)
        m_off = pointwise_metrics(first_off.changed, scene["truth"], first_off.in_view)
        total = float(np.median([r["total"] for r in runs]))
        total_off = float(np.median([r["total"] for r in runs_off]))
        result.update(
            total_ms_no_visibility=round(total_off, 3),
            total_cpu_ms_no_visibility=round(float(np.median(cpu_off)), 3),
            visibility_ms=round(total - total_off, 3),
            visibility_cpu_ms=round(float(np.median(cpu)) - float(np.median(cpu_off)), 3),
            point_iou_no_visibility=round(m_off["iou"], 4),
        )
        result.update(temporal_cost(scene, repeats, total, seed))
    if sam_like:
        import torch

        from lasersam.segmenters.mobile_sam.cpu import cpu_info

        result["cpu"] = dict(cpu_info())
        result["load_ms"] = round(t_load, 1)
        result["torch_threads"] = torch.get_num_threads()
        result["cpu_count"] = os.cpu_count()
    if segmenter == "mobile_sam":
        from lasersam.segmenters.mobile_sam.flops import frame_flops

        encoded = det.segmenter.encoded_images - (encoded0 or 0)
        result["flops"] = frame_flops(det.segmenter, first.live_view.rgb.shape[:2],
                                      encoded / (repeats + 1), result["segment_ms"],
                                      result["cpu"]["flags"])
        result["map_reused"] = _map_reused(det, scene, repeats)
    if segmenter == "mobile_sam" and levers:
        base = LaserSAM(LaserSAMConfig(segmenter="mobile_sam_eager", checkpoint=checkpoint))
        b_first, b_runs, b_cpu = _detect_timings(base, scene, repeats)
        bm = pointwise_metrics(b_first.changed, scene["truth"], b_first.in_view)
        result["baseline"] = {"segmenter": "mobile_sam_eager", **_stage_medians(b_runs, b_cpu),
                              "point_iou": round(bm["iou"], 4)}
        result["speedup_total"] = round(result["baseline"]["total_ms"] / result["total_ms"], 2)
        result["levers"] = _lever_study(det, first, repeats, checkpoint)
    return result
