"""The system-model cache: parts of a SPECT system model built once per process and reused.

A reconstruction's set-up (the rotation operator of each view, the collimator kernels of each
radius, the attenuation factors of a μ-map, the motion matrices of recon-mc's states) depends
only on the geometry, the collimator, the μ-map and the motion, never on the counts. A study
reconstructs the same geometry dozens of times (every replicate, every round of ``realign``
and ``estimate-projections``, every subject of a batch that a worker process runs), so
:mod:`gcomreg.system.projector` and :mod:`gcomreg.recon.osem` look each part up here by what it depends
on and build it only when it is missing:

* a view's rotation: by ``n_u`` and the view angle (deg);
* a radius's collimator kernels: by ``n_u``, ``n_v``, ``bin_mm``, the radius (mm), the
  collimator's FWHM line and the kernel truncation;
* a μ-map's attenuation factors: by the image grid, the view angles and a BLAKE2b digest of the
  μ-map's float32 bytes (the content, not the array's identity: a μ-map read again from its file
  hits the cache);
* a motion state's interpolation matrix: by the grid, the affine, the motion's 4×4 matrix and
  the interpolation kernel.

Keys hold exact floats (no rounding), so a hit returns the very arrays a fresh build would make:
results are bit-identical with and without the cache.

The cache lives in memory within one process (a workflow's worker process keeps it from step to
step). Its size is bounded: ``GCOMREG_SYSTEM_CACHE_MB`` (default 2048 MB, or a quarter of the
machine's memory where that is less; ``0`` turns caching off) caps the bytes it holds; when a
new entry would pass the cap, the least recently used entries are dropped first, so the cache
never adds more than the cap to a process's memory (an entry still in use by a projector stays
alive there; the cache just forgets it). A cross-process cache on disk was measured and left
out: reading the factors back cost about as much as computing them (docs/reconstruction.md,
"Set-up and the system-model cache"), and it would put file I/O into a numerical core.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CACHE_MB_DEFAULT",
    "CacheStats",
    "SystemCache",
    "array_digest",
    "budget_bytes",
    "system_cache",
]

T = TypeVar("T")

#: Default cap of the cache (MB) when ``GCOMREG_SYSTEM_CACHE_MB`` is not set: this, or a quarter of
#: the machine's memory where that is less. At 128³ it holds a recon-mc's two state matrices
#: (0.9 GB each, the slowest part to build) or two μ-maps' attenuation factors (0.65 GB each).
CACHE_MB_DEFAULT = 2048.0


def _memory_mb() -> float | None:
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")) / 2**20
    except (AttributeError, ValueError, OSError):  # not POSIX
        return None


def budget_bytes() -> int:
    """The cap in bytes: ``$GCOMREG_SYSTEM_CACHE_MB`` (MB; 0 = no caching) or the default."""
    env = os.environ.get("GCOMREG_SYSTEM_CACHE_MB", "").strip()
    mem = _memory_mb()
    mb = CACHE_MB_DEFAULT if mem is None else min(CACHE_MB_DEFAULT, mem / 4.0)
    if env:
        try:
            mb = max(0.0, float(env))
        except ValueError:
            pass
    return int(mb * 2**20)


def array_digest(a: NDArray[Any]) -> tuple[str, tuple[int, ...], str]:
    """``(dtype, shape, BLAKE2b-128 hex digest of the C-ordered bytes)``: a content key for ``a``."""
    c = np.ascontiguousarray(a)
    h = hashlib.blake2b(c.view(np.uint8).reshape(-1).data, digest_size=16)
    return (c.dtype.str, tuple(int(n) for n in c.shape), h.hexdigest())


@dataclass(frozen=True)
class CacheStats:
    """Counts since the process started (or the last :meth:`SystemCache.clear`)."""

    hits: int
    misses: int
    entries: int
    bytes: int
    budget: int


@dataclass
class _Entry:
    value: Any
    nbytes: int


class SystemCache:
    """A thread-safe LRU map from hashable keys to built values, capped in bytes.

    ``budget`` (bytes) fixes the cap; ``None`` reads :func:`budget_bytes` at every insertion (so
    the environment variable can change it at run time).
    """

    def __init__(self, budget: int | None = None) -> None:
        self._budget = budget
        self._entries: OrderedDict[Hashable, _Entry] = OrderedDict()
        self._bytes = 0
        self._hits = 0
        self._misses = 0
        self._lock = threading.RLock()

    @property
    def budget(self) -> int:
        return budget_bytes() if self._budget is None else self._budget

    def get(self, key: Hashable) -> Any | None:
        """The value stored under ``key`` (made the most recently used), or ``None``."""
        with self._lock:
            e = self._entries.get(key)
            if e is None:
                return None
            self._entries.move_to_end(key)
            self._hits += 1
            return e.value

    def get_or_build(self, key: Hashable, build: Callable[[], T], *, nbytes: Callable[[T], int]) -> T:
        """The value under ``key``; built by ``build()`` and stored (``nbytes(value)`` bytes) on a miss.

        The build runs outside the lock (other threads may use the cache meanwhile); if two threads
        build the same key at once, the first stored value wins and both get it.
        """
        hit = self.get(key)
        if hit is not None:
            return hit
        value = build()
        return self.put(key, value, nbytes=nbytes(value))

    def put(self, key: Hashable, value: T, *, nbytes: int) -> T:
        """Store ``value`` (``nbytes`` bytes) under ``key`` unless a value is there already; return
        the stored one. Least recently used entries are dropped to keep within the cap; a value
        larger than the cap is returned without being stored."""
        with self._lock:
            old = self._entries.get(key)
            if old is not None:
                self._entries.move_to_end(key)
                self._hits += 1
                return old.value
            self._misses += 1
            cap = self.budget
            if cap <= 0 or nbytes > cap:
                return value
            self._evict(cap - nbytes)
            self._entries[key] = _Entry(value, int(nbytes))
            self._bytes += int(nbytes)
            return value

    def grow(self, key: Hashable, nbytes: int) -> None:
        """Account ``nbytes`` more for the entry under ``key`` (a value filled in lazily), dropping
        other least recently used entries (or this one, if it alone passes the cap)."""
        with self._lock:
            e = self._entries.get(key)
            if e is None:
                return
            e.nbytes += int(nbytes)
            self._bytes += int(nbytes)
            cap = self.budget
            if e.nbytes > cap:
                self._drop(key)
                return
            self._entries.move_to_end(key)
            self._evict(cap)

    def _evict(self, limit: int) -> None:
        while self._entries and self._bytes > limit:
            oldest = next(iter(self._entries))
            self._drop(oldest)

    def _drop(self, key: Hashable) -> None:
        e = self._entries.pop(key)
        self._bytes -= e.nbytes

    def clear(self) -> None:
        """Forget every entry and reset the counts."""
        with self._lock:
            self._entries.clear()
            self._bytes = 0
            self._hits = 0
            self._misses = 0

    def stats(self) -> CacheStats:
        with self._lock:
            return CacheStats(self._hits, self._misses, len(self._entries), self._bytes, self.budget)


#: The process-wide cache the projector and the motion-modelled system use.
system_cache = SystemCache()
