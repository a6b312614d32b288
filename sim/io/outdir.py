"""Output and cache folders: checked before any work starts, locked while a run writes them.

:func:`prepare_dir` creates a folder (and its parents) and checks that a file can be created
in it and that it has at least :data:`MIN_FREE_MB` MiB free; any problem raises
:class:`OutputPathError` with one line naming the flag and the path (the CLI exits 2).

:func:`locked_dir` also holds an exclusive ``flock`` on ``<folder>/.lock`` for the duration of
the block, so a second process writing the same folder refuses at once instead of
interleaving its files with the first's. The OS drops the lock when its holder exits, killed
or not, so a stale ``.lock`` file never blocks a later run.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

MIN_FREE_MB = 50  # a run's frames, metrics and figures take a few MiB; refuse below this
LOCK_NAME = ".lock"


class OutputPathError(ValueError):
    """A folder given on the command line cannot be used; the message names flag and path."""


def prepare_dir(path: str | Path, flag: str, *, min_free_mb: float = MIN_FREE_MB) -> Path:
    """Create ``path`` if needed and check it is a writable folder with free space.

    Args:
        path: the folder.
        flag: how the user named it (``--out``, ``--cache-dir``), for the message.
        min_free_mb: free space needed on its file system [MiB].

    Raises:
        OutputPathError: ``path`` (or a parent) is a file, cannot be created, is not
            writable, or its file system has less than ``min_free_mb`` MiB free.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputPathError(f"{flag} {path}: a parent of it is a file, not a folder") from None
    except OSError as exc:
        raise OutputPathError(f"{flag} {path}: cannot create the folder ({exc.strerror})") from None
    try:
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise OutputPathError(f"{flag} {path}: cannot write into it ({exc.strerror})") from None
    free_mb = shutil.disk_usage(path).free / 2**20
    if free_mb < min_free_mb:
        raise OutputPathError(
            f"{flag} {path}: only {free_mb:.0f} MiB free on its disk, {min_free_mb:.0f} MiB needed"
        )
    return path


@contextlib.contextmanager
def locked_dir(path: str | Path, flag: str, *, min_free_mb: float = MIN_FREE_MB) -> Iterator[Path]:
    """:func:`prepare_dir`, then hold ``<path>/.lock`` exclusively for the block.

    Raises:
        OutputPathError: as :func:`prepare_dir`, or another process holds the lock.
    """
    path = prepare_dir(path, flag, min_free_mb=min_free_mb)
    lock_path = path / LOCK_NAME
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        msg = f"{flag} {path}: cannot create {LOCK_NAME} ({exc.strerror})"
        raise OutputPathError(msg) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            holder = _read_pid(fd)
            raise OutputPathError(
                f"{flag} {path} is in use by another process{holder} (lock {lock_path} held); "
                "wait for it to finish or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (pid {text})" if text.isdigit() else ""
