"""Provenance records: a measurement as JSON, stamped with where, when and how it was made.

Every measured table in the manual is rendered from such a record (``docs/results/records/``,
see :mod:`sim.docs`). A record is::

    {"format": "lasersam-record/1", "kind": "bench" | "eval" | "sweep" | ...,
     "command": "lasersam bench planner --json",
     "date": "2026-12-25T02:40:00Z",          # UTC, when the record was written
     "wall_s": 12.3 | null,                   # how long the command took, when known
     "machine": {"hostname", "system", "arch", "python", "cpu_model", "cpu_count",
                 "cpu_flags": [...]},         # every flag of /proc/cpuinfo
     "load_average": {"start": [1, 5, 15] | null, "end": [1, 5, 15]},
     "git": {"commit": "<40 hex>" | null, "dirty": bool | null},
     "data": {...}}                           # what the command wrote (its --json, table.json)

:func:`record` writes one atomically (:func:`sim.io.results.write_json_atomic`).
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from sim.io.results import write_json_atomic

FORMAT = "lasersam-record/1"
#: The project's root (this file is ``sim/io/records.py``): where ``git`` is asked.
ROOT = Path(__file__).resolve().parents[2]


def cpu_model_and_flags(path: str | Path = "/proc/cpuinfo") -> tuple[str, list[str]]:
    """(model name, sorted flags) from a Linux ``/proc/cpuinfo``; falls back to ``platform``.

    The same parse as the one that chooses MobileSAM's CPU levers
    (:func:`lasersam.segmenters.mobile_sam.cpu._cpuinfo`).
    """
    from lasersam.segmenters.mobile_sam.cpu import _cpuinfo

    model, flags = _cpuinfo(str(path))
    return model or platform.processor() or platform.machine(), sorted(flags)


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (``os.getloadavg``), or None where there are none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux
        return None


def git_state(root: str | Path = ROOT) -> dict[str, Any]:
    """``{"commit": HEAD, "dirty": bool}`` of the checkout at ``root`` (None, None without git).

    ``dirty`` is true when tracked files differ from HEAD (untracked files do not count, so a
    record about to be written into the tree does not make its own commit dirty).
    """
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True,
                                 text=True, timeout=30, check=True)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip()

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def machine() -> dict[str, Any]:
    """The machine a record was made on: host, OS, architecture, Python, CPU model and flags."""
    model, flags = cpu_model_and_flags()
    return {
        "hostname": platform.node(),
        "system": f"{platform.system()} {platform.release()}",
        "arch": platform.machine(),
        "python": platform.python_version(),
        "cpu_model": model,
        "cpu_count": os.cpu_count(),
        "cpu_flags": flags,
    }


def utc_now() -> str:
    """The time now, UTC, ISO 8601 to the second (``2026-12-25T02:40:00Z``)."""
    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def provenance(command: str, *, kind: str, load_at_start: list[float] | None = None,
               wall_s: float | None = None, git: dict[str, Any] | None = None) -> dict[str, Any]:
    """The stamp of a record made now: everything of a record but its ``data``.

    ``git`` is :func:`git_state` taken when the work began (the code that ran); by default now.
    """
    if not command.strip():
        raise ValueError("a record needs the command that produced it")
    return {
        "format": FORMAT,
        "kind": kind,
        "command": command,
        "date": utc_now(),
        "wall_s": None if wall_s is None else round(float(wall_s), 3),
        "machine": machine(),
        "load_average": {"start": load_at_start, "end": load_average()},
        "git": git_state() if git is None else git,
    }


def record(command: str, data: Any, path: str | Path, *, kind: str,
           load_at_start: list[float] | None = None, wall_s: float | None = None,
           git: dict[str, Any] | None = None) -> Path:
    """Write ``data`` with its provenance to ``path`` atomically; returns the path.

    ``command`` is the command line that produced ``data``, as a user would type it;
    ``kind`` names how the manual renders it (:data:`sim.docs.render.RENDERERS`);
    ``load_at_start`` is :func:`load_average` and ``git`` :func:`git_state` taken before the
    work began; ``wall_s`` is how long it took.
    """
    stamp = provenance(command, kind=kind, load_at_start=load_at_start, wall_s=wall_s, git=git)
    return write_json_atomic(path, {**stamp, "data": data})
