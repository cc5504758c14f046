"""Python step functions that misbehave on purpose, for tests/workflow/test_hostile_workflows.py.

Each writes its worker's pid to ``params["pidfile"]`` when given (so a test can check that the
worker is gone) and appends its step id to ``params["log"]``.
"""

from __future__ import annotations

import ctypes
import os
import time
from pathlib import Path

from gcomreg.errors import InputError
from gcomreg.io.atomic import atomic_write_text


def _start(ctx) -> None:
    log = ctx.params.get("log")
    if log:
        with open(log, "a", encoding="utf-8") as f:
            f.write(ctx.step_id + "\n")
    pidfile = ctx.params.get("pidfile")
    if pidfile:
        Path(pidfile).write_text(f"{os.getpid()}\n")


def _write_outputs(ctx, text: str) -> None:
    for out in ctx.outputs.values():
        for p in out if isinstance(out, list) else [out]:
            atomic_write_text(p, text)


def segfault_once(ctx) -> None:
    """Crash the worker with SIGSEGV the first time (creating ``params["marker"]``)."""
    _start(ctx)
    marker = Path(ctx.params["marker"])
    if not marker.exists():
        marker.write_text("crashed once\n")
        ctypes.string_at(0)  # reads address 0: SIGSEGV
    _write_outputs(ctx, "survived a segfault\n")


def sleep_then_write(ctx) -> None:
    """Sleep ``params["sleep"]`` seconds, then write every output (and ``params["late"]``)."""
    _start(ctx)
    time.sleep(float(ctx.params["sleep"]))
    late = ctx.params.get("late")
    if late:
        Path(late).write_text("written after the sleep\n")
    _write_outputs(ctx, str(ctx.params.get("text", "slept")) + "\n")


def write_then_maybe_fail(ctx) -> None:
    """Write ``params["text"]`` to every output, then fail if ``params["fail"]``."""
    _start(ctx)
    _write_outputs(ctx, str(ctx.params["text"]) + "\n")
    if ctx.params.get("fail"):
        raise InputError("failing after writing the outputs")


def copy_input(ctx) -> None:
    """Output ``out``: the bytes of input ``data`` (any file), prefixed by the step id."""
    _start(ctx)
    data = ctx.inputs["data"]
    body = data.read_bytes() if data.is_file() else b"folder"
    atomic_write_text(ctx.outputs["out"], f"{ctx.step_id}:{len(body)}\n")


def write_beside(ctx) -> None:
    """Write output ``out`` and an undeclared ``<stem>.json`` sidecar beside it."""
    _start(ctx)
    out = ctx.outputs["out"]
    atomic_write_text(out, "data\n")
    atomic_write_text(out.with_name(out.name.split(".")[0] + ".json"), '{"sidecar": 1}\n')


def litter_then_die_once(ctx) -> None:
    """First attempt: write a stray file beside the output, then kill the worker."""
    _start(ctx)
    out = ctx.outputs["out"]
    marker = Path(ctx.params["marker"])
    if not marker.exists():
        marker.write_text("died once\n")
        atomic_write_text(out.with_name("stray.txt"), "from the attempt that died\n")
        os._exit(9)
    atomic_write_text(out, "second attempt\n")
