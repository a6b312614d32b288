"""``lasersam eval SCENARIO... --out DIR``: open-loop Table I of the four change detectors.

``--sequence``: scored over time instead (:mod:`sim.experiments.table1.sequence`: consecutive
frames at the perception rate, the single-frame and the temporal LaserSAM-3D rows, CLEAR MOT,
IDF1, identity switches, flicker): ``DIR/tracking.json`` and ``DIR/tracking.md``.

Runs the pixel-difference baseline, LaserSAM with pixel-difference prompts, the 3D-difference
baseline and LaserSAM with 3D prompts on the same repeat frames of each scenario, and writes
``DIR/table.md`` and ``DIR/table.json`` with the paper's Table I figures beside ours.
``--segmenter mobile_sam`` (or ``sam_vit_b --checkpoint PATH``) adds the two LaserSAM rows with
that segmenter; ``--method SPEC`` adds a row for a detector from an entry point or
``package.module:factory`` (:mod:`lasersam.detectors`). ``--out``, ``--cache-dir`` and
``--method`` are checked before any work, and ``--out`` is locked (``DIR/.lock``) while the
evaluation runs. A detector that fails during the evaluation (its factory or ``warm_up`` for a
scenario's teach; its ``detect`` raises, breaks the detector contract or runs past
``--detector-timeout-s``) fails its row alone: the row is marked failed with its reason in
``table.md`` and ``table.json``, every other row is computed and written, one line per failure
goes to stderr and the exit status is 1.
"""

from __future__ import annotations

import argparse
import os
import sys

from sim.commands import vary
from sim.config import load_scenario
from sim.experiments.table1 import (
    DEFAULT_FRAMES_PER_SCENARIO,
    EvaluationError,
    evaluate,
    frames_note,
)
from sim.io.outdir import locked_dir, prepare_dir
from sim.scenarios import find_scenario
from sim.teach.cache import cache_root


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files or names")
    p.add_argument("--out", default="eval_out", help="output folder (default eval_out)")
    p.add_argument(
        "--frames-per-scenario",
        type=int,
        default=DEFAULT_FRAMES_PER_SCENARIO,
        help=f"frames evenly spaced along each teach path (default {DEFAULT_FRAMES_PER_SCENARIO}"
        "; 0 = every LiDAR period of the repeat)",
    )
    p.add_argument("--segmenter", default=None,
                   help="add LaserSAM rows with this segmenter (e.g. mobile_sam, sam_vit_b)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint file for --segmenter (mobile_sam: found without it)")
    p.add_argument("--seed", type=int, default=None, help="LiDAR noise seed (default: scenario)")
    p.add_argument("--cache-dir", default=None, help="teach cache folder (default: runner's)")
    p.add_argument(
        "--teach-workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes that teach uncached scenarios first (default: CPU count)",
    )
    p.add_argument(
        "--no-clutter-filter",
        action="store_true",
        help="give detectors the returns the [declutter] pre-filter (snow, rain) drops in "
             "the loop",
    )
    p.add_argument("--method", action="append", default=[], metavar="SPEC",
                   help="add a row for this detector: an entry-point name of the "
                        "lasersam.detectors group (e.g. dufomap), package.module:factory, "
                        "either with [key=value,...] options; repeatable")
    p.add_argument("--ablation", action="store_true",
                   help="add the ablation rows of LaserSAM-3D (masks cut to the evidence / only "
                        "large masks cut / not cut, x visibility on / off) for geometric and "
                        "--segmenter")
    p.add_argument("--camera-at", choices=("live", "vertex"), default=None,
                   help="where the virtual camera sits, for every scenario: at the live sensor "
                        "pose or at the nearest teach vertex's taught sensor pose (one map view "
                        "per vertex); default: each scenario's [perception] camera_at (live)")
    p.add_argument("--detector-timeout-s", type=float, default=None, metavar="S",
                   help="stop waiting for a detector's frame after S seconds: its row is "
                        "marked failed and the others go on (the stuck call is abandoned, "
                        "not killed; default: wait)")
    p.add_argument("--sequence", action="store_true",
                   help="score over time instead: consecutive frames at the perception rate, "
                        "single-frame and temporal LaserSAM-3D, CLEAR MOT / IDF1 / ID "
                        "switches / flicker (DIR/tracking.json, DIR/tracking.md)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--rerun", default=None, metavar="PATH",
                   help="write a Rerun recording (.rrd) of every frame; needs the rerun extra")
    vary.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    """Evaluate, write the tables and print the pooled table."""
    from lasersam.types import LaserSAMError
    from sim.cli import UsageError
    from sim.experiments.paper_table import format_rows_markdown, write_tables
    from sim.robot.detectors import check_methods

    if args.teach_workers < 1:
        raise UsageError(f"--teach-workers must be >= 1, got {args.teach_workers}")
    if args.detector_timeout_s is not None and not args.detector_timeout_s > 0:
        raise UsageError(f"--detector-timeout-s must be > 0, got {args.detector_timeout_s}")
    if args.checkpoint is not None and args.segmenter is None:
        raise UsageError("--checkpoint needs --segmenter (e.g. --segmenter sam_vit_b)")
    if args.rerun is not None and not vary.wants_sweep(args):  # before any work, as the hint
        from sim.viz.rerun_log import RerunUnavailable, require_rerun

        try:
            require_rerun()
        except RerunUnavailable as exc:
            raise UsageError(str(exc)) from None
    scenarios = [load_scenario(find_scenario(path))  # bad files fail before --out is created
                 for path in args.scenarios]
    try:  # a bad --method fails before any work too
        check_methods(args.method, scenarios[0].perception, args.seed or 0)
    except LaserSAMError as exc:
        raise UsageError(str(exc)) from None
    prepare_dir(cache_root(args.cache_dir), "--cache-dir")
    if vary.wants_sweep(args):  # a sensitivity sweep (sim.commands.vary)
        if args.camera_at is not None:
            raise UsageError("--camera-at is not used by a sweep (--vary); set [perception] "
                             "camera_at in the scenario instead")
        return vary.run(args)
    if args.sequence:
        return _run_sequence(args)
    hook = None
    if args.rerun is not None:
        from sim.viz.rerun_log import RerunEvalLogger

        hook = RerunEvalLogger(args.rerun)
    with locked_dir(args.out, "--out"):
        try:
            result = evaluate(
                args.scenarios,
                frames_per_scenario=args.frames_per_scenario,
                segmenter=args.segmenter,
                checkpoint=args.checkpoint,
                seed=args.seed,
                cache_dir=args.cache_dir,
                progress=not args.no_progress,
                teach_workers=args.teach_workers,
                clutter_filter=not args.no_clutter_filter,
                frame_hook=hook,
                detectors=args.method,
                ablation=args.ablation,
                camera_at=args.camera_at,
                detector_timeout_s=args.detector_timeout_s,
            )
        except EvaluationError as exc:
            raise UsageError(str(exc)) from None
        except LaserSAMError as exc:  # unknown segmenter, missing or bad checkpoint
            raise UsageError(" ".join(str(exc).split())) from None
        if hook is not None:
            hook.close()
            print(f"wrote {args.rerun}", file=sys.stderr)
        md, js = write_tables(result, args.out)
    print(format_rows_markdown(result["rows"]))
    print(
        f"{frames_note(args.frames_per_scenario)}; {result['frames']} frames from "
        f"{len(result['scenarios'])} scenario(s) in {result['settings']['wall_s']} s",
        file=sys.stderr,
    )
    print(f"wrote {md} and {js}")
    for failure in result["failed"]:
        print(f"failed: {failure['reason']}", file=sys.stderr)
    return 1 if result["failed"] else 0


def _run_sequence(args: argparse.Namespace) -> int:
    """``--sequence``: :func:`sim.experiments.table1.sequence.evaluate_sequence`."""
    from sim.cli import UsageError
    from sim.experiments.table1.sequence import evaluate_sequence, tracking_markdown
    from sim.io.results import write_json_atomic, write_text_atomic

    if args.method or args.segmenter or args.ablation or args.rerun:
        raise UsageError("--sequence scores its two rows only (no --method, --segmenter, "
                         "--ablation, --rerun)")
    with locked_dir(args.out, "--out") as out:
        try:
            result = evaluate_sequence(args.scenarios, seed=args.seed, cache_dir=args.cache_dir,
                                       progress=not args.no_progress)
        except EvaluationError as exc:
            raise UsageError(str(exc)) from None
        js = write_json_atomic(out / "tracking.json", result)
        md = write_text_atomic(out / "tracking.md", tracking_markdown(result))
    print(tracking_markdown(result), end="")
    print(f"wrote {md} and {js}")
    for failure in result["failed"]:
        print(f"failed: {failure['reason']}", file=sys.stderr)
    return 1 if result["failed"] else 0
