"""Small timing helpers shared by the benchmark modules."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

from gcomreg.studies.common import md_table as _md_table


def median_time(fn: Callable[[], Any], *, repeat: int = 5, warmup: int = 1) -> tuple[float, float, float]:
    """(median, min, max) wall-clock seconds of ``fn()`` over ``repeat`` runs after ``warmup``."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts)


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table, floats to 3 significant digits (the studies' table, ``None`` as "–")."""
    return _md_table(header, rows, digits=3)
