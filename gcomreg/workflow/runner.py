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
import os
import re
import shutil
import signal
import time
import uuid
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcomreg._helpers import Interrupted, SignalHandlers, critical
from gcomreg.io.atomic import atomic_write_text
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
    "RunInterrupted",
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
    return plan.state_dir / "logs" / f"{_safe_name(step_id)}.log"


def _files_text(value: FileValue) -> str | list[str]:
    return [str(p) for p in value] if isinstance(value, list) else str(value)


STAGE = "stage"
TRASH = "trash"
_SHORT_OPT = re.compile(r"^-[A-Za-z0-9]$")


def _safe_name(step_id: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9._=-]+", "_", step_id).strip("_")
    if safe != step_id:
        safe += "-" + hashlib.sha256(step_id.encode()).hexdigest()[:8]
    return safe


def _stage_token(token: str, mapping: dict[str, str]) -> str:
    """``token`` with a declared output path in it replaced by its staged path.

    The path (a declared output, or a path inside one) may be the whole token, follow
    ``--option=``, or follow a one-letter option written together with it (``-oPATH``).
    """
    candidates = [("", token)]
    if "=" in token and token.startswith("--"):
        head, _, rest = token.partition("=")
        candidates.append((head + "=", rest))
    if _SHORT_OPT.match(token[:2]) and len(token) > 2:
        candidates.append((token[:2], token[2:]))
    for head, path in candidates:
        for final, staged in mapping.items():
            if path == final:
                return head + staged
            if path.startswith(final + os.sep):
                return head + staged + path[len(final) :]
    return token


def _task(plan: Plan, run_index: int, step: PlannedStep, code: str, *, timeout_s: float | None) -> StepTask:
    """The task for one attempt, its outputs redirected into a fresh staging folder."""
    root = plan.state_dir / STAGE / f"{_safe_name(step.id)}.{uuid.uuid4().hex[:8]}"
    root.mkdir(parents=True, exist_ok=False)

    def staged(p: Path) -> Path:
        return root / p.relative_to(plan.out_dir)

    mapping = {str(p): str(staged(p)) for p in step.output_paths()}
    outputs: dict[str, str | list[str]] = {
        k: [str(staged(p)) for p in v] if isinstance(v, list) else str(staged(v)) for k, v in step.outputs.items()
    }
    return StepTask(
        run_index=run_index,
        step_id=step.id,
        kind=step.kind,
        target=step.target,
        entry_point=plan.entry_point,
        argv=[_stage_token(t, mapping) for t in step.argv],
        params=dict(step.params),
        inputs={k: _files_text(v) for k, v in step.inputs.items()},
        outputs=outputs,
        matrix=dict(step.matrix),
        input_matrix=dict(step.input_matrix),
        out_dir=str(plan.out_dir),
        log_path=str(log_path(plan, step.id)),
        code=code,
        python_path=[str(plan.spec.directory)] if step.kind == "python" else [],
        timeout_s=timeout_s,
        stage_dir=str(root),
    )


class PromotionError(Exception):
    """The outputs of a successful attempt could not be moved into place (message says why)."""


def _remove_tree(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def _inside_real(path: Path, real_out: str) -> bool:
    """Does ``path`` (perhaps not yet existing) resolve to a place inside ``real_out``?"""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    real = os.path.realpath(probe)
    return real == real_out or real.startswith(real_out.rstrip(os.sep) + os.sep)


def _promote(plan: Plan, step: PlannedStep, task: StepTask, previous: StepRecord | None) -> list[tuple[str, Path]]:
    """Move a successful attempt's files from its staging folder into the output folder.

    Declared outputs replace what is there; a folder (or a file standing where the step
    writes a folder) is replaced only when it is this step's own earlier output (recorded in
    the state) or empty: nothing the workflow did not write is deleted. Every other file the
    step wrote beside its outputs (a projection's sidecar, a schedule) is moved too. Nothing
    lands outside the real output folder (symbolic links are resolved). Returns (staged path,
    final path) of every file or folder moved.
    """
    root = Path(task.stage_dir)
    real_out = os.path.realpath(plan.out_dir)
    recorded = set(previous.outputs) if previous is not None else set()
    declared = [(root / p.relative_to(plan.out_dir), p) for p in step.output_paths()]
    declared_staged = {src for src, _ in declared}
    extras: list[tuple[Path, Path]] = []
    for src in sorted(root.rglob("*")):
        if src in declared_staged or any(d in src.parents for d in declared_staged):
            continue
        if src.is_dir() or src.name.startswith("."):
            continue  # folders come with their files; hidden files are temporaries
        extras.append((src, plan.out_dir / src.relative_to(root)))
    moves = extras + declared
    for src, final in moves:
        if not _inside_real(final, real_out):
            raise PromotionError(f"{final} resolves outside the output folder {real_out} (a symbolic link?)")
        if final.is_dir() and not final.is_symlink():
            key = path_key(final, plan.out_dir)
            if key not in recorded and any(final.iterdir()):
                raise PromotionError(
                    f"{final} is a folder this step did not write; move it away (a workflow "
                    "never replaces a folder it did not write)"
                )
        elif src.is_dir() and final.exists() and path_key(final, plan.out_dir) not in recorded:
            raise PromotionError(f"{final} exists and is not a folder this step wrote; move it away")
    done: list[tuple[str, Path]] = []
    for src, final in moves:
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.is_dir() and not final.is_symlink():
            trash = plan.state_dir / TRASH / f"{root.name}-{len(done)}"
            trash.parent.mkdir(parents=True, exist_ok=True)
            os.replace(final, trash)
            os.replace(src, final)
            _remove_tree(trash)
        else:
            os.replace(src, final)
        done.append((str(src), final))
    for _, final in done:
        if final.is_dir():
            _repoint_output_markers(final, root, plan.out_dir)
    return done


def _repoint_output_markers(folder: Path, stage_root: Path, out_dir: Path) -> None:
    """DICOM output folders name their own path in a marker file; after the move, fix it.

    The marker (``gcomreg.io.dicom.common.OUTPUT_MARKER``) lets a later command replace the
    folder it names; written in the staging folder, it names the staging path.
    """
    import json

    from gcomreg.io.dicom.common import OUTPUT_MARKER

    stage = str(stage_root)
    for marker in folder.rglob(OUTPUT_MARKER):
        with contextlib.suppress(OSError, ValueError, TypeError, AttributeError):
            doc = json.loads(marker.read_text(encoding="utf-8"))
            path = str(doc.get("path", ""))
            if path == stage or path.startswith(stage + os.sep):
                doc["path"] = str(out_dir) + path[len(stage) :]
                atomic_write_text(marker, json.dumps(doc, indent=1) + "\n")


def _discard_stage(task: StepTask) -> None:
    if task.stage_dir:
        _remove_tree(Path(task.stage_dir))


def _clear_stale_stages(plan: Plan) -> None:
    """Staging and trash folders left by an earlier run that was killed: the runner's own."""
    for name in (STAGE, TRASH):
        _remove_tree(plan.state_dir / name)


class RunInterrupted(Interrupted):
    """The run was stopped by a signal (``signum``: SIGINT, SIGTERM or SIGHUP); ``exit_status``
    is 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP)."""


def _signals() -> SignalHandlers:
    """SIGINT/SIGTERM/SIGHUP → :class:`RunInterrupted` (:mod:`gcomreg._helpers`), held back inside
    :func:`gcomreg._helpers.critical` sections (moving outputs into place, saving the state), so the
    state never disagrees with the files. Installed only in the main thread."""
    return SignalHandlers(exception=RunInterrupted)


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
    step_timeout: float | None = None,
) -> list[RunResult]:
    """Run every plan through ``executor``; one :class:`RunResult` per plan, in order.

    ``force`` runs every step regardless of the skipping rule. ``step_timeout`` (seconds) is
    the time limit of steps without their own ``timeout``. ``command_line`` is recorded in
    the provenance.

    Each attempt writes into its own staging folder (``OUT/.gcomreg-run/stage/``); only
    when it succeeded are its files moved into place, so a failed, crashed, timed-out or
    interrupted attempt leaves the previous outputs as they were, and a worker can never
    write into the output folder after the runner stopped. On SIGINT, SIGTERM or SIGHUP (in the main
    thread) the executor's steps are cancelled, the state and provenance are written, and
    :class:`RunInterrupted` is raised (a ``KeyboardInterrupt``).
    """
    rep = reporter or RunReporter()
    code = code_fingerprint().text
    signals = _signals()
    with contextlib.ExitStack() as locks:
        for plan in plans:
            locks.enter_context(lock_run_folder(plan.state_dir))
            _clear_stale_stages(plan)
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
        in_flight: dict[tuple[int, str], StepTask] = {}
        rep.run_started(plans, executor=executor.description)

        def finish(ri: int, result: StepResult) -> None:
            run = runs[ri]
            run.results[result.step_id] = result
            rep.step_finished(run.plan, result)
            if result.ok:
                for dep in sorted(run.plan.graph.dependents[result.step_id], key=run.rank.__getitem__):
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

        def promote(run: _Run, step: PlannedStep, task: StepTask, outcome: StepOutcome) -> dict[str, str]:
            """Move the outputs into place; their digests by state key (raises PromotionError)."""
            plan = run.plan
            root = task.stage_dir
            run.cache.update(outcome.digests)
            try:
                moved = _promote(plan, step, task, run.state.steps.get(step.id))
            except OSError as exc:
                raise PromotionError(f"could not move its outputs into place ({exc})") from exc
            for src, final in moved:
                if final.is_dir():
                    for f in final.rglob("*"):
                        run.cache.moved(src + "/" + f.relative_to(final).as_posix(), f)
                else:
                    run.cache.moved(src, final)
            outputs: dict[str, str] = {}
            staged_digests = dict(outcome.outputs)
            for p in step.output_paths():
                staged = root + "/" + p.relative_to(plan.out_dir).as_posix()
                # a folder's files may have been touched on the way (ownership markers)
                digest = run.cache.digest(p) if p.is_dir() else staged_digests.get(staged)
                digest = digest or run.cache.digest(p)
                if digest is not None:
                    outputs[path_key(p, plan.out_dir)] = digest
            for _, final in moved:
                key = path_key(final, plan.out_dir)
                if key not in outputs:
                    digest = run.cache.digest(final)
                    if digest is not None:
                        outputs[key] = digest
            return outputs

        def record(outcome: StepOutcome) -> None:
            run = runs[outcome.run_index]
            plan = run.plan
            step = plan.step(outcome.step_id)
            task = in_flight.pop((outcome.run_index, outcome.step_id))
            decision = run.decisions.pop(step.id)
            ok, message = outcome.ok, outcome.message
            outputs: dict[str, str] = {}
            with critical():
                if ok:
                    try:
                        outputs = promote(run, step, task, outcome)
                    except PromotionError as exc:
                        ok, message = False, str(exc)
                else:
                    run.cache.update({k: v for k, v in outcome.digests.items() if not k.startswith(task.stage_dir)})
                _discard_stage(task)
                rec = StepRecord(
                    status="done" if ok else "failed",
                    spec_digest=step.spec_digest,
                    code=code,
                    inputs=decision.inputs if ok else {},
                    outputs=outputs if ok else {},
                    started=outcome.started,
                    ended=outcome.ended,
                    seconds=outcome.seconds,
                    message=message,
                )
                previous = run.state.steps.get(step.id)
                if not ok and previous is not None and previous.status == "done":
                    # its earlier outputs are still in place: keep them known, not trusted
                    rec.outputs = dict(previous.outputs)
                run.state.steps[step.id] = rec
                run.save()
            finish(
                outcome.run_index,
                StepResult(
                    step_id=step.id,
                    status="done" if ok else "failed",
                    reason=decision.reason,
                    message=message,
                    started=outcome.started,
                    ended=outcome.ended,
                    seconds=outcome.seconds,
                    exit_code=outcome.exit_code,
                    attempts=outcome.attempt,
                    worker=outcome.worker,
                    log=log_path(plan, step.id),
                ),
            )

        interrupted: RunInterrupted | None = None
        signals.install()
        try:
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
                            finish(ri, StepResult(step_id=sid, status="skipped", reason=decision.reason))
                            continue
                        run.decisions[sid] = decision
                        timeout = step.timeout_s if step.timeout_s is not None else step_timeout
                        task = _task(run.plan, ri, step, code, timeout_s=timeout)
                        in_flight[(ri, sid)] = task
                        executor.submit(task)
                        rep.step_started(run.plan, step)
                    if not in_flight:
                        continue
                    for outcome in executor.wait(_POLL_S):
                        record(outcome)
            except RunInterrupted as exc:
                interrupted = exc
            except KeyboardInterrupt as exc:  # Python's own Ctrl-C, or the CLI's handlers (gcomreg._helpers)
                interrupted = RunInterrupted(getattr(exc, "signum", signal.SIGINT))
            if interrupted is not None:
                signals.quiet = True  # a second Ctrl-C must not cut the clean-up short
                executor.close(cancel=True)
                for (ri, sid), task in in_flight.items():
                    _discard_stage(task)
                    runs[ri].decisions.pop(sid, None)
                    runs[ri].results[sid] = StepResult(
                        step_id=sid,
                        status="interrupted",
                        message=f"the run was interrupted ({signal.Signals(interrupted.signum).name})",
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
                    interrupted=interrupted is not None,
                )
                result.provenance = run.plan.out_dir / "provenance.json"
                write_json(
                    result.provenance,
                    run_provenance(result, executor=executor.description, command_line=command_line),
                )
                results.append(result)
        finally:
            signals.restore()
    if interrupted is not None:
        interrupted.results = results  # type: ignore[attr-defined]
        raise interrupted
    return results


def _rel(value: FileValue, out_dir: Path) -> str | list[str]:
    if isinstance(value, list):
        return [path_key(p, out_dir) for p in value]
    return path_key(value, out_dir)


def run_provenance(result: RunResult, *, executor: str, command_line: Sequence[str]) -> dict[str, Any]:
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
