"""Result files of a run: atomic JSON writes and a whole-line JSON-lines appender.

A run killed at any moment (Ctrl-C, SIGTERM, a crashed worker) or stopped by a full disk
leaves files that parse: JSON files are written to a temporary file in the same folder and
moved into place with ``os.replace`` (atomic on POSIX), and every JSON-lines record is one
unbuffered ``write``; a line that fails part-way is cut off again (:class:`JsonlWriter`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np


def to_jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and paths to plain JSON types; NaN/inf -> None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Path):
        return str(value)
    return value


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` and move it onto ``path`` when the block succeeds.

    ``mode`` is ``"w"`` (UTF-8 text) or ``"wb"``. Readers never see a half-written file, two
    processes writing the same path leave one complete version, and a failed block leaves no
    temporary file behind. The file gets mode 0644 (``mkstemp`` creates 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, data: Any, *, indent: int | None = 2,
                      sort_keys: bool = False) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (see :func:`atomic_file`). Returns the path."""
    text = json.dumps(to_jsonable(data), indent=indent, sort_keys=sort_keys, allow_nan=False)
    return write_text_atomic(path, text + "\n")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write a text file atomically (see :func:`atomic_file`). Returns the path."""
    with atomic_file(path, "w") as f:
        f.write(text)
    return Path(path)


class JsonlWriter:
    """Append one JSON object per line to a file; each line reaches the OS whole or not at all.

    Truncates the file on open. Each record is handed to the OS in one unbuffered write (no
    flush needed). If a write fails part-way (disk full: ``OSError`` ``ENOSPC``) or is
    interrupted (Ctrl-C, SIGTERM), the file is cut back to its last complete line, so it always
    parses; the ``OSError`` is raised again with the file's name. Use as a context manager or
    call :meth:`close`.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._size = 0  # bytes of complete lines
        self.count = 0

    def write(self, record: dict[str, Any]) -> None:
        """Append ``record`` as one line (see the class docstring for failures)."""
        line = json.dumps(to_jsonable(record), allow_nan=False, separators=(",", ":"))
        data = memoryview((line + "\n").encode("utf-8"))
        try:
            while data:
                n = self._f.write(data)
                if not n:  # a regular file never accepts 0 bytes unless it cannot grow
                    raise OSError(errno.EIO, "write accepted no bytes")
                data = data[n:]
        except BaseException as exc:
            with contextlib.suppress(OSError):  # drop the partial line
                self._f.truncate(self._size)
                self._f.seek(self._size)
            if isinstance(exc, OSError) and exc.filename is None:
                raise OSError(exc.errno, exc.strerror, str(self.path)) from exc
            raise
        self._size = self._f.tell()
        self.count += 1

    def close(self) -> None:
        """Close the file (idempotent)."""
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> JsonlWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """Read a JSON-lines file; a truncated last line (a killed writer) is ignored."""
    out: list[dict[str, Any]] = []
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break
            raise
    return out
