"""``lasersam check FILE...``: validate scenario files (exit 2 on the first invalid one)."""

from __future__ import annotations

import argparse
import sys

from sim.config import ScenarioError, load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")


def run(args: argparse.Namespace) -> int:
    """Validate each file; print one line per file."""
    status = 0
    for f in args.files:
        try:
            sc = load_scenario(f)
        except ScenarioError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 2
            continue
        print(f"ok: {f} ({sc.name}: {len(sc.route.waypoints)} waypoints, {len(sc.changes)} changes)")
    return status
