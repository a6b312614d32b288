"""``lasersam sweep SCENARIO... --seeds A:B --workers N``: seeded episodes in parallel.

Results go to ``<out>/episodes/<scenario>/seed_<n>.json`` as each episode finishes; a rerun with
the same arguments runs only the missing episodes (resume after a crash or Ctrl-C). Each
episode jitters its changes from its seed (``jitter_m``) unless ``--no-jitter``; ``--jitter-m M``
jitters every change that has no ``jitter_m`` of its own within M m; ``--method SPEC``
drives every episode with that detector (:mod:`lasersam.detectors`). An episode whose detector
fails (raises, breaks the detector contract, runs past ``--detector-timeout-s`` on a frame, or
its factory or ``warm_up`` fails) is recorded as failed with its reason; the others go on, the
aggregate counts the failures per scenario, and the exit status is 1. The aggregate (the fraction
of seeds whose scenario's own ``[criteria]`` held, success rate, static changes avoided,
collisions per episode and by kind, false evasions and safety stops per km driven, perception
IoU, each with a 95% interval) is written to ``<out>/aggregate.json`` and printed. ``--out``
and ``--cache-dir`` are checked before any work and ``--out`` is locked (``<out>/.lock``) while
the sweep runs, so two sweeps never write one folder. Ctrl-C, SIGTERM or SIGHUP stop the
workers, keep the finished episodes and exit 130, 143 or 129. ``--junit-xml FILE`` writes a JUnit
report for CI dashboards, one test case per episode (:mod:`sim.experiments.sweep.junit`),
rewritten atomically after each episode and at the end.

``--vary SECTION.FIELD=V1,V2,...`` (repeatable: every combination) runs each scenario at each
point as its own row ``<name>@<field>=<value>`` (:mod:`sim.experiments.sweep.vary`) and writes
degradation curves: ``<out>/curves.md``, ``curves.png``, ``curves.json``
(:mod:`sim.experiments.sweep.curves`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.experiments.sweep import (
    DEFAULT_EPISODE_FN,
    SweepError,
    format_aggregate,
    make_jobs,
    parse_seeds,
    run_sweep,
)
from sim.experiments.sweep.curves import format_table, write_curves
from sim.experiments.sweep.vary import VaryError
from sim.experiments.sweep.vary import points as vary_points
from sim.io.outdir import locked_dir, prepare_dir
from sim.signals import Terminated
from sim.teach.cache import cache_root


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files or names")
    p.add_argument("--seeds", required=True, help="A:B runs seeds A..B-1; also N or a list 1,4,9")
    p.add_argument("--workers", type=int, default=1, help="episodes run at once (default 1)")
    p.add_argument("--out", default="sweep_out", help="output folder (default sweep_out)")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: local)")
    p.add_argument("--cache-dir", default=None, help="teach cache folder (default: runner's)")
    p.add_argument(
        "--keep-runs",
        action="store_true",
        help="also keep each episode's run folder (frames.jsonl, metrics.json) under OUT/runs",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-jitter", action="store_true",
                   help="place the changes exactly as written (ignore each change's jitter_m)")
    p.add_argument("--jitter-m", type=float, default=0.0, metavar="M",
                   help="randomise every change that has no jitter_m of its own uniformly "
                        "within M m, drawn from each episode's seed (0-10; default 0: as "
                        "written)")
    p.add_argument("--method", default=None, metavar="SPEC",
                   help="drive every episode with this detector instead of LaserSAM: an "
                        "entry-point name of the lasersam.detectors group (e.g. dufomap) or "
                        "package.module:factory, either with [key=value,...] options")
    p.add_argument("--detector-timeout-s", type=float, default=None, metavar="S",
                   help="stop waiting for a detector's frame after S seconds: the episode is "
                        "recorded as failed and the others go on (the stuck call is "
                        "abandoned in its worker, not killed; default: wait)")
    p.add_argument("--vary", action="append", default=[], metavar="SECTION.FIELD=V1,V2,...",
                   help="run each scenario with a field set to each value (repeatable: every "
                        "combination), e.g. weather.returns_per_scan=0,1000,3000; writes "
                        "curves.md/.png")
    p.add_argument("--junit-xml", type=Path, default=None, metavar="FILE",
                   help="also write a JUnit XML report: one test case per episode (classname "
                        "the scenario, name seed<n>), failing with the criteria that failed "
                        "or the episode's error; rewritten as the sweep goes")
    p.add_argument(
        "--episode-fn",
        default=DEFAULT_EPISODE_FN,
        help=argparse.SUPPRESS,  # 'module:function' with run_episode's signature (tests, tools)
    )


def run(args: argparse.Namespace) -> int:
    """Run the sweep; exit 0: every episode has a result, 1: some failed, 130/143/129: stopped."""
    from lasersam.detectors import DetectorSpecError
    from sim.cli import UsageError

    if args.detector_timeout_s is not None and not args.detector_timeout_s > 0:
        raise UsageError(f"--detector-timeout-s must be > 0, got {args.detector_timeout_s}")
    try:
        seeds = parse_seeds(args.seeds)
        args.vary_points = vary_points(args.vary)
        jobs = make_jobs(args.scenarios, seeds, jitter=not args.no_jitter,  # bad files fail
                         jitter_m=args.jitter_m, vary=args.vary_points)  # before --out exists
        if args.method is not None:  # so does a bad --method (workers resolve it again)
            from sim.experiments.sweep import episode_scenario
            from sim.robot.detectors import check_methods

            check_methods([args.method], episode_scenario(jobs[0]).perception)
    except (SweepError, VaryError, DetectorSpecError) as exc:
        raise UsageError(str(exc)) from None
    prepare_dir(cache_root(args.cache_dir), "--cache-dir")
    if args.junit_xml is not None:
        if args.junit_xml.is_dir():
            raise UsageError(f"--junit-xml {args.junit_xml}: is a folder, expected a file name")
        prepare_dir(args.junit_xml.parent, "--junit-xml")
    with locked_dir(args.out, "--out"):
        return _sweep(args, seeds)


def _sweep(args: argparse.Namespace, seeds: list[int]) -> int:
    from sim.cli import UsageError

    try:
        outcome = run_sweep(
            args.scenarios,
            seeds,
            args.out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            episode_fn=args.episode_fn,
            cache_dir=args.cache_dir,
            runs_dir=f"{args.out}/runs" if args.keep_runs else None,
            progress=not args.no_progress,
            prefetch_teach=args.episode_fn == DEFAULT_EPISODE_FN,
            jitter=not args.no_jitter,
            jitter_m=args.jitter_m,
            method=args.method,
            vary=args.vary_points,
            detector_timeout_s=args.detector_timeout_s,
            junit_xml=args.junit_xml,
        )
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:  # Ctrl-C, or sim.signals.Terminated (SIGTERM, SIGHUP)
        print(
            f"{exc if isinstance(exc, Terminated) else 'interrupted'}: finished episodes are "
            f"saved under {args.out}/episodes; rerun the same command to resume",
            file=sys.stderr,
        )
        return getattr(exc, "exit_code", 130)
    print(format_aggregate(outcome.aggregate))
    print(
        f"ran {len(outcome.ran)}, skipped {len(outcome.skipped)} already done, "
        f"failed {len(outcome.failed)} in {outcome.wall_s:.1f} s; "
        f"aggregate: {args.out}/aggregate.json"
        + (f"; JUnit report: {args.junit_xml}" if args.junit_xml is not None else "")
    )
    if args.vary:
        jobs = make_jobs(args.scenarios, seeds, jitter=not args.no_jitter,
                         jitter_m=args.jitter_m, vary=args.vary_points)
        print(format_table(write_curves(jobs, args.out)))
        print(f"curves: {args.out}/curves.md, curves.png")
    for job, err in outcome.failed:
        print(f"failed: {job.scenario_name} seed {job.seed}: {err}", file=sys.stderr)
    return 1 if outcome.failed else 0
