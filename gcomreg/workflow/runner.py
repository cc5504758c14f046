"""Running plans: the scheduling loop, failure isolation, state and provenance.

:func:`execute` runs one or more :class:`~gcomreg.workflow.plan.Plan` objects (one per
output folder: a plain run, or every subject of a batch) through one
:class:`~gcomreg.workflow.executors.Executor`. A step becomes ready when every step it
depends on is done or skipped; the runner then applies the skipping rule
(:func:`gcomreg.workflow.state.decide`) and either records it as skipped or submits it.
A failed step stops only the steps downstream of it (``blocked``); independent branches
and other subjects go on. The state is saved after every step; ``provenance.json`` is
written when the run ends, also when it is interrupted.

Progress is reported through :class:`RunReporter` callbacks; the command line draws them
with rich. Nothing here prints.
"""

from __future__ import annotations

import contextlib
import hashlib
import re
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcomreg.workflow.executors import Executor
from gcomreg.workflow.hashing import HashCache, code_fingerprint
from gcomreg.workflow.plan import FileValue, Plan, PlannedStep
from gcomreg.workflow.provenance import (
    PROVENANCE_SCHEMA,
    environment,
    iso_time,
    workflow_file_digest,
    write_json,
)
from gcomreg.workflow.state import Decision, RunState, StepRecord, decide, lock_run_folder, path_key
from gcomreg.workflow.worker import StepOutcome, StepTask

__all__ = [
    "STATUSES",
    "PreviewItem",
    "RunReporter",
    "RunResult",
    "StepResult",
    "execute",
    "log_path",
    "preview",
]

#: Step statuses. ``interrupted``: running when the run was stopped; ``not run``: never reached.
STATUSES = ("done", "skipped", "failed", "blocked", "interrupted", "not run")
_POLL_S = 0.5


@dataclass
class StepResult:
    """How one step of a run ended.

    ``reason`` says why it ran or was skipped (``not run before``, ``input changed: a.nii``,
    ``up to date``); ``message`` why it failed or was blocked. ``started``/``ended`` are
    wall-clock seconds since the epoch (None if it did not run), ``seconds`` its duration.
    """

    step_id: str
    status: str
    reason: str = ""
    message: str = ""
    started: float | None = None
    ended: float | None = None
    seconds: float = 0.0
    exit_code: int | None = None
    attempts: int = 0
    worker: str = ""
    log: Path | None = None

    @property
    def ok(self) -> bool:
        return self.status in ("done", "skipped")


@dataclass
class RunResult:
    """One plan's outcome: a :class:`StepResult` per step, in plan order."""

    plan: Plan
    steps: list[StepResult]
    started: float
    ended: float
    interrupted: bool = False
    provenance: Path | None = None

    @property
    def ok(self) -> bool:
        return not self.interrupted and all(s.ok for s in self.steps)

    @property
    def seconds(self) -> float:
        return self.ended - self.started

    def counts(self) -> dict[str, int]:
        """How many steps ended in each status (every status listed, zeros included)."""
        out = dict.fromkeys(STATUSES, 0)
        for s in self.steps:
            out[s.status] += 1
        return out

    def status(self) -> str:
        """``done``, ``skipped`` (nothing needed to run), ``failed`` or ``interrupted``."""
        if self.interrupted:
            return "interrupted"
        if not self.ok:
            return "failed"
        return "skipped" if all(s.status == "skipped" for s in self.steps) else "done"

    def first_problem(self) -> str:
        for s in self.steps:
            if s.status == "failed":
                return f"{s.step_id}: {s.message}"
        return ""


class RunReporter:
    """Progress callbacks of :func:`execute`; every method is a no-op here."""

    def run_started(self, plans: Sequence[Plan], *, executor: str) -> None:
        """Before anything runs: the plans and where their steps will run."""

    def step_started(self, plan: Plan, step: PlannedStep) -> None:
        """A step was handed to the executor (it may still wait there for a worker)."""

    def step_finished(self, plan: Plan, result: StepResult) -> None:
        """A step ended: done, skipped, failed or blocked."""


@dataclass(frozen=True)
class PreviewItem:
    """What ``--dry-run`` shows for one step: would it run, and why."""

    plan: Plan
    step: PlannedStep
    run: bool
    reason: str


def log_path(plan: Plan, step_id: str) -> Path:
    """``OUT/.gcomreg-run/logs/<step id made filename-safe>.log``."""
    safe = re.sub(r"[^A-Za-z0-9._=-]+", "_", step_id).strip("_")
    if safe != step_id:
        safe += "-" + hashlib.sha256(step_id.encode()).hexdigest()[:8]
    return plan.state_dir / "logs" / f"{safe}.log"


def _files_text(value: FileValue) -> str | list[str]:
    return [str(p) for p in value] if isinstance(value, list) else str(value)


def _task(plan: Plan, run_index: int, step: PlannedStep, code: str) -> StepTask:
    return StepTask(
        run_index=run_index,
        step_id=step.id,
        kind=step.kind,
        target=step.target,
        entry_point=plan.entry_point,
        argv=list(step.argv),
        params=dict(step.params),
        inputs={k: _files_text(v) for k, v in step.inputs.items()},
        outputs={k: _files_text(v) for k, v in step.outputs.items()},
        matrix=dict(step.matrix),
        input_matrix=dict(step.input_matrix),
        out_dir=str(plan.out_dir),
        log_path=str(log_path(plan, step.id)),
        code=code,
        python_path=[str(plan.spec.directory)] if step.kind == "python" else [],
    )


def preview(plans: Sequence[Plan], *, force: bool = False) -> list[PreviewItem]:
    """What :func:`execute` would do, without running or writing anything.

    A step downstream of one that would run is shown as running (its inputs may change).
    """
    code = code_fingerprint().text
    items: list[PreviewItem] = []
    for plan in plans:
        state = RunState.load(plan.state_dir)
        cache = HashCache.load(plan.state_dir / "hashes.json")
        will_run: set[str] = set()
        for step in plan.steps:
            upstream = sorted(d for d in step.deps if d in will_run)
            if upstream and not force:
                run, reason = True, f"after {upstream[0]} runs"
            else:
                dec = decide(
                    step,
                    state.steps.get(step.id),
                    out_dir=plan.out_dir,
                    cache=cache,
                    code=code,
                    force=force,
                )
                run, reason = dec.run, dec.reason
            if run:
                will_run.add(step.id)
            items.append(PreviewItem(plan=plan, step=step, run=run, reason=reason))
    return items


@dataclass
class _Run:
    plan: Plan
    state: RunState
    cache: HashCache
    started: float
    results: dict[str, StepResult] = field(default_factory=dict)
    waiting: dict[str, set[str]] = field(default_factory=dict)
    decisions: dict[str, Decision] = field(default_factory=dict)
    rank: dict[str, int] = field(default_factory=dict)

    def save(self, *, prune: bool = False) -> None:
        self.state.save()
        self.cache.save(self.plan.state_dir / "hashes.json", prune=prune)


def execute(
    plans: Sequence[Plan],
    *,
    executor: Executor,
    force: bool = False,
    reporter: RunReporter | None = None,
    command_line: Sequence[str] = (),
) -> list[RunResult]:
    """Run every plan through ``executor``; one :class:`RunResult` per plan, in order.

    ``force`` runs every step regardless of the skipping rule. ``command_line`` is recorded
    in the provenance. On ``KeyboardInterrupt`` the executor's steps are cancelled, the
    state and provenance are written, and the interrupt is raised again.
    """
    rep = reporter or RunReporter()
    code = code_fingerprint().text
    with contextlib.ExitStack() as locks:
        for plan in plans:
            locks.enter_context(lock_run_folder(plan.state_dir))
        runs = [
            _Run(
                plan=p,
                state=RunState.load(p.state_dir),
                cache=HashCache.load(p.state_dir / "hashes.json"),
                started=time.time(),
            )
            for p in plans
        ]
        for run in runs:
            run.waiting = {s.id: set(s.deps) for s in run.plan.steps}
            run.rank = {s.id: i for i, s in enumerate(run.plan.steps)}
        ready: deque[tuple[int, str]] = deque(
            (i, s.id) for i, run in enumerate(runs) for s in run.plan.steps if not s.deps
        )
        in_flight: set[tuple[int, str]] = set()
        rep.run_started(plans, executor=executor.description)

        def finish(ri: int, result: StepResult) -> None:
            run = runs[ri]
            run.results[result.step_id] = result
            rep.step_finished(run.plan, result)
            if result.ok:
                for dep in sorted(
                    run.plan.graph.dependents[result.step_id], key=run.rank.__getitem__
                ):
                    run.waiting[dep].discard(result.step_id)
                    if not run.waiting[dep] and dep not in run.results:
                        ready.append((ri, dep))
                return
            for dep in sorted(run.plan.graph.downstream(result.step_id), key=run.rank.__getitem__):
                if dep not in run.results:
                    blocked = StepResult(
                        step_id=dep,
                        status="blocked",
                        message=f"blocked: {result.step_id} {result.status}",
                    )
                    run.results[dep] = blocked
                    rep.step_finished(run.plan, blocked)

        def record(outcome: StepOutcome) -> None:
            run = runs[outcome.run_index]
            plan = run.plan
            step = plan.step(outcome.step_id)
            run.cache.update(outcome.digests)
            decision = run.decisions.pop(step.id)
            rec = StepRecord(
                status="done" if outcome.ok else "failed",
                spec_digest=step.spec_digest,
                code=code,
                inputs=decision.inputs if outcome.ok else {},
                outputs={path_key(Path(p), plan.out_dir): d for p, d in outcome.outputs.items()},
                started=outcome.started,
                ended=outcome.ended,
                seconds=outcome.seconds,
                message=outcome.message,
            )
            run.state.steps[step.id] = rec
            run.save()
            finish(
                outcome.run_index,
                StepResult(
                    step_id=step.id,
                    status="done" if outcome.ok else "failed",
                    reason=decision.reason,
                    message=outcome.message,
                    started=outcome.started,
                    ended=outcome.ended,
                    seconds=outcome.seconds,
                    exit_code=outcome.exit_code,
                    attempts=outcome.attempt,
                    worker=outcome.worker,
                    log=log_path(plan, step.id),
                ),
            )

        interrupted = False
        try:
            while ready or in_flight:
                while ready and len(in_flight) < executor.capacity:
                    ri, sid = ready.popleft()
                    run = runs[ri]
                    step = run.plan.step(sid)
                    decision = decide(
                        step,
                        run.state.steps.get(sid),
                        out_dir=run.plan.out_dir,
                        cache=run.cache,
                        code=code,
                        force=force,
                    )
                    if not decision.run:
                        finish(
                            ri, StepResult(step_id=sid, status="skipped", reason=decision.reason)
                        )
                        continue
                    run.decisions[sid] = decision
                    executor.submit(_task(run.plan, ri, step, code))
                    in_flight.add((ri, sid))
                    rep.step_started(run.plan, step)
                if not in_flight:
                    continue
                for outcome in executor.wait(_POLL_S):
                    in_flight.discard((outcome.run_index, outcome.step_id))
                    record(outcome)
        except KeyboardInterrupt:
            interrupted = True
            executor.close(cancel=True)
            for ri, sid in in_flight:
                runs[ri].results[sid] = StepResult(
                    step_id=sid, status="interrupted", message="the run was interrupted"
                )
        results: list[RunResult] = []
        for run in runs:
            for step in run.plan.steps:
                if step.id not in run.results:
                    run.results[step.id] = StepResult(
                        step_id=step.id, status="not run", message="the run was interrupted"
                    )
            run.save(prune=True)
            result = RunResult(
                plan=run.plan,
                steps=[run.results[s.id] for s in run.plan.steps],
                started=run.started,
                ended=time.time(),
                interrupted=interrupted,
            )
            result.provenance = run.plan.out_dir / "provenance.json"
            write_json(
                result.provenance,
                run_provenance(result, executor=executor.description, command_line=command_line),
            )
            results.append(result)
    if interrupted:
        raise KeyboardInterrupt
    return results


def _rel(value: FileValue, out_dir: Path) -> str | list[str]:
    if isinstance(value, list):
        return [path_key(p, out_dir) for p in value]
    return path_key(value, out_dir)


def run_provenance(
    result: RunResult, *, executor: str, command_line: Sequence[str]
) -> dict[str, Any]:
    """The ``provenance.json`` content of one run (see :mod:`gcomreg.workflow.provenance`)."""
    plan = result.plan
    steps = []
    for step, res in zip(plan.steps, result.steps, strict=True):
        entry: dict[str, Any] = {"id": step.id, "kind": step.kind}
        if step.kind == "command":
            entry["command"] = step.target
            entry["argv"] = ["gcomreg", *step.argv]
        else:
            entry["python"] = step.target
            entry["params"] = step.params
        entry.update(
            {
                "matrix": step.matrix,
                "inputs": {k: _rel(v, plan.out_dir) for k, v in step.inputs.items()},
                "outputs": {k: _rel(v, plan.out_dir) for k, v in step.outputs.items()},
                "after": sorted(step.deps),
                "seeds": step.seeds,
                "status": res.status,
                "reason": res.reason,
                "message": res.message,
                "exit_code": res.exit_code,
                "attempts": res.attempts,
                "worker": res.worker,
                "started": iso_time(res.started),
                "ended": iso_time(res.ended),
                "seconds": round(res.seconds, 6),
                "log": path_key(res.log, plan.out_dir) if res.log else None,
            }
        )
        steps.append(entry)
    return {
        "schema": PROVENANCE_SCHEMA,
        "workflow": {
            "name": plan.spec.name,
            "file": str(plan.spec.file),
            "sha256": workflow_file_digest(plan.spec.file),
            "description": plan.spec.description,
        },
        "subject": plan.label or None,
        "command_line": list(command_line),
        "executor": executor,
        "out_dir": str(plan.out_dir),
        "profile": plan.profile,
        "variables": plan.variables,
        "overrides": plan.overrides,
        "environment": environment(),
        "started": iso_time(result.started),
        "ended": iso_time(result.ended),
        "seconds": round(result.seconds, 6),
        "status": result.status(),
        "counts": result.counts(),
        "seeds": {s.id: s.seeds for s in plan.steps if s.seeds},
        "steps": steps,
    }
