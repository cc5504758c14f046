"""Executors: where steps run. A local process pool, or a Dask distributed scheduler.

An executor takes :class:`~gcomreg.workflow.worker.StepTask` objects and gives back
:class:`~gcomreg.workflow.worker.StepOutcome` objects as they finish; the runner decides
what to submit. Both send only :func:`~gcomreg.workflow.worker.run_step_task` and plain
data (file paths), and both retry a step once when its worker process dies:

* :class:`LocalExecutor` runs up to ``jobs`` steps at a time in worker processes
  (``forkserver`` start method where available, else ``spawn``; the CLI is preloaded so a
  new worker starts in milliseconds). A killed worker breaks the pool
  (``BrokenProcessPool``): the pool is rebuilt and every step that was in it is submitted
  once more. With ``jobs > 1`` each worker gets ``GCOMREG_THREADS = CPUs // jobs`` unless
  the variable is already set, so parallel steps do not oversubscribe the cores.
* :class:`DaskExecutor` submits to a running ``distributed`` scheduler with ``retries=1``;
  the output folder must be on storage every worker sees at the same path. Dask itself
  reschedules a task whose worker died (up to ``distributed.scheduler.allowed-failures``).
  ``dask`` is imported only here, only when used: the runner works without it.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import multiprocessing
import os
import sys
import threading
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from gcomreg.parallel import default_threads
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
    now = time.time()
    return StepOutcome(
        run_index=task.run_index,
        step_id=task.step_id,
        ok=False,
        exit_code=None,
        message=message,
        started=now,
        ended=now,
        seconds=0.0,
        worker="",
        attempt=task.attempt,
    )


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


def _mp_context(preload: Sequence[str]) -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["gcomreg.workflow.worker", *preload])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - Windows


class LocalExecutor(Executor):
    """A pool of ``jobs`` worker processes on this machine, started when first needed.

    ``preload`` names modules to import once in the process that forks the workers (the
    CLI entry point's module), so each new worker starts with them loaded.
    """

    def __init__(self, jobs: int = 1, *, preload: Sequence[str] = ()) -> None:
        if jobs < 1:
            raise WorkflowError(f"--jobs must be at least 1, got {jobs}")
        self.jobs = jobs
        self.capacity = jobs
        self.description = f"local process pool ({jobs} job{'s' if jobs > 1 else ''})"
        self._threads = max(1, default_threads() // jobs) if jobs > 1 else None
        self._preload = tuple(preload)
        self._pool: cf.ProcessPoolExecutor | None = None
        self._futures: dict[cf.Future[StepOutcome], tuple[StepTask, cf.ProcessPoolExecutor]] = {}

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=_mp_context(self._preload),
                initializer=_init_local_worker,
                initargs=(list(sys.path), self._threads),
            )
        return self._pool

    def submit(self, task: StepTask) -> None:
        pool = self._ensure_pool()
        try:
            fut = pool.submit(run_step_task, task)
        except BrokenProcessPool:
            self._discard_pool(pool)
            pool = self._ensure_pool()
            fut = pool.submit(run_step_task, task)
        self._futures[fut] = (task, pool)

    def _discard_pool(self, pool: cf.ProcessPoolExecutor) -> None:
        if pool is self._pool:
            self._pool = None
        pool.shutdown(wait=False, cancel_futures=True)

    def wait(self, timeout: float | None) -> list[StepOutcome]:
        if not self._futures:
            return []
        done, _ = cf.wait(list(self._futures), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        outcomes: list[StepOutcome] = []
        retry: list[StepTask] = []
        for fut in done:
            task, pool = self._futures.pop(fut)
            try:
                outcomes.append(fut.result())
            except BrokenProcessPool:
                self._discard_pool(pool)
                if task.attempt < MAX_ATTEMPTS:
                    retry.append(dataclasses.replace(task, attempt=task.attempt + 1))
                else:
                    outcomes.append(
                        _failed(
                            task,
                            f"its worker process died (killed or crashed) "
                            f"on all {MAX_ATTEMPTS} attempts",
                        )
                    )
            except Exception as exc:  # e.g. a task that cannot be sent to the worker
                outcomes.append(
                    _failed(task, f"could not run in a worker ({type(exc).__name__}: {exc})")
                )
        for task in retry:
            self.submit(task)
        return outcomes

    def close(self, *, cancel: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if cancel:
            terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
            if terminate is not None:
                terminate()
            else:
                for proc in list(getattr(pool, "_processes", {}).values()):
                    with contextlib.suppress(Exception):
                        proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
        else:
            pool.shutdown(wait=True)
        self._futures.clear()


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
        raise DaskUnavailableError(
            f"--scheduler needs the optional dependency dask[distributed]: {DASK_HINT}"
        ) from exc
    return distributed


class DaskExecutor(Executor):
    """Steps submitted to a running Dask distributed scheduler at ``address``.

    Each step is one task (``retries=1``); results (status, timings, messages, output
    digests) come back as :class:`StepOutcome`. ``jobs`` caps the steps in flight (default:
    no cap; the scheduler queues them). The cluster is not ours: closing only disconnects.
    """

    def __init__(
        self, address: str, *, jobs: int | None = None, timeout_s: float | None = None
    ) -> None:
        distributed = _import_distributed()
        self._distributed = distributed
        self.address = dask_address(address)
        try:
            self._client = distributed.Client(
                self.address, timeout=f"{timeout_s or CONNECT_TIMEOUT_S}s", set_as_default=False
            )
        except (OSError, TimeoutError) as exc:
            raise WorkflowError(
                f"cannot connect to the Dask scheduler at {self.address} ({exc})"
            ) from exc
        workers = self._client.nthreads()
        self.capacity = jobs if jobs is not None else 1_000_000
        self.description = (
            f"Dask scheduler {self.address} ({len(workers)} workers, "
            f"{sum(workers.values())} threads)"
        )
        self._token = uuid.uuid4().hex[:8]
        self._futures: dict[Any, StepTask] = {}
        self._finished = threading.Event()  # set by Dask's callback thread when a step ends

    def submit(self, task: StepTask) -> None:
        key = f"gcomreg-step-{self._token}-{task.run_index}-{uuid.uuid4().hex[:12]}"
        fut = self._client.submit(run_step_task, task, key=key, pure=False, retries=1)
        self._futures[fut] = task
        fut.add_done_callback(lambda _: self._finished.set())

    def wait(self, timeout: float | None) -> list[StepOutcome]:
        if not self._futures:
            return []
        if not any(f.done() for f in self._futures):
            self._finished.wait(timeout)
        self._finished.clear()
        outcomes: list[StepOutcome] = []
        for fut in [f for f in self._futures if f.done()]:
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
