"""SIGTERM and SIGHUP handled like Ctrl-C: a :class:`Terminated` exception in the main thread.

``lasersam`` runs every command inside :func:`handle_termination`. A ``kill`` (SIGTERM) or a
closed terminal (SIGHUP) then raises :class:`Terminated`, a :class:`KeyboardInterrupt`, so the
code that already cleans up after Ctrl-C (partial ``metrics.json``, finished sweep episodes
kept, worker processes stopped) runs unchanged. It carries the end reason written into the
partial metrics (``"terminated"``) and the exit status the CLI returns (``128 + signum``:
143 for SIGTERM, 129 for SIGHUP, as a shell reports a process killed by that signal).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

TERMINATING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The process got SIGTERM or SIGHUP (see the module docstring)."""

    end_reason = "terminated"

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.signame = signal.Signals(self.signum).name
        self.exit_code = 128 + self.signum
        super().__init__(f"terminated by {self.signame}")


@contextlib.contextmanager
def handle_termination(
    signums: tuple[signal.Signals, ...] = TERMINATING_SIGNALS,
) -> Iterator[None]:
    """Raise :class:`Terminated` in the main thread on each of ``signums`` inside the block.

    Only the first signal raises: later ones (a second ``kill`` while the partial results are
    being written) are ignored until the block ends, so the clean-up is not cut short. The
    previous handlers are restored on exit. Outside the main thread (where Python cannot set
    handlers) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def handler(signum: int, frame: FrameType | None) -> None:
        nonlocal raised
        if raised:
            return
        raised = True
        raise Terminated(signum)

    old = {s: signal.signal(s, handler) for s in signums}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)  # None: set outside Python
