import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from lasersam import parallel
from lasersam.parallel import beside, single_threaded_blas


def test_beside_runs_on_the_worker_thread_and_returns_its_result():
    main = threading.get_ident()
    assert beside(lambda a, b=0: (a + b, threading.get_ident()), 2, b=3).result()[0] == 5
    assert beside(threading.get_ident).result() != main


def test_beside_from_the_worker_thread_runs_at_once_instead_of_hanging():
    inner = beside(lambda: beside(lambda: 7).result(timeout=5)).result(timeout=10)
    assert inner == 7


def test_beside_hands_the_exception_to_the_caller():
    def boom():
        raise ValueError("bad view")

    with pytest.raises(ValueError, match="bad view"):
        beside(boom).result()
    with pytest.raises(ValueError, match="bad view"):  # inline path too
        beside(lambda: beside(boom).result()).result()


def test_one_thread_setting_runs_on_the_calling_thread(monkeypatch):
    monkeypatch.setenv(parallel.THREADS_ENV, "1")
    assert beside(threading.get_ident).result() == threading.get_ident()


def _openblas_threads():
    return [i["num_threads"] for i in threadpool_info() if i["internal_api"] == "openblas"]


def test_single_threaded_blas_inside_and_restored_after():
    before = _openblas_threads()
    if not before:
        pytest.skip("no OpenBLAS loaded")
    with single_threaded_blas():
        assert set(_openblas_threads()) == {1}
        a = np.ones((3, 3)) @ np.ones((3, 5))
    assert _openblas_threads() == before
    assert a[0, 0] == 3.0
