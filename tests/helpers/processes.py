"""Watching other processes from a test: is one alive, and waiting (polling) for a condition."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

#: How often :func:`wait_for` asks (s).
POLL_S = 0.05


def alive(pid: int) -> bool:
    """Is ``pid`` a live process (a zombie counts as gone)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return True
    return state not in ("Z", "X")


def wait_for(pred: Callable[[], object], timeout: float = 15.0) -> bool:
    """Ask ``pred`` every :data:`POLL_S` until it is true (``True``) or ``timeout`` seconds have
    passed (``False``)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(POLL_S)
    return False
