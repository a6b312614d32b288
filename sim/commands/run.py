"""``lasersam run [SCENARIO]``: teach (cached) and repeat one scenario in closed loop.

Writes into ``--out`` (default ``runs/<scenario>-seed<N>``): ``config.json`` (the resolved
scenario), ``frames.jsonl``, ``metrics.json``, ``trajectory.png`` and ``panels/*.png``, and prints
a summary table and whether the scenario's ``[criteria]`` held (the exit status is 0 either
way). Each change moves within its ``jitter_m`` from the seed unless ``--no-jitter``;
``--method SPEC`` drives with another detector (:mod:`lasersam.detectors`). Bad input
exits with status 2 and one line, checked before the teach starts: a malformed scenario, an
unknown segmenter or ``--method``, a missing checkpoint, an ``--out`` or ``--cache-dir`` that
cannot be used, or an ``--out`` another run is writing (``<out>/.lock``). Ctrl-C, SIGTERM
and SIGHUP leave readable partial files (``metrics.json`` with ``complete: false`` and
``end_reason`` ``"interrupted"`` or ``"terminated"``) and exit with status 130, 143 or 129. A
detector that fails during the run (raises, breaks the detector contract, or its factory or
``warm_up`` fails for the teach) ends the episode with ``end_reason`` ``"detector_error"``: the
files are whole (``metrics.json`` ``complete: true`` up to that frame, with the method and the
message), one line on stderr names the method, the frame and the field, and the exit status
is 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.cli import UsageError
from sim.config import Scenario, load_scenario
from sim.io.outdir import locked_dir, prepare_dir
from sim.teach.cache import cache_root


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario file or name in scenarios/ (default: the default scenario)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--seed", type=int, default=None, help="seed (default: the scenario's)")
    p.add_argument("--segmenter", default=None,
                   help="segmenter name (geometric, mobile_sam, sam_vit_b, ...)")
    p.add_argument("--checkpoint", default=None,
                   help="SAM checkpoint file (mobile_sam: found in the installed package)")
    p.add_argument("--prompts", choices=("3d", "pixel"), default=None, help="prompt kind")
    p.add_argument("--camera-at", choices=("live", "vertex"), default=None,
                   help="virtual camera at the live sensor pose or at the nearest teach "
                        "vertex's taught sensor pose (default: [perception] camera_at, live)")
    p.add_argument("--method", default=None, metavar="SPEC",
                   help="drive with this detector instead of LaserSAM: an entry-point name of "
                        "the lasersam.detectors group (e.g. dufomap) or package.module:factory"
                        ", either with [key=value,...] options")
    p.add_argument("--perception-worker", action=argparse.BooleanOptionalAction, default=None,
                   help="run the detector on a worker thread beside the loop, or not "
                        "(default: the scenario's repeat.perception_worker, \"auto\": on for "
                        "a segmenter other than geometric)")
    p.add_argument("--localization", default=None,
                   choices=("icp", "truth", "truth_noisy", "kiss_icp", "genz_icp"),
                   help="localization mode")
    p.add_argument("--cache-dir", "--cache", dest="cache", type=Path, default=None,
                   help="teach cache folder (default $LASERSAM_CACHE or ./.lasersam_cache)")
    p.add_argument("--no-panels", action="store_true", help="skip the frame panel figures")
    p.add_argument("--record-scans", action="store_true",
                   help="save every scan with its labels to scans.npz (for lasersam export)")
    p.add_argument("--rerun", type=Path, default=None, metavar="PATH",
                   help="write a Rerun recording (.rrd); needs the rerun extra")
    p.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                   help="no progress bar")
    p.add_argument("--no-jitter", action="store_true",
                   help="place the changes exactly as written (ignore each change's jitter_m)")


def resolve(args: argparse.Namespace) -> Scenario:
    """Load the scenario and apply the command-line overrides."""
    from sim.scenarios import DEFAULT_SCENARIO, find_scenario

    sc = load_scenario(find_scenario(args.scenario or DEFAULT_SCENARIO))
    perception = {k: v for k, v in (("segmenter", args.segmenter), ("checkpoint", args.checkpoint),
                                    ("prompts", args.prompts), ("camera_at", args.camera_at))
                  if v is not None}
    if perception:
        sc = sc.model_copy(update={"perception": sc.perception.model_copy(update=perception)})
    if args.perception_worker is not None:
        rep = sc.repeat.model_copy(update={"perception_worker": bool(args.perception_worker)})
        sc = sc.model_copy(update={"repeat": rep})
    if args.localization is not None:
        loc = sc.localization.model_copy(update={"mode": args.localization})
        sc = sc.model_copy(update={"localization": loc})
    if args.seed is not None:
        if args.seed < 0:
            raise UsageError(f"--seed must be >= 0, got {args.seed}")
        sc = sc.model_copy(update={"seed": args.seed})
    return sc


def summary_table(m: dict) -> str:
    """The run's summary as an aligned two-column table."""
    def f(v: object, nd: int = 3) -> str:
        return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))

    p, c, t = m["perception"], m["perception"]["corridor"], m["timing_ms"]
    rows = [
        ("scenario", m["scenario"]), ("seed", m["seed"]), ("end reason", m["end_reason"]),
        ("success", m["success"]), ("reached goal", m["reached_goal"]),
        ("collisions", m["collisions"]),
        ("changes avoided", f"{m['changes']['avoided']} / {m['changes']['total']}"),
        ("min clearance [m]", f(m["min_clearance_m"], 2)),
        ("max lateral dev. [m]", f(m["max_lateral_deviation_m"], 2)),
        ("false evasions", m["false_evasions"]), ("stops", m["stops"]),
        ("perception frames", p["frames"]),
        ("IoU / P / R", f"{f(p['iou'])} / {f(p['precision'])} / {f(p['recall'])}"),
        ("corridor IoU / P / R", f"{f(c['iou'])} / {f(c['precision'])} / {f(c['recall'])}"),
        ("timing [ms] lidar/loc/perc/plan",
         " / ".join(f(t.get(k), 1) for k in ("lidar", "localization", "perception", "planner"))),
        ("sim time [s]", f(m["sim_time_s"], 1)), ("realtime factor", f(m["realtime_factor"], 2)),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def criteria_verdict(metrics: dict, sc: Scenario) -> str:
    """``criteria: held`` or ``criteria: FAILED`` and one indented line per failure."""
    from sim.loop.criteria import check_criteria, verdict_text

    return verdict_text(check_criteria(metrics, sc.criteria), sc.name)


def run(args: argparse.Namespace) -> int:
    """Run one episode; 0 on success of the run itself (the metrics say how it went)."""
    from sim.loop.runner import run_episode
    from sim.loop.session import EpisodeError

    if args.rerun is not None:  # fails before any work without the extra
        from sim.viz.rerun_log import RerunLogger, RerunUnavailable, require_rerun

        try:
            require_rerun()
        except RerunUnavailable as exc:
            raise UsageError(str(exc)) from None
    sc = resolve(args)
    if args.method is not None:  # a bad method fails before any work
        from lasersam.detectors import DetectorSpecError
        from sim.robot.detectors import check_methods

        try:
            check_methods([args.method], sc.perception, sc.seed)
        except DetectorSpecError as exc:
            raise UsageError(str(exc)) from None
    out = args.out if args.out is not None else Path("runs") / f"{sc.name}-seed{sc.seed}"
    prepare_dir(cache_root(args.cache), "--cache-dir")
    with locked_dir(out, "--out"):
        detector = (f"method {args.method}" if args.method is not None
                    else f"segmenter {sc.perception.segmenter}")
        print(f"lasersam run: {sc.name} (seed {sc.seed}, {detector}, "
              f"localization {sc.localization.mode}) -> {out}", flush=True)
        observers = [] if args.rerun is None else [RerunLogger(args.rerun)]
        if args.record_scans:
            from sim.io.scan_record import ScanRecorder

            observers.append(ScanRecorder(out))
        try:
            metrics = run_episode(sc, out_dir=out, progress=not args.quiet,
                                  frame_panels=not args.no_panels, cache_dir=args.cache,
                                  observers=observers, jitter=not args.no_jitter,
                                  method=args.method)
        except EpisodeError as exc:
            raise UsageError(str(exc)) from None
    print(summary_table(metrics))
    failure = metrics.get("detector_error")
    if failure is not None:  # the detector failed: one line, exit 1
        print(f"{failure['reason']} (end_reason detector_error; wrote {out}/metrics.json, "
              "frames.jsonl)", file=sys.stderr)
        return 1
    print(criteria_verdict(metrics, sc))
    print(f"wrote {out}/metrics.json, frames.jsonl, trajectory.png"
          + (", scans.npz" if args.record_scans else "")
          + (f" and {args.rerun}" if args.rerun is not None else ""), file=sys.stderr)
    return 0
