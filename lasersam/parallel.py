"""Two cores for perception: one worker thread, and single-threaded OpenBLAS.

Perception's two views are independent until their masks are compared, and its kernels
(numba ``nogil``, OpenCV) release the GIL: :func:`beside` runs the map view's share (its
render, its segmentation) on a second thread while the caller does the live view's.

OpenBLAS runs a large product on every core, and its worker threads then spin for a while
waiting for more work. The products in perception are 3 x 3 by 3 x N transforms, as fast on
one thread, but on a 2-core machine the spinning workers take the core that the next step
needs: after one such product in the visibility test, the geometric segmenter's two views,
segmented in parallel, took 10 ms instead of 5 (``lasersam bench perception``).
:func:`single_threaded_blas` limits OpenBLAS (only OpenBLAS: torch's own thread pool, used by
the SAM backends, is left alone) to one thread for the duration of a ``with`` block.

Results do not depend on either: the same inputs give the same bits on any number of cores.
``LASERSAM_NUM_THREADS=1`` runs everything on the calling thread (a sweep's worker processes
set it: two workers on two cores are already busy).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from typing import Any, TypeVar

from threadpoolctl import ThreadpoolController

_CONTROLLER: ThreadpoolController | None = None
_WORKER: ThreadPoolExecutor | None = None
T = TypeVar("T")


def _openblas() -> Any:
    """The loaded OpenBLAS libraries (numpy's, scipy's, ...) as one threadpoolctl controller."""
    global _CONTROLLER
    if _CONTROLLER is None:  # scans the loaded libraries once
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.select(internal_api="openblas")


def single_threaded_blas() -> AbstractContextManager[Any]:
    """Context manager: OpenBLAS on one thread inside, its previous setting restored after."""
    openblas = _openblas()
    return openblas.limit(limits=1) if openblas.lib_controllers else nullcontext()


def beside(fn: Callable[..., T], *args: Any, **kwargs: Any) -> Future[T]:
    """Run ``fn(*args, **kwargs)`` on the worker thread; collect it with ``.result()``.

    The thread is created on first use and shared by all detectors in this process. Called
    from the worker thread itself, ``fn`` runs at once instead (a one-thread pool waiting on
    itself would hang).
    """
    global _WORKER
    if threading.get_ident() == _WORKER_IDENT[0] or not _use_worker():
        done: Future[T] = Future()
        try:
            done.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 (handed to the caller, as a pool would)
            done.set_exception(e)
        return done
    if _WORKER is None:
        _WORKER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lasersam-worker",
                                     initializer=_remember_worker)
    return _WORKER.submit(fn, *args, **kwargs)


_WORKER_IDENT = [-1]
THREADS_ENV = "LASERSAM_NUM_THREADS"  # "1": no worker thread (e.g. in a sweep's workers)


def _use_worker() -> bool:
    return os.environ.get(THREADS_ENV, "").strip() != "1"


def limit_blas_threads() -> None:
    """From now on, OpenBLAS on one thread in this whole process (the CLI's commands).

    The simulator's numpy products are small too; one thread avoids the spinning workers
    (module docstring) between detections as well.
    """
    _openblas().limit(limits=1)


def _remember_worker() -> None:
    _WORKER_IDENT[0] = threading.get_ident()


def _forget_worker() -> None:
    """In a forked child the worker thread does not exist: start a new one when needed."""
    global _WORKER
    _WORKER = None
    _WORKER_IDENT[0] = -1


os.register_at_fork(after_in_child=_forget_worker)
