"""``python3 -m sim.docs record|render|check``: the manual's records and generated pages.

``record NAME [--data FILE] [--kind KIND] -- COMMAND...`` runs COMMAND (``lasersam ...`` runs
this checkout's ``python3 -m sim.cli ...``), takes the load average before and after, and keeps
what it produced (its standard output as JSON, or the JSON file ``--data`` names, read after the
run) as ``docs/results/records/NAME.json``, stamped by :func:`sim.io.records.record`. A command
that fails writes no record (its exit status is returned). ``render PAGE`` prints a page of
``docs/`` with its markers expanded; ``check`` expands every page and validates every record.
Bad input is one line and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from sim.docs import DOCS_DIR, RECORDS_DIR, ROOT

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
KINDS_BY_COMMAND = {"bench": "bench", "eval": "eval", "sweep": "sweep", "run": "run"}


class DocsError(Exception):
    """Bad input to ``python3 -m sim.docs``: one line, exit status 2."""


def command_argv(command: list[str]) -> list[str]:
    """The argv to run: ``lasersam ...`` becomes this Python's ``-m sim.cli ...``."""
    if command and command[0] == "lasersam":
        return [sys.executable, "-m", "sim.cli", *command[1:]]
    return list(command)


def infer_kind(command: list[str]) -> str:
    """The record kind of a ``lasersam`` command (``bench``, ``eval``, ``sweep``, ``run``).

    ``eval`` with ``--vary`` or ``--vary-file`` is a ``sensitivity`` record, with
    ``--sequence`` a ``tracking`` one.
    """
    if len(command) >= 2 and command[0] == "lasersam" and command[1] in KINDS_BY_COMMAND:
        if command[1] == "eval" and any(a.startswith("--vary") for a in command[2:]):
            return "sensitivity"
        if command[1] == "eval" and "--sequence" in command[2:]:
            return "tracking"
        return KINDS_BY_COMMAND[command[1]]
    raise DocsError(f"cannot tell the record kind of {shlex.join(command)!r}: give --kind")


def parse_json_output(text: str) -> Any:
    """The command's standard output as JSON: the whole of it, else its last non-empty line."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        try:
            return json.loads(lines[-1]) if lines else None
        except json.JSONDecodeError:
            return None


def record_command(name: str, command: list[str], *, data_file: str | None = None,
                   kind: str | None = None, records_dir: Path = RECORDS_DIR) -> int:
    """Run ``command`` and write its record ``records_dir/NAME.json``; returns the exit status."""
    from sim.docs.render import RENDERERS
    from sim.io.records import git_state, load_average, record

    if not NAME.match(name):
        raise DocsError(f"record name {name!r}: use 1-64 of A-Z a-z 0-9 . _ - (no .json)")
    if not command:
        raise DocsError("record needs a command after --")
    kind = kind or infer_kind(command)
    if kind not in RENDERERS:
        raise DocsError(f"--kind {kind!r}: known kinds are {', '.join(sorted(RENDERERS))}")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    git, load0, t0 = git_state(), load_average(), time.perf_counter()
    try:
        proc = subprocess.run(command_argv(command), stdout=subprocess.PIPE, text=True, env=env)
    except OSError as exc:
        raise DocsError(f"cannot run {command[0]!r}: {exc.strerror or exc}") from None
    wall = time.perf_counter() - t0
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        print(f"error: {shlex.join(command)} exited {proc.returncode}: no record written",
              file=sys.stderr)
        return proc.returncode
    if data_file is not None:
        try:
            data = json.loads(Path(data_file).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DocsError(f"--data {data_file}: not a readable JSON file ({exc})") from None
    else:
        data = parse_json_output(proc.stdout)
        if data is None:
            raise DocsError(f"{shlex.join(command)} printed no JSON: add --json or give --data")
    path = record(shlex.join(command), data, records_dir / f"{name}.json", kind=kind,
                  load_at_start=load0, wall_s=wall, git=git)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; see the module docstring."""
    from sim.docs.render import RecordError, check_all, render_page

    parser = argparse.ArgumentParser(prog="python3 -m sim.docs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="job", required=True)
    p = sub.add_parser("record", help="run a command and keep its output as a record",
                       usage="python3 -m sim.docs record NAME [--data FILE] [--kind KIND] "
                             "-- COMMAND ...")
    p.add_argument("name", help="record name: docs/results/records/NAME.json")
    p.add_argument("--data", default=None, help="JSON file the command writes (else its stdout)")
    p.add_argument("--kind", default=None, help="how the manual renders it (default: from the "
                                                "command: bench, eval, sensitivity, sweep, "
                                                "run)")
    p = sub.add_parser("render", help="print a docs page with its markers expanded")
    p.add_argument("page", help="a Markdown file under docs/")
    sub.add_parser("check", help="expand every page of docs/ and validate every record")
    argv = sys.argv[1:] if argv is None else list(argv)
    command: list[str] = []
    if "--" in argv:  # what follows "--" is the command to record, options and all
        at = argv.index("--")
        argv, command = argv[:at], argv[at + 1:]
    args = parser.parse_args(argv)
    try:
        if args.job == "record":
            return record_command(args.name, command, data_file=args.data, kind=args.kind)
        if args.job == "render":
            page = Path(args.page)
            try:
                text = page.read_text(encoding="utf-8")
            except OSError as exc:
                raise DocsError(f"{page}: {exc.strerror or exc}") from None
            sys.stdout.write(render_page(text, where=str(page)))
            return 0
        problems = check_all(DOCS_DIR)
        for line in problems:
            print(f"error: {line}", file=sys.stderr)
        return 2 if problems else 0
    except (DocsError, RecordError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
