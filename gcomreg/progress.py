"""The progress-callback protocol the numerical cores report through (no rich, no click).

A long computation takes ``progress: Progress | None`` and calls ``progress(stage, fraction)``
with ``fraction`` in [0, 1] as each stage advances; the CLI turns it into a rich progress bar
(gcomreg.cli.console.progress_bar), a workflow worker into nothing.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Progress", "progress_or_noop"]

#: ``progress(stage, fraction_done)``.
Progress = Callable[[str, float], None]


def _noop(stage: str, fraction: float) -> None:
    return None


def progress_or_noop(progress: Progress | None) -> Progress:
    """The callback, or one that does nothing."""
    return progress if progress is not None else _noop
