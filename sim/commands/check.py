"""``lasersam check FILE...``: validate scenario files (exit 2 if any is invalid).

A file is valid when it reads as UTF-8 TOML, every field validates (strict types, bounds),
the whole-scenario checks pass (memory budgets, nothing on the route, criteria that can pass:
:mod:`sim.config.checks`), and its teach and repeat worlds build. Each invalid file gives one
line, ``error: FILE: field.path: reason``. ``lasersam check --explain`` prints the schema.
"""

from __future__ import annotations

import argparse
import sys

from sim.config import Scenario, ScenarioError, load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("files", nargs="*", metavar="FILE", help="scenario TOML files")
    p.add_argument("--no-build", action="store_true",
                   help="only validate the file, do not build its worlds")
    p.add_argument("--explain", action="store_true",
                   help="print every section and field with type, unit, default and bounds, "
                        "the memory budgets and the whole-scenario checks")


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
    """Print the schema (``--explain``) and/or validate each file; one line per file."""
    if args.explain:
        from sim.schema_doc import explain

        sys.stdout.write(explain())
    elif not args.files:
        from sim.cli import UsageError

        raise UsageError("check needs at least one FILE (or --explain)")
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
