"""The ``lasersam`` command line: one sub-command per job, each in ``sim/commands/<name>.py``.

Each command module defines ``add_arguments(parser)`` and ``run(args) -> int`` and is imported
only when its command runs, so ``--help`` stays fast. Every failure prints one line, never a
traceback. Exit status:

- 0: done; 1: some work failed (a sweep episode), or a write failed mid-run (disk full: the
  files written so far stay readable);
- 2: bad input, checked before any work: a :class:`~sim.config.ScenarioError`, a
  :class:`UsageError` (a flag), an :class:`~sim.io.outdir.OutputPathError` (an output or cache
  folder that cannot be used, or is locked by another run);
- 130: Ctrl-C (SIGINT); 143: SIGTERM; 129: SIGHUP (see :mod:`sim.signals`). Partial results
  are left readable (``metrics.json`` with ``complete: false``), finished work is kept.

Warnings (``logging`` and ``warnings.warn``) are printed when the command ends, each kind once
with its count (``... (repeated 40 times)``; :func:`sim.logs.warnings_once`), before the error
line of a failed command.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys

from sim.io.outdir import OutputPathError
from sim.logs import warnings_once
from sim.signals import Terminated, handle_termination

# command -> (module, one-line help). Order is the order shown by --help.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("sim.commands.run", "run a scenario's teach and repeat closed loop (default job)"),
    "check": ("sim.commands.check", "validate scenario files"),
    "teach": ("sim.commands.teach", "drive a scenario's route once and save the teach record"),
    "eval": ("sim.commands.eval", "open-loop Table I evaluation of the change detectors"),
    "sweep": ("sim.commands.sweep", "many seeded episodes in parallel, with an aggregate"),
    "bench": ("sim.commands.bench",
              "speed benchmarks against their targets (lidar ... tracking, or all)"),
    "export": ("sim.commands.export", "a teach record or recorded run as rosbag2 or PCD files"),
    "detect": ("sim.commands.detect", "LaserSAM on your own map and scan files (PCD/PLY/NPZ/bag)"),
}


class UsageError(Exception):
    """Bad user input that is not a scenario file problem (a flag, a path). Exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser; each command adds its own arguments lazily."""
    parser = argparse.ArgumentParser(
        prog="lasersam",
        description=(
            "LaserSAM testbed: simulated teach-and-repeat with LiDAR change detection.\n"
            "Run 'lasersam run' for the default closed-loop scenario."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        # Arguments are needed for parsing, so the module is imported for the chosen command only.
        if len(sys.argv) > 1 and sys.argv[1] == name:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lasersam`` console script (exit codes: see the module docstring)."""
    from sim.config import ScenarioError

    with handle_termination():
        try:
            if argv is not None:
                sys.argv = [sys.argv[0], *argv]
            parser = build_parser()
            args = parser.parse_args(sys.argv[1:])
            from lasersam.parallel import limit_blas_threads

            limit_blas_threads()  # small products only; spinning BLAS workers steal a core
            if args.command is None:
                parser.print_help()
                return 0
            with warnings_once():  # each kind of warning once, with its count, at the end
                return int(importlib.import_module(args._module).run(args) or 0)
        except (ScenarioError, UsageError, OutputPathError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except Terminated as exc:
            print(exc, file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        except OSError as exc:  # a failed write mid-run (disk full, ...): files so far are kept
            print(f"error: {os_error_line(exc)}", file=sys.stderr)
            return 1


def os_error_line(exc: OSError) -> str:
    """``OSError`` as one line: ``<file>: <reason> (ENOSPC)``."""
    code = errno.errorcode.get(exc.errno or 0)
    text = exc.strerror or str(exc)
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{text}" + (f" ({code})" if code else "")


if __name__ == "__main__":  # pragma: no cover
    # run the package module's main, so that `python -m sim.cli` catches the same UsageError
    # class the command modules raise (they import it from sim.cli, not from __main__)
    from sim.cli import main as _main

    sys.exit(_main())
