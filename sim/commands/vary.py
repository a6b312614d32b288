"""``lasersam eval ... --vary AXIS=v1,v2``: the sensitivity-sweep options of ``eval``.

Kept out of :mod:`sim.commands.eval` so that the plain Table I path stays as it is; ``eval``
adds these arguments and hands over to :func:`run` when ``--vary`` or ``--vary-file`` is given.
"""

from __future__ import annotations

import argparse
import sys

from sim.experiments.sensitivity.axes import AXIS_HELP


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the sweep's arguments to ``eval``."""
    axes = "; ".join(f"{k}: {v}" for k, v in AXIS_HELP.items())
    p.add_argument(
        "--vary", action="append", default=[], metavar="AXIS=V1,V2,...",
        help="sensitivity sweep: run every method on the same frames at each value (several "
        f"--vary: every combination). Axes: {axes}. Writes OUT/points/, OUT/tables/, "
        "OUT/summary.md, OUT/sensitivity.json and OUT/curves*.png; a rerun skips finished points",
    )
    p.add_argument("--vary-file", default=None, metavar="TOML",
                   help="sweep file: one table [vary] of AXIS = [values] (with or without --vary)")
    p.add_argument("--workers", type=int, default=1,
                   help="with --vary: points run in parallel on this many workers (default 1: "
                   "in this process)")
    p.add_argument("--pose-oracle", action="store_true",
                   help="with --vary pose_error: tell LaserSAM the sigma of the pose error the "
                   "sweep injects (an oracle no robot has; its rows are labelled so). Default: "
                   "the detectors get the perturbed pose and nothing else, as in the loop")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="with --vary: where the points run (ray needs the ray extra)")
    p.add_argument("--ray-address", default=None,
                   help="with --vary --backend ray: the cluster to join (default: local Ray)")


def wants_sweep(args: argparse.Namespace) -> bool:
    """True when the command line asks for a sensitivity sweep."""
    return bool(args.vary) or args.vary_file is not None


def run(args: argparse.Namespace) -> int:
    """Run the sweep, write its outputs and print the summary table."""
    from lasersam.types import LaserSAMError
    from sim.cli import UsageError
    from sim.experiments.sensitivity import parse_vary, run_sensitivity
    from sim.experiments.sensitivity.axes import sweep_points
    from sim.experiments.sensitivity.report import format_summary, pool
    from sim.experiments.table1 import EvaluationError
    from sim.io.outdir import locked_dir

    if args.rerun is not None:
        raise UsageError("--rerun records single evaluations: leave it out with --vary")
    try:
        axes = parse_vary(args.vary, args.vary_file)
    except EvaluationError as exc:
        raise UsageError(str(exc)) from None
    with locked_dir(args.out, "--out"):
        try:
            outcome = run_sensitivity(
                args.scenarios, axes, args.out,
                frames_per_scenario=args.frames_per_scenario, seed=args.seed,
                clutter_filter=not args.no_clutter_filter, segmenter=args.segmenter,
                checkpoint=args.checkpoint, detectors=tuple(args.method),
                ablation=args.ablation, workers=args.workers, backend=args.backend,
                ray_address=args.ray_address, cache_dir=args.cache_dir,
                progress=not args.no_progress, detector_timeout_s=args.detector_timeout_s,
                pose_oracle=args.pose_oracle,
            )
        except EvaluationError as exc:
            raise UsageError(str(exc)) from None
        except LaserSAMError as exc:
            raise UsageError(" ".join(str(exc).split())) from None
    print(format_summary(pool(outcome.records, sweep_points(axes))))
    print(f"points: {len(outcome.ran)} run, {len(outcome.skipped)} already done, "
          f"{len(outcome.failed)} failed, in {outcome.wall_s:.1f} s", file=sys.stderr)
    for job, err in outcome.failed:
        print(f"failed: {job.scenario_name} {dict(job.point)}: {err}", file=sys.stderr)
    print(f"wrote {args.out}/summary.md, sensitivity.json, tables/ and curves*.png")
    return 1 if outcome.failed else 0
