"""``lasersam bench TARGET [--json] [--json-out FILE]``: speed benchmarks, rated against targets.

Targets: the benchmarks of :data:`sim.bench.suite.BENCHMARKS` (lidar, perception, planner, env,
sweep, memory, tracking, declutter, localization), ``scale`` (:mod:`sim.bench.scale`: seeded
routes of 100 m and 1 km, or ``--km`` / ``--lengths-m``; too long for ``all``), or ``all``:
every one of :data:`~sim.bench.suite.BENCHMARKS` with light repeats
(:data:`sim.bench.suite.ALL_REPEATS`, budgeted to 5 minutes on 2 quiet cores; ``--repeats N``
for N of each), one table of figure, measured, target, met, then each benchmark's wall time.
``--json-out FILE`` (all) rewrites FILE atomically after each benchmark, so a stopped run keeps
what it measured. The targets are :data:`sim.bench.targets.TARGETS`. Exit status 1 when a
benchmark's results are wrong (it raised, a sweep's episodes failed or its runs disagree), not
when a speed target is missed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from sim.bench import suite
from sim.bench.targets import format_target_table, target_rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.epilog = ("all: every benchmark, light (budgeted to 5 minutes on 2 quiet cores: 15 memory "
                "episodes with the growth over 50 projected from their trend, 4 sweep episodes, "
                "3 localization scans per scenario, geometric perception; MobileSAM only with "
                "--segmenter mobile_sam), then each benchmark's wall time and the load average. "
                "A benchmark that raises is reported and the others still run. Each kind of "
                "warning is printed once, with its count, at the end.")
    p.add_argument("target", choices=[*suite.BENCHMARKS, *suite.LONG_BENCHMARKS, "all"],
                   help="what to benchmark (all: every one but scale, light)")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument("--json-out", default=None, metavar="FILE",
                   help="all only: write the JSON to FILE, rewritten after each benchmark "
                        "(complete: false until the last one ran)")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed repetitions (default: per target; for all: light ones, e.g. "
                        "15 memory episodes and 4 sweep episodes; N: N of every benchmark)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--scenario", default=None,
                   help="sweep (and all) only: scenario of the sweep (default cones_lot)")
    p.add_argument("--ray", action="store_true",
                   help="sweep (and all) only: also check the Ray backend")
    p.add_argument("--segmenter", default="geometric",
                   help="perception (and all) only: segmenter (geometric, mobile_sam, "
                        "sam_vit_b, ...); mobile_sam also times the eager baseline and each speed "
                        "lever (all runs geometric unless told)")
    p.add_argument("--checkpoint", default=None,
                   help="perception (and all) only: SAM checkpoint file")
    p.add_argument("--km", default=None, metavar="KM[,KM...]",
                   help="scale only: route lengths in km (e.g. 10; with --lengths-m: both)")
    p.add_argument("--lengths-m", default=None, metavar="M[,M...]",
                   help="scale only: route lengths in m (default 100,1000)")
    p.add_argument("--kinds", default=None, metavar="KIND[,KIND]",
                   help="scale only: route kinds, forest and/or lot (default both)")
    p.add_argument("--record-quantum-m", type=float, default=None, metavar="M",
                   help="scale only: the routes' [teach] record_quantum_m (default 0: exact "
                   "records; 0.02: the compact ones, ~1/4 of the size)")
    p.add_argument("--no-levers", action="store_true",
                   help="perception (or all) with mobile_sam only: skip the eager baseline and "
                        "the lever table (keeps the frame with the map embedding reused)")


def _options(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The flags as keyword arguments of each benchmark's ``run_benchmark``, by benchmark."""
    from sim.cli import UsageError  # sim.cli imports this module

    if args.repeats is not None and args.repeats < 1:
        raise UsageError(f"--repeats must be >= 1, got {args.repeats}")
    target = args.target
    out: dict[str, dict[str, Any]] = {}
    if target not in ("perception", "all") and (args.segmenter != "geometric" or args.checkpoint):
        raise UsageError("--segmenter/--checkpoint apply to the perception target (or all) only")
    if target not in ("sweep", "all") and (args.scenario is not None or args.ray):
        raise UsageError("--scenario and --ray apply to the sweep target (or all) only")
    if args.no_levers and (target not in ("perception", "all") or args.segmenter != "mobile_sam"):
        raise UsageError("--no-levers applies to the perception target (or all) with "
                         "--segmenter mobile_sam only")
    scale_flags = [f for f, v in (("--km", args.km), ("--lengths-m", args.lengths_m),
                                  ("--kinds", args.kinds),
                                  ("--record-quantum-m", args.record_quantum_m))
                   if v is not None]
    if scale_flags and target != "scale":
        verb = "apply" if len(scale_flags) > 1 else "applies"
        raise UsageError(f"{', '.join(scale_flags)} {verb} to the scale target only")
    if args.json_out is not None and target != "all":
        raise UsageError("--json-out applies to all only (one target: --json > FILE)")
    if target == "scale":
        if args.repeats is not None:
            raise UsageError("--repeats does not apply to scale (one episode per route)")
        out["scale"] = _scale_options(args)
        return out
    if target in ("sweep", "all") and (args.scenario is not None or args.ray or target == "sweep"):
        out["sweep"] = {"scenario": args.scenario, "ray": args.ray}
    if target == "perception" or (target == "all" and args.segmenter != "geometric"):
        out["perception"] = {"segmenter": args.segmenter, "checkpoint": args.checkpoint,
                             **({"levers": False} if args.no_levers else {})}
    return out


def _numbers(flag: str, text: str, scale: float) -> list[float]:
    """``--km`` / ``--lengths-m``: comma-separated positive numbers, times ``scale`` [m]."""
    from sim.cli import UsageError  # sim.cli imports this module

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected comma-separated numbers") from None
    if not values or any(not math.isfinite(v) or v <= 0 for v in values):
        raise UsageError(f"{flag} {text!r}: lengths must be positive numbers")
    return [v * scale for v in values]


def _scale_options(args: argparse.Namespace) -> dict[str, Any]:
    """The scale benchmark's lengths and kinds from the flags, checked (UsageError)."""
    from sim.bench.scale import check_lengths
    from sim.bench.scale_routes import KINDS
    from sim.cli import UsageError  # sim.cli imports this module

    lengths: list[float] = []
    if args.km is not None:
        lengths += _numbers("--km", args.km, 1000.0)
    if args.lengths_m is not None:
        lengths += _numbers("--lengths-m", args.lengths_m, 1.0)
    opts: dict[str, Any] = {}
    if lengths:
        try:
            opts["lengths_m"] = check_lengths(lengths)
        except ValueError as exc:
            raise UsageError(f"--km/--lengths-m: {exc}") from None
    if args.kinds is not None:
        kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
        bad = [k for k in kinds if k not in KINDS]
        if bad or not kinds:
            raise UsageError(f"--kinds {args.kinds!r}: each must be one of {', '.join(KINDS)}")
        opts["kinds"] = kinds
    if args.record_quantum_m is not None:
        q = args.record_quantum_m
        if not (math.isfinite(q) and 0.0 <= q <= 0.05):
            raise UsageError(f"--record-quantum-m {q!r}: expected a number in [0, 0.05] m")
        opts["record_quantum_m"] = q
    opts["progress"] = lambda line: print(line, file=sys.stderr, flush=True)
    return opts


def _json_out(path: str) -> Path:
    """``--json-out FILE``, checked before any work: its folder made and writable."""
    from sim.io.outdir import OutputPathError, prepare_dir

    file = Path(path)
    if file.is_dir():
        raise OutputPathError(f"--json-out {file}: is a folder, not a file")
    prepare_dir(file.parent if str(file.parent) else Path("."), "--json-out")
    return file


def _run_all(args: argparse.Namespace, options: dict[str, dict[str, Any]]) -> int:
    """``bench all``: every benchmark, the target table and the wall times."""
    json_out = _json_out(args.json_out) if args.json_out is not None else None
    out = suite.run_all(repeats=args.repeats, seed=args.seed, options=options, json_out=json_out,
                        progress=lambda name: print(f"bench {name} ...", file=sys.stderr,
                                                    flush=True),
                        done=lambda name, s: print(f"bench {name}: {s:.1f} s", file=sys.stderr,
                                                   flush=True))
    if args.json:
        print(json.dumps(out))
    else:
        print(format_target_table(out["targets"]))
        print("\n" + suite.format_wall_table(out))
    problems = suite.broken(out["results"], out["errors"])
    for line in problems:
        print(line, file=sys.stderr)
    return 1 if problems else 0


def run(args: argparse.Namespace) -> int:
    """Run one benchmark (or all) and print its figures and targets."""
    options = _options(args)
    if args.target == "all":
        return _run_all(args, options)
    try:
        result = suite.runner(args.target)(repeats=args.repeats, seed=args.seed,
                                           **options.get(args.target, {}))
    except ValueError as exc:  # unknown segmenter, no torch or checkpoint (LaserSAMError)
        from sim.cli import UsageError  # sim.cli imports this module

        msg = exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)
        raise UsageError(" ".join(msg.split())) from None
    results = {args.target: result}
    rows = target_rows(results)
    if args.json:
        print(json.dumps({**result, "targets": rows}))
    else:
        width = max(len(k) for k in result)
        for k, v in result.items():
            if k != "runs":  # scale: its routes as a table below
                print(f"{k:<{width}}  {v}")
        if "runs" in result:
            from sim.bench.scale import format_runs_table

            print("\n" + format_runs_table(result["runs"]))
        if "levers" in result or "flops" in result:  # mobile_sam: the CPU, its work, levers
            from lasersam.bench import format_lever_table

            print("\n" + format_lever_table(result))
        if rows:
            print("\n" + format_target_table(rows))
    problems = suite.broken(results)
    for line in problems:
        print(line, file=sys.stderr)
    return 1 if problems else 0
