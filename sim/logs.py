"""Quiet warnings: each kind of warning once per command, with its count.

A long command repeats the same warning: one localization warning per episode of
``lasersam bench memory``, say. :func:`warnings_once` (installed by :func:`sim.cli.main` around
every command) collects the warnings of the command (``logging`` records at ``WARNING`` and
above, and ``warnings.warn``, captured through :func:`logging.captureWarnings`) and prints each
kind once when the command ends, normally or not: its first message, and
``(repeated N times)`` when it came N > 1 times. A kind is the logger, the level and the message
*template* (``"%s seed %d: ..."``, before its arguments), so the same warning of another episode
or frame is the same kind; a ``warnings.warn`` kind is its first line (file, line, category,
text).

:func:`collect_warnings` collects without printing: a sweep worker puts its episode's warnings
into the episode's record (:func:`sim.experiments.sweep.jobs.run_job`). The innermost collector
of a process takes a warning; the outer ones do not see it.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import warnings
from collections.abc import Iterator
from typing import IO, Any

_active: list[WarningTally] = []  # installed tallies, innermost last


def warning_kind(record: logging.LogRecord) -> tuple[str, str]:
    """``(kind, line)`` of a warning record: the key it is counted under, its one-line text."""
    text = record.getMessage().strip()
    line = text.splitlines()[0] if text else ""
    if record.name == "py.warnings":  # warnings.warn: "file:line: Category: text\n  source"
        return f"py.warnings:{line}", f"warning: {line}"
    template = record.msg if isinstance(record.msg, str) and record.args else line
    level = record.levelname.lower()
    return f"{record.name}:{record.levelno}:{template}", f"{level}: {line}"


class WarningTally(logging.Handler):
    """A logging handler that counts warnings by kind and keeps each kind's first line."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.kinds: dict[str, list[Any]] = {}  # kind -> [first line, count], in order of arrival

    def emit(self, record: logging.LogRecord) -> None:
        """Count ``record`` under its kind (only the innermost installed tally counts it)."""
        if _active and _active[-1] is not self:
            return
        kind, line = warning_kind(record)
        entry = self.kinds.setdefault(kind, [line, 0])
        entry[1] += 1

    @property
    def total(self) -> int:
        """Warnings counted, all kinds."""
        return sum(n for _, n in self.kinds.values())

    def lines(self) -> list[str]:
        """One line per kind: its first message, ``(repeated N times)`` when N > 1."""
        return [line + (f" (repeated {n} times)" if n > 1 else "") for line, n in
                self.kinds.values()]

    def records(self) -> list[dict[str, Any]]:
        """``[{"message": first line, "count": n}, ...]``, one per kind (JSON types)."""
        return [{"message": line, "count": n} for line, n in self.kinds.values()]


@contextlib.contextmanager
def collect_warnings() -> Iterator[WarningTally]:
    """Collect this process's warnings (logging and ``warnings.warn``) into a tally; print none.

    Nested collectors: the innermost takes each warning. Python's ``warnings`` filters still
    apply first (by default a ``warnings.warn`` comes once per place in the code), afresh in
    each collector: the block runs in ``warnings.catch_warnings()``, which also forgets the
    places already warned from, so a sweep worker's second episode reports the same
    ``warnings.warn`` as its first (records do not depend on which worker ran them).
    """
    tally = WarningTally()
    root = logging.getLogger()
    root.addHandler(tally)  # a handler on root: logging's last-resort stderr print stays silent
    _active.append(tally)
    capturing = _active[0] is tally
    if capturing:
        logging.captureWarnings(True)
    try:
        with warnings.catch_warnings():
            yield tally
    finally:
        _active.remove(tally)
        root.removeHandler(tally)
        if capturing:
            logging.captureWarnings(False)


@contextlib.contextmanager
def warnings_once(stream: IO[str] | None = None) -> Iterator[WarningTally]:
    """:func:`collect_warnings`, then each kind's line on ``stream`` (stderr) at the end."""
    with collect_warnings() as tally:
        try:
            yield tally
        finally:
            out = stream if stream is not None else sys.stderr
            for line in tally.lines():
                print(line, file=out, flush=True)
