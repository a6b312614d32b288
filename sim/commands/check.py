"""``lasersam check FILE...``: validate scenario files (exit 2 if any is invalid).

A file is valid when its TOML parses, every section validates, and its teach and repeat worlds
build (every placement on the route and inside the world extent).
"""

from __future__ import annotations

import argparse
import sys

from sim.config import Scenario, ScenarioError, load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.add_argument("--no-build", action="store_true",
                   help="only validate the file, do not build its worlds")


def check_file(path: str, build: bool = True) -> Scenario:
    """Validate one scenario file (and build its worlds); raise ScenarioError if invalid."""
    sc = load_scenario(path)
    if build:
        from sim.world.build import WorldBuildError, build_world

        try:
            for phase in ("teach", "repeat"):
                build_world(sc, phase, path=path)
        except WorldBuildError as exc:
            raise ScenarioError(path, "", str(exc)) from None
    return sc


def run(args: argparse.Namespace) -> int:
    """Validate each file; print one line per file."""
    status = 0
    for f in args.files:
        try:
            sc = check_file(f, build=not args.no_build)
        except ScenarioError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 2
            continue
        print(f"ok: {f} ({sc.name}: {len(sc.route.waypoints)} waypoints, "
              f"{len(sc.changes)} changes)")
    return status
