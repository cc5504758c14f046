"""What runs inside a worker process: one step, its captured output, its output digests.

:func:`run_step_task` is the only function the executors send to workers (a local process
pool or Dask). It runs a command step through the CLI's entry point
(``gcomreg.cli.main:main(argv)``, the code a shell user runs) or a python step's
``module:function(ctx)``, captures everything the step prints into its log file, checks
that every declared output was written, and returns a :class:`StepOutcome` (status, exit
code, message, wall-clock start/end, output digests). The step writes into its attempt's
staging folder; the runner moves the outputs into place when the step succeeded and discards
the folder otherwise. Data travel as file paths only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import logging
import os
import shutil
import socket
import sys
import threading
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcomreg._helpers import Interrupted
from gcomreg.errors import GcomregError
from gcomreg.io.atomic import atomic_write_text
from gcomreg.workflow.hashing import FileDigest, HashCache, code_fingerprint

__all__ = ["StepContext", "StepOutcome", "StepTask", "resolve_callable", "run_step_task"]

PathValue = Path | list[Path]


@dataclass(frozen=True)
class StepContext:
    """What a python step's function receives (its only argument).

    ``inputs``/``outputs`` map the declared names to absolute paths (a list where the
    workflow declared or referenced several); ``params`` are the step's interpolated
    ``params``; ``matrix`` is this expansion's combination (empty for a plain step);
    ``input_matrix[name]`` gives, for an input written as one reference to a matrix step
    (``${recon.image}``), the combination that produced each path, in the same order.
    ``out_dir`` is the run's output folder. ``outputs`` point into this attempt's staging
    folder (mirroring the output folder), whose files the runner moves into place when the
    function returned; the folders holding them exist when the function is called. Write
    every output (and anything written beside it) there, atomically
    (:func:`gcomreg.io.atomic.atomic_path`); print freely, the text goes to the step's log.
    """

    step_id: str
    inputs: dict[str, PathValue]
    outputs: dict[str, PathValue]
    params: dict[str, Any]
    matrix: dict[str, Any]
    input_matrix: dict[str, list[dict[str, Any]]]
    out_dir: Path


@dataclass(frozen=True)
class StepTask:
    """Everything a worker needs to run one step; plain data, picklable, paths absolute.

    ``run_index`` and ``step_id`` identify the step in the runner; ``entry_point`` is the
    ``module:function`` that runs a command line; ``code`` is the runner's code fingerprint
    (a worker with other gcomreg code refuses the step); ``attempt`` counts from 1.
    ``outputs`` (and the output paths in ``argv``) point into ``stage_dir``, this attempt's
    staging folder: the runner moves what the step wrote into place only after it succeeded.
    ``timeout_s`` is the step's time limit (enforced by the executor), None for none.
    """

    run_index: int
    step_id: str
    kind: str
    target: str
    entry_point: str
    argv: list[str]
    params: dict[str, Any]
    inputs: dict[str, str | list[str]]
    outputs: dict[str, str | list[str]]
    matrix: dict[str, Any]
    input_matrix: dict[str, list[dict[str, Any]]]
    out_dir: str
    log_path: str
    code: str
    python_path: list[str] = field(default_factory=list)
    attempt: int = 1
    timeout_s: float | None = None
    stage_dir: str = ""

    def output_paths(self) -> list[Path]:
        out: list[Path] = []
        for v in self.outputs.values():
            out.extend(Path(x) for x in (v if isinstance(v, list) else [v]))
        return out


@dataclass(frozen=True)
class StepOutcome:
    """The result of one attempt at a step.

    ``started``/``ended`` are wall-clock seconds since the epoch (comparable across
    processes on one machine), ``seconds`` the step's own duration. ``outputs`` maps each
    declared output path to its digest (only when ``ok``); ``digests`` are the file digests
    computed, for the runner's hash cache. ``worker`` is ``host:pid``.
    """

    run_index: int
    step_id: str
    ok: bool
    exit_code: int | None
    message: str
    started: float
    ended: float
    seconds: float
    worker: str
    attempt: int
    outputs: dict[str, str] = field(default_factory=dict)
    digests: dict[str, FileDigest] = field(default_factory=dict)

    @classmethod
    def of(
        cls, task: StepTask, exit_code: int | None, message: str, *, times: tuple[float, float, float], worker: str
    ) -> StepOutcome:
        """The outcome of an attempt at ``task``: ok when ``exit_code`` is 0 (the message then
        dropped); ``times``: ``(started, ended, seconds)``. No outputs (the caller adds them)."""
        ok = exit_code == 0
        started, ended, seconds = times
        return cls(
            run_index=task.run_index,
            step_id=task.step_id,
            ok=ok,
            exit_code=exit_code,
            message="" if ok else message,
            started=started,
            ended=ended,
            seconds=seconds,
            worker=worker,
            attempt=task.attempt,
        )

    @classmethod
    def not_run(cls, task: StepTask, message: str, *, worker: str = "") -> StepOutcome:
        """A failed attempt whose step never ran (refused, withdrawn, lost): no time, no outputs."""
        now = time.time()
        return cls.of(task, None, message, times=(now, now, 0.0), worker=worker)


_STEP_LOCK = threading.Lock()  # steps capture the process's stdout/stderr: one at a time


class _CurrentStderrHandler(logging.StreamHandler):  # type: ignore[type-arg,unused-ignore]
    """A logging handler writing to whatever ``sys.stderr`` is now (each step's capture)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.setStream(sys.stderr)
        super().emit(record)


def _ensure_logging() -> None:
    root = logging.getLogger()
    if not root.handlers:
        handler = _CurrentStderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)


def resolve_callable(target: str) -> Any:
    """``"package.module:function"`` → the function (imported now)."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def _error_line(text: str) -> str:
    for line in reversed(text.splitlines()):
        if line.startswith("Error: "):
            return line[len("Error: ") :].strip()
    return ""


def _run(task: StepTask, buf: io.StringIO) -> tuple[int, str]:
    """Run the step with output captured into ``buf``: (exit code, failure message)."""
    if task.kind == "command":
        entry = resolve_callable(task.entry_point)
        code = int(entry(list(task.argv)))
        if code == 0:
            return 0, ""
        return code, _error_line(buf.getvalue()) or f"exit status {code}"
    for entry in task.python_path:
        if entry not in sys.path:
            sys.path.insert(0, entry)
    fn = resolve_callable(task.target)

    def paths(v: str | list[str]) -> PathValue:
        return [Path(x) for x in v] if isinstance(v, list) else Path(v)

    ctx = StepContext(
        step_id=task.step_id,
        inputs={k: paths(v) for k, v in task.inputs.items()},
        outputs={k: paths(v) for k, v in task.outputs.items()},
        params=dict(task.params),
        matrix=dict(task.matrix),
        input_matrix={k: list(v) for k, v in task.input_matrix.items()},
        out_dir=Path(task.out_dir),
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fn(ctx)
        finally:
            for w in caught:
                buf.write(f"Warning: {w.message}\n")
    return 0, ""


def run_step_task(task: StepTask) -> StepOutcome:
    """Run one step in this process and report how it went (never raises for step errors)."""
    with _STEP_LOCK:
        return _run_locked(task)


def _run_locked(task: StepTask) -> StepOutcome:
    _ensure_logging()
    started = time.time()
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    outputs = task.output_paths()
    if task.stage_dir and not os.path.isdir(task.stage_dir):
        # the runner withdrew this attempt (interrupted or timed out) before it started
        return StepOutcome.not_run(task, "withdrawn by the runner before it started", worker=worker)
    if task.stage_dir and task.attempt > 1:  # what a crashed earlier attempt left: ours only
        for leftover in Path(task.stage_dir).iterdir():
            if leftover.is_dir() and not leftover.is_symlink():
                shutil.rmtree(leftover, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    leftover.unlink()
    for p in outputs:
        with contextlib.suppress(OSError):
            p.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    code: int | None
    here = code_fingerprint().text
    if here != task.code:
        code, message = (
            None,
            (f"this worker runs gcomreg {here}, the runner {task.code}; install the same gcomreg on every worker"),
        )
    else:
        try:
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                code, message = _run(task, buf)
        except KeyboardInterrupt as exc:  # gcomreg._helpers.Interrupted: SIGTERM/SIGHUP to the worker
            code = int(getattr(exc, "exit_status", 130))
            message = str(exc) if isinstance(exc, Interrupted) else "interrupted"
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
            message = f"exited with status {code}"
        except GcomregError as exc:
            code, message = 1, " ".join(str(exc).split())
            buf.write(f"Error: {message}\n")
        except Exception as exc:
            code, message = 1, f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            buf.write(traceback.format_exc())
    digests: dict[str, str] = {}
    cache = HashCache()
    if code == 0:
        for p in outputs:
            d = cache.digest(p)
            if d is None:
                code, message = 1, f"did not write its declared output {p}"
                break
            digests[str(p)] = d
    ok = code == 0
    if not ok:
        digests = {}  # the runner discards the staging folder: nothing of a failure is kept
    seconds = time.perf_counter() - t0
    ended = time.time()
    header = [
        f"step: {task.step_id}",
        f"attempt: {task.attempt}",
        f"worker: {worker}",
        ("command: gcomreg " + " ".join(task.argv)) if task.kind == "command" else f"python: {task.target}",
        *([f"staged in: {task.stage_dir}"] if task.stage_dir else []),
        f"exit: {code}" + (f" ({message})" if message else ""),
        f"seconds: {seconds:.3f}",
        "",
    ]
    with contextlib.suppress(OSError):
        atomic_write_text(task.log_path, "\n".join(header) + buf.getvalue())
    outcome = StepOutcome.of(task, code, message, times=(started, ended, seconds), worker=worker)
    return dataclasses.replace(outcome, outputs=digests, digests=cache.new_entries())
