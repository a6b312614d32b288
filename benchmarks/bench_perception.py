"""Perception speed benchmark: ``python benchmarks/bench_perception.py [--json] [--repeats N]``.

Same as ``lasersam bench perception``; see :mod:`lasersam.bench`.
"""

from __future__ import annotations

import argparse
import json
import sys

from lasersam.bench import run_benchmark


def main(argv: list[str] | None = None) -> int:
    """Parse flags, run the benchmark, print the result."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--segmenter", default="geometric")
    p.add_argument("--checkpoint", default=None)
    args = p.parse_args(argv)
    result = run_benchmark(repeats=args.repeats, seed=args.seed, segmenter=args.segmenter,
                           checkpoint=args.checkpoint)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:<16} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
