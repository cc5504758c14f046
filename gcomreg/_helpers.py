"""Small helpers the stages share (private): progress callbacks, threads, BLAS threads, signals.

Four sections, each with its own contract (written above it):

* **Progress** — the callback protocol the numerical cores report through (no rich, no click).
* **Threads** — slabs of a volume on a shared thread pool (``GCOMREG_THREADS``).
* **BLAS threads** — BLAS kept single-threaded while gcomreg runs its own worker threads
  (threadpoolctl, imported on first use).
* **Signals** — SIGINT, SIGTERM and SIGHUP end a command cleanly (docs/reliability.md, "Signals").

Standard library only at import (the CLI's entry point imports the signals at start-up).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from threadpoolctl import ThreadpoolController

__all__ = [
    "HANDLED",
    "Interrupted",
    "Progress",
    "SignalHandlers",
    "blas_threads",
    "critical",
    "default_threads",
    "progress_or_noop",
    "signal_name",
    "single_threaded_blas",
    "slabs",
    "thread_map",
]


# ---- Progress ----------------------------------------------------------------------------------
#
# The progress-callback protocol the numerical cores report through (no rich, no click).
#
# A long computation takes ``progress: Progress | None`` and calls ``progress(stage, fraction)``
# with ``fraction`` in [0, 1] as each stage advances; the CLI turns it into a rich progress bar
# (gcomreg.cli.console.progress_bar), a workflow worker into nothing.

#: ``progress(stage, fraction_done)``.
Progress = Callable[[str, float], None]


def _noop(stage: str, fraction: float) -> None:
    return None


def progress_or_noop(progress: Progress | None) -> Progress:
    """The callback, or one that does nothing."""
    return progress if progress is not None else _noop


# ---- Threads -----------------------------------------------------------------------------------
#
# Thread-level parallelism for the numerical cores.
#
# scipy.ndimage and numpy release the GIL inside their C loops, so splitting a
# volume into slabs along its first axis and handing the slabs to a thread pool
# uses both cores without copying data between processes. ``GCOMREG_THREADS``
# overrides the thread count (``1`` makes everything serial).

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


# ---- BLAS threads ------------------------------------------------------------------------------
#
# Keep BLAS single-threaded while gcomreg runs its own worker threads.
#
# The projector splits its views over :mod:`gcomreg._helpers` threads, and each thread calls
# BLAS (``numpy.matmul``) on medium-sized matrices. If OpenBLAS also starts its own threads for
# each of those calls, the two cores are oversubscribed: measured on the project machine, a
# 128³ forward projection took 1.3 s instead of 0.75 s, and one run with another process busy
# on the second core took 24 s, because OpenBLAS threads spin while they wait for a core.
#
# :func:`single_threaded_blas` sets every loaded BLAS library (numpy's and scipy's OpenBLAS, or
# MKL, BLIS...) to one thread for the duration of a block and restores the previous setting
# afterwards. Finding the libraries and calling their thread setters is
# `threadpoolctl <https://github.com/joblib/threadpoolctl>`_'s job (the library scikit-learn and
# numpy's own docs use for this); gcomreg adds only what threadpoolctl leaves to the caller: the
# setting is process-wide (these BLAS builds have no per-thread setting), so nested and
# concurrent blocks are reference-counted and the first to enter / last to leave sets and
# restores, whichever threads those are. (threadpoolctl ≥ 3.6 lets only one "controlling" thread
# change a process-wide OpenBLAS pool and silently ignores the others; since every change made
# here is serialised by one lock, each one first hands that control to the thread making it.)
# Where no BLAS library is found it does nothing.

_LOCK = threading.Lock()
_DEPTH = 0
_LIMITER: Any = None  # threadpoolctl's limiter of the outermost block: restores the saved limits
_CONTROLLER: ThreadpoolController | None = None  # found on first use (threadpoolctl imported then)


def _controller() -> ThreadpoolController:
    """The BLAS libraries loaded in this process (found once: numpy and scipy load theirs at import)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS, loaded before the look-up)
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


def _take_control() -> None:
    """Let this thread change OpenBLAS's process-wide pool (see the module docstring)."""
    import threadpoolctl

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


# ---- Signals -----------------------------------------------------------------------------------
#
# Signals: SIGINT, SIGTERM and SIGHUP end a command cleanly (docs/reliability.md, "Signals").
#
# SIGTERM is what ``timeout``, SLURM and ``docker stop`` send; SIGHUP what a closed terminal or an
# ended SSH session sends; SIGINT is Ctrl-C. All three are handled alike: the handler raises
# :class:`Interrupted` (a :class:`KeyboardInterrupt`) in the main thread, so every writer's
# ``with atomic_path(...)``, ``atomic_folder(...)`` and ``output_transaction(...)`` unwinds and
# removes its temporary files and folders, and the CLI prints one ``Error:`` line and exits with
# 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP).
#
# * Inside :func:`critical` (a finished output being renamed into place, a temporary being made)
#   the signal waits until the section ends, so no output is left half-renamed and no temporary
#   unknown to its clean-up.
# * Only the first signal is acted on; later ones are ignored, so the clean-up is not cut short.
# * :meth:`SignalHandlers.install` leaves alone a signal whose handler someone else chose: one
#   ignored (``nohup`` ignores SIGHUP; a shell's background job ignores SIGINT; the workflow's
#   workers ignore SIGINT) or handled by a Python handler that is not gcomreg's. It takes over
#   from the default action, Python's Ctrl-C handler and an outer gcomreg set (the workflow
#   runner's inside the CLI's), which it gives back on :meth:`SignalHandlers.restore`.
# * Handlers live in the main thread only; elsewhere (a Dask worker thread) nothing is installed.
#
# Standard library only, imported by the CLI's entry point at start-up.

#: The signals that end a command cleanly (SIGHUP where the system has it).
HANDLED: tuple[int, ...] = tuple(int(getattr(signal, n)) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15, ``signal 99`` for a number the system does not name."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """The process was asked to stop by signal ``signum`` (SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal_name(self.signum)

    @property
    def exit_status(self) -> int:
        """The shell's convention: 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP)."""
        return 128 + self.signum

    def __str__(self) -> str:
        return f"interrupted by {self.name}"


_active_handlers: list[SignalHandlers] = []  # installed sets, innermost last
_critical_depth = 0  # critical sections open in the main thread


def _is_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class SignalHandlers:
    """Handlers turning ``signals`` into ``exception(signum)`` raised in the main thread.

    ``pending`` is the first signal received (None before); after it every signal is ignored.
    ``quiet`` ignores signals altogether (set while cleaning up).
    """

    def __init__(self, *, exception: type[Interrupted] = Interrupted, signals: tuple[int, ...] = HANDLED) -> None:
        self.exception = exception
        self.signals = signals
        self.pending: int | None = None
        self.quiet = False
        self.raised = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: object) -> None:
        if self.quiet or self.pending is not None:
            return  # a second signal: the clean-up of the first goes on
        self.pending = signum
        if _critical_depth == 0:
            self.raised = True
            raise self.exception(signum)

    def install(self) -> SignalHandlers:
        """Take over the signals (main thread only); returns ``self``."""
        if not _is_main_thread():
            return self
        for sig in self.signals:
            old = signal.getsignal(sig)
            ours = isinstance(getattr(old, "__self__", None), SignalHandlers)
            if not (ours or old in (signal.SIG_DFL, signal.default_int_handler)):
                continue  # ignored on purpose, or someone else's handler
            self._old[sig] = old
            signal.signal(sig, self._handler)
        _active_handlers.append(self)
        return self

    def restore(self) -> None:
        """Give the signals back to their earlier handlers; a signal arriving meanwhile is ignored."""
        self.quiet = True
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
        if self in _active_handlers:
            _active_handlers.remove(self)
        if self.pending is not None:  # the outer sets take the process as interrupted already
            for outer in _active_handlers:
                if outer.pending is None:
                    outer.pending, outer.raised = self.pending, True

    def raise_pending(self) -> None:
        """Raise the signal that arrived inside a critical section, once."""
        if self.pending is not None and not self.raised and not self.quiet:
            self.raised = True
            raise self.exception(self.pending)


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """A section a signal must not cut (renaming outputs into place, making a temporary): a
    signal arriving inside is raised when the outermost section ends. Outside the main thread,
    where no handler runs, it does nothing."""
    global _critical_depth
    if not _is_main_thread():
        yield
        return
    _critical_depth += 1
    try:
        yield
    finally:
        _critical_depth -= 1
    if _critical_depth == 0 and _active_handlers:
        _active_handlers[-1].raise_pending()
