"""``lasersam bench TARGET [--json]``: speed benchmarks; each target lives with its package."""

from __future__ import annotations

import argparse
import importlib
import json

# target -> module with ``run_benchmark(args) -> dict`` (perception: typed keyword arguments)
TARGETS = {
    "lidar": "sim.bench_lidar",
    "perception": "lasersam.bench",
    "planner": "planner.bench",
    "env": "sim.bench_env",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("target", choices=sorted(TARGETS), help="what to benchmark")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed repetitions (default: per target)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--segmenter", default="geometric",
                   help="perception: segmenter (geometric, mobile_sam, sam_vit_b, ...); "
                   "mobile_sam also times the eager baseline and each speed lever")
    p.add_argument("--checkpoint", default=None, help="perception: SAM checkpoint file")


def run(args: argparse.Namespace) -> int:
    """Run one benchmark and print its result."""
    from lasersam.types import LaserSAMError
    from sim.cli import UsageError

    module = importlib.import_module(TARGETS[args.target])
    if args.target == "perception":
        try:
            result = module.run_benchmark(repeats=args.repeats, seed=args.seed,
                                          segmenter=args.segmenter, checkpoint=args.checkpoint)
        except (LaserSAMError, ValueError) as exc:  # unknown segmenter, no torch/checkpoint
            msg = exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)
            raise UsageError(" ".join(msg.split())) from None
    elif args.segmenter != "geometric" or args.checkpoint:
        raise UsageError("--segmenter/--checkpoint apply to the perception target only")
    else:
        result = module.run_benchmark(args)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for k, v in result.items():
            print(f"{k:<{width}}  {v}")
    return 0
