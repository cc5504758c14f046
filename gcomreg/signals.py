"""Signals: SIGINT, SIGTERM and SIGHUP end a command cleanly (docs/reliability.md, "Signals").

SIGTERM is what ``timeout``, SLURM and ``docker stop`` send; SIGHUP what a closed terminal or an
ended SSH session sends; SIGINT is Ctrl-C. All three are handled alike: the handler raises
:class:`Interrupted` (a :class:`KeyboardInterrupt`) in the main thread, so every writer's
``with atomic_path(...)``, ``atomic_folder(...)`` and ``output_transaction(...)`` unwinds and
removes its temporary files and folders, and the CLI prints one ``Error:`` line and exits with
128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP).

* Inside :func:`critical` (a finished output being renamed into place, a temporary being made)
  the signal waits until the section ends, so no output is left half-renamed and no temporary
  unknown to its clean-up.
* Only the first signal is acted on; later ones are ignored, so the clean-up is not cut short.
* :meth:`SignalHandlers.install` leaves alone a signal whose handler someone else chose: one
  ignored (``nohup`` ignores SIGHUP; a shell's background job ignores SIGINT; the workflow's
  workers ignore SIGINT) or handled by a Python handler that is not gcomreg's. It takes over
  from the default action, Python's Ctrl-C handler and an outer gcomreg set (the workflow
  runner's inside the CLI's), which it gives back on :meth:`SignalHandlers.restore`.
* Handlers live in the main thread only; elsewhere (a Dask worker thread) nothing is installed.

Standard library only, imported by the CLI's entry point at start-up.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["HANDLED", "Interrupted", "SignalHandlers", "critical", "signal_name"]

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


_active: list[SignalHandlers] = []  # installed sets, innermost last
_depth = 0  # critical sections open in the main thread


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
        if _depth == 0:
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
        _active.append(self)
        return self

    def restore(self) -> None:
        """Give the signals back to their earlier handlers; a signal arriving meanwhile is ignored."""
        self.quiet = True
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
        if self in _active:
            _active.remove(self)
        if self.pending is not None:  # the outer sets take the process as interrupted already
            for outer in _active:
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
    global _depth
    if not _is_main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
    if _depth == 0 and _active:
        _active[-1].raise_pending()
