"""Python step functions for tests/cli/test_signals.py: steps that are stopped by a signal
in the middle of writing an output."""

from __future__ import annotations

import os
import time
from pathlib import Path

from gcomreg.io.atomic import atomic_path


def write_slowly(ctx) -> None:
    """Write ``params["pidfile"]`` (this worker's pid), then hold ``params["side"]/side.txt`` half
    written (its temporary beside it) for ``params["sleep"]`` seconds, creating ``params["started"]``
    once the temporary exists; then write the declared outputs."""
    Path(ctx.params["pidfile"]).write_text(f"{os.getpid()}\n")
    with atomic_path(Path(ctx.params["side"]) / "side.txt") as tmp:
        tmp.write_text("half written\n")
        Path(ctx.params["started"]).write_text("the temporary exists\n")
        t0 = time.monotonic()
        while time.monotonic() - t0 < float(ctx.params["sleep"]):
            time.sleep(0.05)
    for out in ctx.outputs.values():
        Path(out).write_text("done\n")
