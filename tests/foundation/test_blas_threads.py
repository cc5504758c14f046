"""gcomreg._helpers: BLAS limited to one thread inside the block, nested and concurrent blocks
reference-counted, the previous setting restored after the last one."""

from __future__ import annotations

import threading

import pytest
from threadpoolctl import threadpool_limits

from gcomreg._helpers import blas_threads, single_threaded_blas


@pytest.fixture
def two_blas_threads():
    if not blas_threads():
        pytest.skip("no BLAS library with a thread setting is loaded")
    with threadpool_limits(limits=2, user_api="blas"):
        yield


def test_one_thread_inside_and_restored_after(two_blas_threads):
    assert set(blas_threads()) == {2}
    with single_threaded_blas():
        assert set(blas_threads()) == {1}
    assert set(blas_threads()) == {2}


def test_nested_blocks_restore_only_at_the_outermost(two_blas_threads):
    with single_threaded_blas():
        with single_threaded_blas():
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {1}  # the outer block is still running
    assert set(blas_threads()) == {2}


def test_restored_after_an_exception(two_blas_threads):
    with pytest.raises(RuntimeError), single_threaded_blas():
        raise RuntimeError("boom")
    assert set(blas_threads()) == {2}


def test_concurrent_blocks_do_not_restore_under_each_other(two_blas_threads):
    # The worker thread enters first and leaves last: its limit must hold while the main
    # thread's block comes and goes, and the last one out (the worker) must restore.
    inside, leave = threading.Event(), threading.Event()
    seen = []

    def worker():
        with single_threaded_blas():
            inside.set()
            leave.wait(10)

    t = threading.Thread(target=worker)
    t.start()
    assert inside.wait(10)
    with single_threaded_blas():
        pass  # this block ends while the worker's is still running: the limit must stay
    seen.append(set(blas_threads()))
    leave.set()
    t.join(10)
    assert seen == [{1}]
    assert set(blas_threads()) == {2}


def test_the_last_thread_out_restores_even_if_another_came_first(two_blas_threads):
    # threadpoolctl lets only the thread that set the limit change it back; gcomreg hands the
    # control over, so a worker that leaves last still restores the main thread's setting.
    inside, leave, done = threading.Event(), threading.Event(), threading.Event()
    seen = []

    def worker():
        with single_threaded_blas():
            inside.set()
            leave.wait(10)
        seen.append(set(blas_threads()))
        done.set()

    with single_threaded_blas():
        t = threading.Thread(target=worker)
        t.start()
        assert inside.wait(10)
    assert set(blas_threads()) == {1}  # the worker's block is still running
    leave.set()
    assert done.wait(10)
    t.join(10)
    assert seen == [{2}]
    assert set(blas_threads()) == {2}
