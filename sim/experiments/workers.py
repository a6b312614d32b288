"""Worker processes of sweeps, evaluations and teaches: spawned, single-threaded, mortal.

Every pool here is a :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` context
(MuJoCo and OMPL state must never be forked mid-use). Its initializer (:func:`init_worker`):

- sets one BLAS/OpenMP thread (:data:`THREAD_ENV`; also set in the driver's environment while
  the pool starts workers, so that it holds before numpy is imported in the child);
- ignores SIGINT, so that Ctrl-C is handled once, by the driver, which then stops the pool
  (:func:`stop_pool`);
- ties the worker's life to the driver's (:func:`die_with_parent`): on Linux the kernel sends
  the worker SIGKILL when the driver dies, by any signal, SIGKILL included
  (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); where that call is unavailable a daemon thread polls
  the parent pid every :data:`PARENT_POLL_S` and exits the worker. A driver that died before
  the call is caught by comparing ``os.getppid()`` with the pid the driver recorded.

``PR_SET_PDEATHSIG`` fires when the *thread* that started the worker exits; the pools here
start their workers from the thread that submits the jobs (``spawn`` pools start processes in
``submit``), which is the thread that waits for the results, so this is the driver's lifetime.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

# Environment for single-threaded numeric libraries inside workers (set before they import).
THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "LASERSAM_NUM_THREADS": "1",  # no perception worker thread (lasersam.parallel)
}

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 0.5


@contextlib.contextmanager
def thread_env() -> Iterator[None]:
    """Set :data:`THREAD_ENV` in this process's environment (inherited by spawned workers)."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _set_parent_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent dies; False if unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return False
    prctl.restype = ctypes.c_int
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    return prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # the driver is gone: nobody would read this worker's result


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit when the process ``parent_pid`` (its parent) dies.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere (or if that fails) a daemon thread
    that polls ``os.getppid()`` every :data:`PARENT_POLL_S` seconds. Either way, a parent that
    died before this call (the worker was re-parented already) makes it exit now.
    """
    armed = _set_parent_death_signal()
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def init_worker(parent_pid: int) -> None:
    """Pool initializer: one numeric thread, SIGINT ignored, dies with ``parent_pid``."""
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Drop queued jobs and stop running ones now (Ctrl-C or an error in the driver)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public API for this
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=5)


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A spawn process pool of ``workers`` processes set up by :func:`init_worker`.

    On leaving normally the pool is shut down after its jobs end; on an exception (Ctrl-C
    included) its workers are stopped at once (:func:`stop_pool`) and the exception propagates.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    with thread_env():
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=get_context("spawn"),
            initializer=init_worker,
            initargs=(os.getpid(),),
        )
        try:
            yield pool
        except BaseException:
            stop_pool(pool)
            raise
        pool.shutdown(wait=True)
