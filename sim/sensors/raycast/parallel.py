"""Fixed chunks of a ray batch traced on a persistent thread pool.

embreex's ``run()`` traces rays one at a time but releases the GIL, and numpy releases it in
its elementwise loops and gathers, so chunks of one scan can be processed from threads in
parallel. Every ray's result depends on that ray alone and each chunk writes its own slice of
preallocated outputs, so results do not depend on the thread count or on scheduling.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

CHUNK_RAYS = 8192  # rays per chunk: 16 chunks per OS1-128 scan
DEFAULT_THREADS = 2


def default_threads() -> int:
    """``DEFAULT_THREADS`` bounded by the machine's CPU count."""
    return max(1, min(DEFAULT_THREADS, os.cpu_count() or 1))


class ChunkRunner:
    """Runs ``fn(slice)`` over ``range(n)`` in chunks of ``CHUNK_RAYS``.

    ``threads`` >= 1: the caller plus ``threads - 1`` pool workers take chunks in turn; with 1
    everything runs on the caller's thread. The pool is created on first use (and again in a
    forked child, which inherits no threads).
    """

    def __init__(self, threads: int | None = None) -> None:
        t = default_threads() if threads is None else int(threads)
        if t < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.threads = t
        self._pool: ThreadPoolExecutor | None = None
        self._pid = 0

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None or self._pid != os.getpid():
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="raycast")
            self._pid = os.getpid()
        return self._pool

    def run(self, fn: Callable[[slice], None], n: int) -> None:
        """Call ``fn`` on every chunk of ``range(n)``; returns when all are done."""
        chunks = [slice(a, min(a + CHUNK_RAYS, n)) for a in range(0, n, CHUNK_RAYS)]
        if self.threads == 1 or len(chunks) < 2:
            for c in chunks:
                fn(c)
            return
        todo = iter(chunks)  # next() on a list iterator is atomic under the GIL

        def drain() -> None:
            for c in todo:
                fn(c)

        pool = self._executor()
        futures = [pool.submit(drain) for _ in range(min(self.threads, len(chunks)) - 1)]
        try:
            drain()
        finally:
            for f in futures:
                f.result()
