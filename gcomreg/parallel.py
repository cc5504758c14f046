"""Thread-level parallelism for the numerical cores.

scipy.ndimage and numpy release the GIL inside their C loops, so splitting a
volume into slabs along its first axis and handing the slabs to a thread pool
uses both cores without copying data between processes. ``GCOMREG_THREADS``
overrides the thread count (``1`` makes everything serial).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["default_threads", "slabs", "thread_map"]

T = TypeVar("T")
R = TypeVar("R")

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0


def default_threads() -> int:
    """Threads to use: ``$GCOMREG_THREADS`` if set, else the CPUs this process may run on."""
    env = os.environ.get("GCOMREG_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    if _POOL is None or _POOL_SIZE != n:
        if _POOL is not None:
            _POOL.shutdown(wait=False)
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="gcomreg")
        _POOL_SIZE = n
    return _POOL


def thread_map(fn: Callable[[T], R], items: Iterable[T], *, threads: int | None = None) -> list[R]:
    """``[fn(x) for x in items]`` on a shared thread pool (in order)."""
    items = list(items)
    n = default_threads() if threads is None else max(1, threads)
    if n == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    return list(_pool(n).map(fn, items))


def slabs(length: int, parts: int) -> Iterator[slice]:
    """Split ``range(length)`` into ``parts`` contiguous, nearly equal slices."""
    parts = max(1, min(parts, length))
    edges = [round(i * length / parts) for i in range(parts + 1)]
    for a, b in itertools.pairwise(edges):
        if b > a:
            yield slice(a, b)
