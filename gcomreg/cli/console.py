"""Terminal output shared by the subcommands: rich consoles, progress bars, warnings.

rich is imported when a console or a bar is made, not with this module: ``gcomreg --help`` and
``gcomreg CMD --help`` never draw with it (tests/cli/test_startup.py).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING

from gcomreg.errors import MethodWarning

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress, TaskID


__all__ = ["err_console", "out_console", "progress_bar", "route_warnings"]


def _console(*, stderr: bool) -> Console:
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    tty = bool(getattr(stream, "isatty", lambda: False)())
    # Files and pipes get wide lines instead of tables squeezed into 80 columns.
    return Console(stderr=stderr, highlight=False, soft_wrap=True, width=None if tty else 200)


def err_console() -> Console:
    """A rich console on the current stderr (progress, warnings, errors)."""
    return _console(stderr=True)


def out_console() -> Console:
    """A rich console on the current stdout (results)."""
    return _console(stderr=False)


def _showwarning(message, category, filename, lineno, file=None, line=None):
    text = str(message).replace("\n", " ")
    err_console().print(f"Warning: {text}", markup=False, highlight=False)


@contextlib.contextmanager
def route_warnings() -> Iterator[None]:
    """Show warnings as one ``Warning: ...`` line each on stderr (not Python's two-line form)."""
    old = warnings.showwarning
    warnings.showwarning = _showwarning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", MethodWarning)
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            yield
    finally:
        warnings.showwarning = old


class _Bar:
    """A progress callback ``(stage, fraction)`` that draws a rich bar after a short delay."""

    def __init__(self, progress: Progress | None, delay_s: float) -> None:
        self._progress = progress
        self._tasks: dict[str, TaskID] = {}
        self._t0 = time.monotonic()
        self._delay = delay_s
        self._started = False
        self._lock = threading.Lock()

    def __call__(self, stage: str, fraction: float) -> None:
        if self._progress is None:
            return
        with self._lock:
            self._update(stage, fraction)

    def _update(self, stage: str, fraction: float) -> None:
        assert self._progress is not None
        if not self._started:
            if time.monotonic() - self._t0 < self._delay and fraction < 1.0:
                return
            self._progress.start()
            self._started = True
        if stage not in self._tasks:
            self._tasks[stage] = self._progress.add_task(stage, total=1.0)
        self._progress.update(self._tasks[stage], completed=min(max(fraction, 0.0), 1.0))

    def stop(self) -> None:
        if self._progress is not None and self._started:
            self._progress.stop()


@contextlib.contextmanager
def progress_bar(*, enabled: bool = True, delay_s: float = 0.5) -> Iterator[_Bar]:
    """Yield a progress callback; the bar appears only if the work lasts more than ``delay_s``
    and stderr is a terminal (nothing is drawn in pipelines, logs or CI)."""
    show = enabled and sys.stderr.isatty()
    if show:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    prog = (
        Progress(
            TextColumn("{task.description:<14}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=err_console(),
            transient=True,
        )
        if show
        else None
    )
    bar = _Bar(prog, delay_s)
    try:
        yield bar
    finally:
        bar.stop()
