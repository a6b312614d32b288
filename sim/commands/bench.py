"""``lasersam bench TARGET [--json]``: speed benchmarks; each target lives with its package."""

from __future__ import annotations

import argparse
import importlib
import json

# target -> module with ``run_benchmark(args) -> dict``
TARGETS = {
    "lidar": "sim.bench.lidar",
    "perception": "lasersam.bench",
    "planner": "planner.bench",
    "env": "sim.bench.env",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("target", choices=sorted(TARGETS), help="what to benchmark")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed repetitions (default: per target)")
    p.add_argument("--seed", type=int, default=0, help="random seed")


def run(args: argparse.Namespace) -> int:
    """Run one benchmark and print its result."""
    result = importlib.import_module(TARGETS[args.target]).run_benchmark(args)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for k, v in result.items():
            print(f"{k:<{width}}  {v}")
    return 0
