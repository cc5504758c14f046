"""Executors: where steps run. A local process pool, or a Dask distributed scheduler.

An executor takes :class:`~gcomreg.workflow.worker.StepTask` objects and gives back
:class:`~gcomreg.workflow.worker.StepOutcome` objects as they finish; the runner decides
what to submit. Both send only :func:`~gcomreg.workflow.worker.run_step_task` and plain
data (file paths), and both retry a step once when its worker process dies:

* :class:`LocalExecutor` runs up to ``jobs`` steps at a time, each in a worker process it
  tracks by itself (``forkserver`` start method where available, else ``spawn``; the CLI is
  preloaded so a new worker starts in milliseconds). A worker that dies fails only its own
  step, which is retried once on a new worker; a step over its time limit has its worker
  killed; an interrupt kills every worker. With ``jobs > 1`` each worker gets
  ``GCOMREG_THREADS = CPUs // jobs`` unless the variable is already set, so parallel steps do
  not oversubscribe the cores.
* :class:`DaskExecutor` submits to a running ``distributed`` scheduler with ``retries=1``;
  the output folder must be on storage every worker sees at the same path. Dask itself
  reschedules a task whose worker died (up to ``distributed.scheduler.allowed-failures``).
  A step over its time limit, and every step in flight on an interrupt, is cancelled; a
  Dask worker cannot stop a task's thread, but what such a step writes stays in its staging
  folder, which the runner discards (see :mod:`gcomreg.workflow.runner`).
  ``dask`` is imported only here, only when used: the runner works without it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

from gcomreg._helpers import Interrupted, SignalHandlers, critical, default_threads
from gcomreg.workflow.errors import WorkflowError
from gcomreg.workflow.worker import StepOutcome, StepTask, run_step_task

__all__ = [
    "DASK_HINT",
    "DaskExecutor",
    "DaskUnavailableError",
    "Executor",
    "LocalExecutor",
    "dask_address",
]

DASK_HINT = 'pip install "gcomreg[dask]"'
#: How many attempts a step gets when its worker process dies.
MAX_ATTEMPTS = 2
#: Seconds to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 10.0


class DaskUnavailableError(WorkflowError):
    """``--scheduler`` was given but ``dask.distributed`` cannot be imported."""


def _failed(task: StepTask, message: str) -> StepOutcome:
    return StepOutcome.not_run(task, message)


class Executor(ABC):
    """Runs step tasks; ``capacity`` is how many the runner keeps in flight at once."""

    description: str = ""
    capacity: int = 1

    @abstractmethod
    def submit(self, task: StepTask) -> None:
        """Start (or queue) one task."""

    @abstractmethod
    def wait(self, timeout: float | None) -> list[StepOutcome]:
        """Outcomes of tasks that finished (at least one unless ``timeout`` passed first)."""

    @abstractmethod
    def close(self, *, cancel: bool = False) -> None:
        """Release the workers; ``cancel`` stops running steps too (interrupt)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(cancel=exc[0] is not None)


def _init_local_worker(sys_path: list[str], threads: int | None) -> None:
    for entry in reversed(sys_path):
        if entry not in sys.path:
            sys.path.insert(0, entry)
    if threads is not None and "GCOMREG_THREADS" not in os.environ:
        os.environ["GCOMREG_THREADS"] = str(threads)


def _die_with_parent() -> None:
    """Linux: have the kernel kill this process when the process that forked it ends.

    Workers are forked by the multiprocessing fork server, which exits when the runner
    does (even after ``kill -9``); so a worker never outlives its runner.
    """
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        parent = os.getppid()
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:  # the parent ended before the request took effect
            os._exit(1)


def _watch_lifeline(life: multiprocessing.connection.Connection) -> None:
    """Kill this worker's process group as soon as the runner's end of ``life`` closes."""
    with contextlib.suppress(Exception):
        life.poll(None)  # the runner never writes: this returns at EOF, when the runner is gone
    with contextlib.suppress(Exception):
        os.killpg(os.getpgid(0), signal.SIGKILL)  # type: ignore[attr-defined,unused-ignore]
    os._exit(1)


def _local_worker_main(
    conn: multiprocessing.connection.Connection,
    life: multiprocessing.connection.Connection,
    sys_path: list[str],
    threads: int | None,
) -> None:
    """A local worker: run the tasks sent over ``conn`` one at a time until told to stop.

    The worker is its own process group (the runner ends it and anything it started with
    one ``killpg``) and ignores SIGINT: a Ctrl-C in the terminal reaches the runner only,
    which then ends the workers itself. A thread watches ``life``, a pipe only the runner
    holds open: when the runner ends in any way (``kill -9`` included), the worker and
    everything it started are killed at once, so no step writes after its runner has gone.

    SIGTERM or SIGHUP sent to the worker itself (``kill PID``, a scheduler signalling every
    process of a job) ends its step as the CLI ends a command (:mod:`gcomreg._helpers`): the step's
    temporaries are removed, the step is reported as failed with ``interrupted by SIGTERM``
    (exit 128 + n), and the worker then exits with that status.
    """
    with contextlib.suppress(OSError, AttributeError):
        os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    handlers = SignalHandlers().install()  # SIGTERM, SIGHUP (SIGINT stays ignored)
    _die_with_parent()
    threading.Thread(target=_watch_lifeline, args=(life,), daemon=True, name="lifeline").start()
    try:
        _init_local_worker(sys_path, threads)
        while handlers.pending is None:
            try:
                task = conn.recv()
            except (EOFError, OSError):
                return
            if task is None:
                return
            try:
                outcome = run_step_task(task)
            except Interrupted as exc:  # the signal came after the step, while its outcome was made
                outcome = StepOutcome.not_run(task, str(exc))
            try:
                with critical():
                    conn.send(outcome)
            except (BrokenPipeError, OSError):
                return
    except Interrupted:
        pass  # a signal while idle (or starting): nothing of a step to clean up
    if handlers.pending is not None:
        sys.exit(128 + handlers.pending)


def _mp_context(preload: Sequence[str]) -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["gcomreg.workflow.executors", *preload])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - Windows


def _death_message(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (out of memory?)" if -exitcode == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exited with status {exitcode} without reporting"


@dataclasses.dataclass
class _LocalWorker:
    """One worker process, its end of the pipe, and the task it runs (None when idle)."""

    process: Any
    conn: multiprocessing.connection.Connection
    lifeline: multiprocessing.connection.Connection | None = None
    task: StepTask | None = None
    started: float = 0.0  # time.monotonic() when the task was handed over


class LocalExecutor(Executor):
    """Up to ``jobs`` worker processes on this machine, each running one step at a time.

    The runner knows which worker runs which step, so a fault stays in its step:

    * a worker that dies (``os._exit``, a segfault, the out-of-memory killer) fails only the
      step it was running; that step is submitted once more on a new worker
      (``MAX_ATTEMPTS`` in all), every other step keeps its worker and its attempt count;
    * a step running longer than its ``timeout_s`` has its worker (process group) killed and
      fails with ``timed out`` (no retry: a hang would hang again);
    * :meth:`close` with ``cancel`` kills every worker at once (interrupts); without, it lets
      idle workers exit.

    Workers are forked by a ``forkserver`` (else ``spawn``) with ``preload`` modules (the CLI
    entry point's) imported once, so a new worker starts in milliseconds; they start only when
    a step has to run. With ``jobs > 1`` each gets ``GCOMREG_THREADS = CPUs // jobs`` unless the
    variable is already set.
    """

    def __init__(self, jobs: int = 1, *, preload: Sequence[str] = ()) -> None:
        if jobs < 1:
            raise WorkflowError(f"--jobs must be at least 1, got {jobs}")
        self.jobs = jobs
        self.capacity = jobs
        self.description = f"local process pool ({jobs} job{'s' if jobs > 1 else ''})"
        self._threads = max(1, default_threads() // jobs) if jobs > 1 else None
        self._preload = tuple(preload)
        self._ctx: multiprocessing.context.BaseContext | None = None
        self._workers: list[_LocalWorker] = []
        self._queue: list[StepTask] = []
        self._pending: list[StepOutcome] = []

    def _start_worker(self) -> _LocalWorker:
        if self._ctx is None:
            self._ctx = _mp_context(self._preload)
        parent, child = self._ctx.Pipe(duplex=True)
        life_r, life_w = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(  # type: ignore[attr-defined]
            target=_local_worker_main,
            args=(child, life_r, list(sys.path), self._threads),
            name="gcomreg-step-worker",
            daemon=True,
        )
        proc.start()
        child.close()
        life_r.close()
        worker = _LocalWorker(process=proc, conn=parent, lifeline=life_w)
        self._workers.append(worker)
        return worker

    def _dispatch(self) -> list[StepOutcome]:
        """Hand queued tasks to idle workers, starting workers up to ``jobs``."""
        failed: list[StepOutcome] = []
        lost = 0  # workers found dead before they took a task (not the task's fault)
        while self._queue:
            worker = next((w for w in self._workers if w.task is None), None)
            if worker is not None and not worker.process.is_alive():
                self._kill(worker)  # an idle worker died (say, the OOM killer chose it)
                continue
            if worker is None:
                if len(self._workers) >= self.jobs:
                    return failed
                try:
                    worker = self._start_worker()
                except OSError as exc:
                    task = self._queue.pop(0)
                    failed.append(_failed(task, f"could not start a worker process ({exc})"))
                    continue
            task = self._queue.pop(0)
            try:
                worker.conn.send(task)
            except (BrokenPipeError, OSError) as exc:
                self._kill(worker)
                lost += 1
                if lost > 3 * self.jobs:
                    failed.append(_failed(task, f"no worker process would take it ({exc})"))
                else:
                    self._queue.insert(0, task)
                continue
            except Exception as exc:  # e.g. a task that cannot be pickled
                failed.append(_failed(task, f"could not be sent to a worker ({type(exc).__name__}: {exc})"))
                continue
            worker.task = task
            worker.started = time.monotonic()
        return failed

    def submit(self, task: StepTask) -> None:
        self._queue.append(task)
        self._pending.extend(self._dispatch())

    def _kill(self, worker: _LocalWorker) -> None:
        """End ``worker``'s process group now, and forget the worker."""
        proc = worker.process
        with contextlib.suppress(ProcessLookupError, PermissionError, OSError):
            if proc.pid is not None and hasattr(os, "killpg"):
                os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            proc.kill()
        with contextlib.suppress(Exception):
            proc.join(2.0)
        with contextlib.suppress(Exception):
            worker.conn.close()
        if worker.lifeline is not None:
            with contextlib.suppress(Exception):
                worker.lifeline.close()
        if worker in self._workers:
            self._workers.remove(worker)

    def _crashed(self, worker: _LocalWorker) -> StepOutcome | None:
        task = worker.task
        assert task is not None
        with contextlib.suppress(Exception):
            worker.process.join(1.0)
        why = _death_message(worker.process.exitcode)
        self._kill(worker)
        if task.attempt < MAX_ATTEMPTS:
            self._queue.insert(0, dataclasses.replace(task, attempt=task.attempt + 1))
            return None
        return _failed(task, f"its worker process died on all {MAX_ATTEMPTS} attempts ({why})")

    def wait(self, timeout: float | None) -> list[StepOutcome]:
        outcomes, self._pending = list(self._pending), []
        busy = [w for w in self._workers if w.task is not None]
        if not busy:
            return outcomes + self._dispatch()
        now = time.monotonic()
        limit = timeout
        for w in busy:
            if w.task is not None and w.task.timeout_s is not None:
                left = max(0.0, w.started + w.task.timeout_s - now)
                limit = left if limit is None else min(limit, left)
        if outcomes:
            limit = 0.0
        waitables: list[Any] = [w.conn for w in busy] + [w.process.sentinel for w in busy]
        ready = set(multiprocessing.connection.wait(waitables, timeout=limit))
        for w in busy:
            task = w.task
            assert task is not None
            if w.conn in ready or w.process.sentinel in ready:
                try:
                    if w.conn.poll():
                        outcomes.append(w.conn.recv())
                        w.task = None
                        continue
                except (EOFError, OSError):
                    pass
                except Exception as exc:  # an outcome that cannot be unpickled
                    outcomes.append(_failed(task, f"sent back an unreadable result ({exc})"))
                    self._kill(w)
                    continue
                if w.process.sentinel in ready or not w.process.is_alive():
                    crash = self._crashed(w)
                    if crash is not None:
                        outcomes.append(crash)
                continue
            if task.timeout_s is not None and time.monotonic() - w.started >= task.timeout_s:
                self._kill(w)
                outcomes.append(
                    dataclasses.replace(
                        _failed(task, f"timed out after {task.timeout_s:g} s (its time limit)"),
                        started=time.time() - (time.monotonic() - w.started),
                        seconds=time.monotonic() - w.started,
                    )
                )
        return outcomes + self._dispatch()

    def close(self, *, cancel: bool = False) -> None:
        self._queue.clear()
        workers, self._workers = list(self._workers), []
        if cancel:
            for w in workers:  # first signal every group, then reap: the end is immediate
                with contextlib.suppress(ProcessLookupError, PermissionError, OSError):
                    if w.process.pid is not None and hasattr(os, "killpg"):
                        os.killpg(w.process.pid, signal.SIGKILL)
            for w in workers:
                self._workers.append(w)
                self._kill(w)
            self._workers = []
            return
        for w in workers:
            with contextlib.suppress(Exception):
                w.conn.send(None)
        for w in workers:
            with contextlib.suppress(Exception):
                w.process.join(5.0)
            if w.process.is_alive():
                self._workers.append(w)
                self._kill(w)
            with contextlib.suppress(Exception):
                w.conn.close()
            if w.lifeline is not None:
                with contextlib.suppress(Exception):
                    w.lifeline.close()
        self._workers = []


def dask_address(address: str) -> str:
    """``dask://host:port`` → ``tcp://host:port``; other scheduler addresses unchanged."""
    if address.startswith("dask://"):
        return "tcp://" + address[len("dask://") :]
    if "://" not in address:
        return "tcp://" + address
    return address


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise DaskUnavailableError(f"--scheduler needs the optional dependency dask[distributed]: {DASK_HINT}") from exc
    return distributed


class DaskExecutor(Executor):
    """Steps submitted to a running Dask distributed scheduler at ``address``.

    Each step is one task (``retries=1``); results (status, timings, messages, output
    digests) come back as :class:`StepOutcome`. ``jobs`` caps the steps in flight (default:
    no cap; the scheduler queues them). The cluster is not ours: closing only disconnects.
    """

    def __init__(self, address: str, *, jobs: int | None = None, timeout_s: float | None = None) -> None:
        distributed = _import_distributed()
        self._distributed = distributed
        self.address = dask_address(address)
        try:
            self._client = distributed.Client(
                self.address, timeout=f"{timeout_s or CONNECT_TIMEOUT_S}s", set_as_default=False
            )
        except (OSError, TimeoutError) as exc:
            raise WorkflowError(f"cannot connect to the Dask scheduler at {self.address} ({exc})") from exc
        workers = self._client.nthreads()
        self.capacity = jobs if jobs is not None else 1_000_000
        self.description = f"Dask scheduler {self.address} ({len(workers)} workers, {sum(workers.values())} threads)"
        self._token = uuid.uuid4().hex[:8]
        self._futures: dict[Any, StepTask] = {}
        self._submitted: dict[Any, float] = {}
        self._finished = threading.Event()  # set by Dask's callback thread when a step ends

    def submit(self, task: StepTask) -> None:
        key = f"gcomreg-step-{self._token}-{task.run_index}-{uuid.uuid4().hex[:12]}"
        fut = self._client.submit(run_step_task, task, key=key, pure=False, retries=1)
        self._futures[fut] = task
        self._submitted[fut] = time.monotonic()
        fut.add_done_callback(lambda _: self._finished.set())

    def _timed_out(self) -> list[StepOutcome]:
        """Cancel steps over their time limit (counted from submission: queueing included)."""
        now = time.monotonic()
        out: list[StepOutcome] = []
        for fut, task in list(self._futures.items()):
            if task.timeout_s is None or fut.done():
                continue
            if now - self._submitted[fut] >= task.timeout_s:
                with contextlib.suppress(Exception):
                    self._client.cancel([fut], force=True)
                del self._futures[fut]
                del self._submitted[fut]
                out.append(_failed(task, f"timed out after {task.timeout_s:g} s (its time limit; cancelled on Dask)"))
        return out

    def wait(self, timeout: float | None) -> list[StepOutcome]:
        if not self._futures:
            return []
        now = time.monotonic()
        for fut, task in self._futures.items():
            if task.timeout_s is not None:
                left = max(0.0, self._submitted[fut] + task.timeout_s - now)
                timeout = left if timeout is None else min(timeout, left)
        if not any(f.done() for f in self._futures):
            self._finished.wait(timeout)
        self._finished.clear()
        outcomes: list[StepOutcome] = self._timed_out()
        for fut in [f for f in self._futures if f.done()]:
            self._submitted.pop(fut, None)
            task = self._futures.pop(fut)
            if fut.status == "finished":
                outcomes.append(fut.result())
            elif fut.status == "cancelled":
                outcomes.append(_failed(task, "cancelled by the Dask scheduler"))
            else:
                exc = fut.exception()
                outcomes.append(_failed(task, f"failed on Dask ({type(exc).__name__}: {exc})"))
        return outcomes

    def close(self, *, cancel: bool = False) -> None:
        if cancel and self._futures:
            with contextlib.suppress(Exception):
                self._client.cancel(list(self._futures), force=True)
        self._futures.clear()
        with contextlib.suppress(Exception):
            self._client.close()
