"""Corridor planner benchmark: replan time and success over seeded random obstacle layouts.

Usage: ``python benchmarks/bench_planner.py [--layouts 60] [--seed 0] [--algorithm all]``
(``lasersam bench planner --json`` runs the default BIT* case).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.bench import DEFAULT_LAYOUTS, run_layouts  # noqa: E402
from planner.corridor_planner import ALGORITHMS  # noqa: E402


def main() -> int:
    """Run the benchmark for one or all algorithms and print one JSON object per line."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--layouts", type=int, default=DEFAULT_LAYOUTS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--algorithm", default="bitstar", choices=[*ALGORITHMS, "all"])
    args = ap.parse_args()
    algos = ALGORITHMS if args.algorithm == "all" else (args.algorithm,)
    for algo in algos:
        print(json.dumps(run_layouts(args.layouts, args.seed, algorithm=algo)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
