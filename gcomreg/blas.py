"""Keep OpenBLAS single-threaded while gcomreg runs its own worker threads.

The projector splits its views over :mod:`gcomreg.parallel` threads, and each thread calls
BLAS (``numpy.matmul``) on medium-sized matrices. If OpenBLAS also starts its own threads for
each of those calls, the two cores are oversubscribed: measured on the project machine, a
128³ forward projection took 1.3 s instead of 0.75 s, and one run with another process busy
on the second core took 24 s, because OpenBLAS threads spin while they wait for a core.

:func:`single_threaded_blas` sets every loaded OpenBLAS library (numpy's and scipy's) to one
thread for the duration of a block and restores the previous setting afterwards. The setting
is process-wide (OpenBLAS has no per-thread setting in these builds), so nested and
concurrent blocks are reference-counted. Where no OpenBLAS can be found (another BLAS, or no
``/proc/self/maps``) it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["single_threaded_blas"]

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)
_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)

_LOCK = threading.Lock()
_DEPTH = 0
_SAVED: list[int] = []
_LIBS: list[tuple[Any, Any]] | None = None  # (getter, setter) per OpenBLAS library


def _find(lib: ctypes.CDLL, names: tuple[str, ...]) -> Any:
    for name in names:
        try:
            return getattr(lib, name)
        except AttributeError:
            continue
    return None


def _openblas_libs() -> list[tuple[Any, Any]]:
    global _LIBS
    if _LIBS is not None:
        return _LIBS
    found: list[tuple[Any, Any]] = []
    try:
        maps = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        maps = []
    names = (ln.split()[-1] for ln in maps if "openblas" in ln.lower())
    paths = sorted({p for p in names if p.startswith("/")})
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter, getter = _find(lib, _SETTERS), _find(lib, _GETTERS)
        if setter is None or getter is None:
            continue
        setter.argtypes = [ctypes.c_int]
        setter.restype = None
        getter.argtypes = []
        getter.restype = ctypes.c_int
        found.append((getter, setter))
    _LIBS = found
    return found


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with OpenBLAS limited to one thread (process-wide, restored on exit)."""
    global _DEPTH
    with _LOCK:
        if _DEPTH == 0:
            libs = _openblas_libs()
            _SAVED[:] = [int(get()) for get, _ in libs]
            for _, set_ in libs:
                set_(1)
        _DEPTH += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH -= 1
            if _DEPTH == 0:
                for (_, set_), n in zip(_openblas_libs(), _SAVED, strict=True):
                    set_(max(1, n))
