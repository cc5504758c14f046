"""Keep BLAS single-threaded while gcomreg runs its own worker threads.

The projector splits its views over :mod:`gcomreg.parallel` threads, and each thread calls
BLAS (``numpy.matmul``) on medium-sized matrices. If OpenBLAS also starts its own threads for
each of those calls, the two cores are oversubscribed: measured on the project machine, a
128³ forward projection took 1.3 s instead of 0.75 s, and one run with another process busy
on the second core took 24 s, because OpenBLAS threads spin while they wait for a core.

:func:`single_threaded_blas` sets every loaded BLAS library (numpy's and scipy's OpenBLAS, or
MKL, BLIS...) to one thread for the duration of a block and restores the previous setting
afterwards. Finding the libraries and calling their thread setters is
`threadpoolctl <https://github.com/joblib/threadpoolctl>`_'s job (the library scikit-learn and
numpy's own docs use for this); gcomreg adds only what threadpoolctl leaves to the caller: the
setting is process-wide (these BLAS builds have no per-thread setting), so nested and
concurrent blocks are reference-counted and the first to enter / last to leave sets and
restores, whichever threads those are. (threadpoolctl ≥ 3.6 lets only one "controlling" thread
change a process-wide OpenBLAS pool and silently ignores the others; since every change made
here is serialised by one lock, each one first hands that control to the thread making it.)
Where no BLAS library is found it does nothing.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

import threadpoolctl
from threadpoolctl import ThreadpoolController

__all__ = ["blas_threads", "single_threaded_blas"]

_LOCK = threading.Lock()
_DEPTH = 0
_LIMITER: Any = None  # threadpoolctl's limiter of the outermost block: restores the saved limits
_CONTROLLER: ThreadpoolController | None = None


def _controller() -> ThreadpoolController:
    """The BLAS libraries loaded in this process (found once: numpy and scipy load theirs at import)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS, loaded before the look-up)

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def _take_control() -> None:
    """Let this thread change OpenBLAS's process-wide pool (see the module docstring)."""
    clear = getattr(getattr(threadpoolctl, "OpenBLASController", None), "clear_controlling_thread", None)
    if clear is not None:
        clear(force=True)


def blas_threads() -> list[int]:
    """The thread count of every loaded BLAS library, as it is now."""
    return [int(lib.num_threads) for lib in _controller().select(user_api="blas").lib_controllers]


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with BLAS limited to one thread (process-wide, restored on exit)."""
    global _DEPTH, _LIMITER
    with _LOCK:
        if _DEPTH == 0:
            _take_control()
            _LIMITER = _controller().limit(limits=1, user_api="blas")
        _DEPTH += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH -= 1
            if _DEPTH == 0:
                _take_control()
                _LIMITER.restore_original_limits()
                _LIMITER = None
