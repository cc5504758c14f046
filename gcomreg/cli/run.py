"""``gcomreg run``: run a YAML workflow (or one run per subject of a CSV), locally or on Dask."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console, out_console

if TYPE_CHECKING:
    from rich.progress import Progress
    from rich.table import Table

    from gcomreg.cli.catalog import ClickCatalog
    from gcomreg.workflow.batch import SubjectSummary
    from gcomreg.workflow.executors import Executor
    from gcomreg.workflow.plan import Plan, PlannedStep
    from gcomreg.workflow.runner import PreviewItem, RunInterrupted, RunResult, StepResult
    from gcomreg.workflow.variables import Override


_STYLE = {
    "done": "green",
    "skipped": "cyan",
    "failed": "bold red",
    "blocked": "yellow",
    "interrupted": "red",
    "not run": "dim",
    "invalid": "bold red",
}


def _rich_reporter(*, enabled: bool) -> Any:
    """A ``RichReporter`` (a :class:`~gcomreg.workflow.runner.RunReporter` with a ``stop()``); the
    class is made here, so that ``gcomreg run --help`` does not import the workflow machinery
    (its base class lives there)."""
    from gcomreg.workflow.runner import RunReporter

    class RichReporter(RunReporter):
        """One progress bar over every step of the run, naming the steps in flight (TTY only)."""

        def __init__(self, *, enabled: bool) -> None:
            from rich.progress import TaskID

            self._progress: Progress | None = None
            self._task = TaskID(0)
            self._running: dict[tuple[str, str], float] = {}
            self._enabled = enabled

        def run_started(self, plans: Sequence[Plan], *, executor: str) -> None:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            if not self._enabled:
                return
            self._progress = Progress(
                TextColumn("steps"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.description}"),
                console=err_console(),
                transient=True,
            )
            self._task = self._progress.add_task("", total=sum(len(p.steps) for p in plans))
            self._progress.start()

        def _describe(self) -> str:
            from rich.markup import escape

            names = [f"{label}/{sid}" if label else sid for label, sid in self._running]
            more = f" +{len(names) - 3}" if len(names) > 3 else ""
            return escape(", ".join(names[:3]) + more)

        def step_started(self, plan: Plan, step: PlannedStep) -> None:
            self._running[(plan.label, step.id)] = time.monotonic()
            if self._progress is not None:
                self._progress.update(self._task, description=self._describe())

        def step_finished(self, plan: Plan, result: StepResult) -> None:
            self._running.pop((plan.label, result.step_id), None)
            if self._progress is not None:
                self._progress.update(self._task, advance=1, description=self._describe())

        def stop(self) -> None:
            if self._progress is not None:
                self._progress.stop()
                self._progress = None

    return RichReporter(enabled=enabled)


def _short(text: str, out_dir: Path) -> str:
    return text.replace(str(out_dir) + "/", "")


def _note(r: StepResult) -> str:
    text = r.message if r.status in ("failed", "blocked", "interrupted", "not run") else r.reason
    if r.attempts > 1:
        text += f" (attempt {r.attempts})"
    return text


def _run_table(result: RunResult) -> Table:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(f"Workflow {result.plan.spec.name} → {result.plan.out_dir}"))
    for col, justify in (
        ("step", "left"),
        ("status", "left"),
        ("time (s)", "right"),
        ("message", "left"),
    ):
        t.add_column(col, justify=justify)  # type: ignore[arg-type]
    for r in result.steps:
        t.add_row(
            escape(r.step_id),
            f"[{_STYLE[r.status]}]{r.status}[/]",
            f"{r.seconds:.2f}" if r.status in ("done", "failed") else "",
            escape(_note(r)),
        )
    return t


def _batch_table(rows: Sequence[SubjectSummary], figure_names: Sequence[str], out_dir: Path) -> Table:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(f"Batch → {out_dir}"))
    t.add_column("subject")
    t.add_column("status")
    t.add_column("steps d/s/f/b", justify="right")
    t.add_column("time (s)", justify="right")
    for name in figure_names:
        t.add_column(name, justify="right")
    t.add_column("message")
    for r in rows:
        c = r.counts
        counts = "/".join(str(c.get(k, 0)) for k in ("done", "skipped", "failed", "blocked")) if c else ""
        figs = [
            f"{v:.4g}" if isinstance(v, float) else ("" if v is None else str(v))
            for v in (r.figures.get(n) for n in figure_names)
        ]
        t.add_row(
            escape(r.subject),
            f"[{_STYLE.get(r.status, 'green')}]{r.status}[/]",
            counts,
            f"{r.seconds:.2f}",
            *(escape(f) for f in figs),
            escape(r.message),
        )
    return t


def _plan_table(items: Sequence[PreviewItem], *, batch: bool) -> Table:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title="Plan (dry run: nothing is run or written)")
    t.add_column("#", justify="right")
    if batch:
        t.add_column("subject")
    for col in ("step", "action", "reason", "command"):
        t.add_column(col)
    for i, it in enumerate(items, 1):
        step, out = it.step, it.plan.out_dir
        if step.kind == "command":
            what = "gcomreg " + " ".join(_short(a, out) for a in step.argv)
        else:
            what = f"python {step.target}"
        action = "[green]run[/]" if it.run else "[cyan]skip[/]"
        row = [
            str(i),
            *([escape(it.plan.label)] if batch else []),
            escape(step.id),
            action,
            escape(it.reason),
            escape(what),
        ]
        t.add_row(*row)
    return t


def _command_line(
    workflow: Path,
    out: Path,
    settings: Sequence[str],
    jobs: int | None,
    force: bool,
    subjects: Path | None,
    scheduler: str | None,
) -> list[str]:
    """The run's options as a command line, for the provenance record."""
    argv = ["gcomreg", "run", str(workflow), "--output", str(out)]
    for item in settings:
        argv += ["--set", item]
    if jobs is not None:
        argv += ["--jobs", str(jobs)]
    if subjects is not None:
        argv += ["--subjects", str(subjects)]
    if scheduler:
        argv += ["--scheduler", scheduler]
    if force:
        argv.append("--force")
    return argv


def _stop_after_interrupt(exc: RunInterrupted, results: Sequence[RunResult], *, summary: Path | None = None) -> None:
    """One ``Error:`` line saying what the signal stopped, then exit 128 + the signal number."""
    n = sum(r.counts()["interrupted"] for r in results)
    name = signal.Signals(exc.signum).name
    where = summary if summary is not None else (results[0].provenance if results else None)
    err_console().print(
        f"Error: interrupted by {name}: {n} running step(s) ended and recorded as "
        "interrupted; finished steps are kept, run again to resume" + (f" (see {where})" if where else ""),
        markup=False,
    )
    raise click.exceptions.Exit(exc.exit_status)


def _executor(scheduler: str | None, jobs: int | None, catalog: ClickCatalog) -> Executor:
    from gcomreg.workflow.executors import DaskExecutor, LocalExecutor

    if scheduler:
        return DaskExecutor(scheduler, jobs=jobs)
    return LocalExecutor(jobs or 1, preload=(catalog.entry_point.partition(":")[0],))


@click.command(short_help="Run a workflow (YAML): skipping, matrix, batches, Dask.")
@click.argument("workflow", type=options.FILE)
@options.renamed(
    "--out",
    click.option(
        "-o",
        "--output",
        "output",
        type=options.FOLDER,
        metavar="PATH",
        help="Output folder (default: out/<workflow name>); relative step paths resolve inside it.",
    ),
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="KEY=VALUE",
    help="Set a workflow variable (VALUE parsed as YAML: 64, 0.5, true, [a, b]); "
    "'profile=NAME' selects a profile. Repeatable.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Steps run at once in local worker processes (default 1; each step already "
    "uses every CPU). With --scheduler: steps in flight (default: no limit).",
)
@click.option("--force", is_flag=True, help="Run every step, even those that are up to date.")
@click.option("--dry-run", is_flag=True, help="Validate, print the plan (run or skip, and why), exit.")
@options.path_option(
    "--subjects",
    "CSV with a 'subject' (or 'id') column: one run per row into OUT/<subject>/, the "
    "other columns setting workflow variables; writes OUT/summary.csv.",
    kind=options.FILE,
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the steps on a Dask distributed scheduler (tcp://HOST:PORT or dask://HOST:PORT); "
    "the output folder must be on storage the workers share.",
)
@click.option(
    "--step-timeout",
    metavar="SECONDS",
    help="Time limit of every step without its own 'timeout:' (seconds, or 90s, 10m, 2h): a "
    "step running longer is ended and fails.",
)
@options.quiet_option
def run(
    workflow: Path,
    output: Path | None,
    settings: tuple[str, ...],
    jobs: int | None,
    force: bool,
    dry_run: bool,
    subjects: Path | None,
    scheduler: str | None,
    step_timeout: str | None,
    quiet: bool,
) -> None:
    """Run the steps of WORKFLOW (YAML, schema gcomreg-workflow/1) that are not up to date.

    Steps run in dependency order, independent ones in parallel with --jobs. A step is
    skipped when its inputs, arguments and the gcomreg code are unchanged and its outputs
    are intact; a failed step blocks only the steps that need it. The state, logs and
    provenance.json are kept in the output folder. SIGINT (Ctrl-C) or SIGTERM ends the
    running steps, saves the state and exits with 130 or 143. See docs/workflows.md.

    \b
    Examples:
      gcomreg run workflows/mcat_noise.yaml --set profile=quick
      gcomreg run study.yaml --output out/study --jobs 2 --set size=64 --dry-run
      gcomreg run examples/batch/workflow.yaml --subjects examples/batch/subjects.csv
      gcomreg run study.yaml --subjects subjects.csv --scheduler tcp://head:8786
    """
    from gcomreg.cli.catalog import ClickCatalog
    from gcomreg.workflow.batch import plan_batch, read_subjects, summarize_batch, write_summary_csv
    from gcomreg.workflow.errors import WorkflowError
    from gcomreg.workflow.plan import plan_run
    from gcomreg.workflow.provenance import environment, workflow_file_digest, write_json
    from gcomreg.workflow.runner import RunInterrupted, execute, preview
    from gcomreg.workflow.schema import load_workflow, parse_duration
    from gcomreg.workflow.state import path_key
    from gcomreg.workflow.variables import parse_override

    timeout_s = None
    if step_timeout is not None:
        try:
            timeout_s = parse_duration(step_timeout)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--step-timeout") from exc
    spec = load_workflow(workflow)
    overrides: list[Override] = []
    for item in settings:
        try:
            overrides.append(parse_override(item))
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--set") from exc
    out = output if output is not None else Path("out") / spec.name
    catalog = ClickCatalog(click.get_current_context().find_root().command)  # type: ignore[arg-type]
    batch = None
    if subjects is not None:
        batch = plan_batch(
            spec,
            read_subjects(subjects),
            out_dir=out,
            catalog=catalog,
            overrides=overrides,
            subjects_label=str(subjects),
        )
        plans = batch.plans
    else:
        plans = [plan_run(spec, out_dir=out, catalog=catalog, overrides=overrides)]
    if dry_run:
        items = preview(plans, force=force)
        out_console().print(_plan_table(items, batch=batch is not None))
        if batch is not None:
            for sid, message in batch.invalid.items():
                err_console().print(f"Warning: subject {sid} is invalid: {message}", markup=False)
        n_run = sum(it.run for it in items)
        out_console().print(f"{n_run} step(s) would run, {len(items) - n_run} would be skipped.")
        return
    executor = _executor(scheduler, jobs, catalog)
    reporter = _rich_reporter(enabled=not quiet and sys.stderr.isatty())
    command_line = _command_line(workflow, out, settings, jobs, force, subjects, scheduler)
    if step_timeout is not None:
        command_line += ["--step-timeout", step_timeout]
    interrupted: RunInterrupted | None = None
    try:
        with executor:
            results = execute(
                plans,
                executor=executor,
                force=force,
                reporter=reporter,
                command_line=command_line,
                step_timeout=timeout_s,
            )
    except RunInterrupted as exc:
        interrupted = exc
        results = list(getattr(exc, "results", []))
    finally:
        reporter.stop()
    if interrupted is not None and (batch is None or not results):
        _stop_after_interrupt(interrupted, results)
    if batch is None:
        result = results[0]
        if not quiet:
            out_console().print(_run_table(result))
            c = result.counts()
            out_console().print(
                f"{len(result.steps)} steps: {c['done']} done, {c['skipped']} skipped, "
                f"{c['failed']} failed, {c['blocked']} blocked in {result.seconds:.1f} s; "
                f"provenance: {result.provenance}",
                markup=False,
            )
        if not result.ok:
            logs = result.plan.state_dir / "logs"
            raise WorkflowError(
                f"{result.counts()['failed']} step(s) failed and "
                f"{result.counts()['blocked']} blocked; first: {result.first_problem()} "
                f"(logs in {logs})"
            )
        return
    assert subjects is not None
    subjects_path = subjects.resolve()
    rows = summarize_batch(batch, results, spec=spec)
    names = list(spec.summary)
    summary_csv = batch.out_dir / "summary.csv"
    write_summary_csv(summary_csv, rows, figure_names=names)
    write_json(
        batch.out_dir / "batch.json",
        {
            "schema": "gcomreg-batch/1",
            "workflow": {
                "name": spec.name,
                "file": str(spec.file),
                "sha256": workflow_file_digest(spec.file),
            },
            "subjects_file": {
                "file": str(subjects_path),
                "sha256": workflow_file_digest(subjects_path),
            },
            "command_line": command_line,
            "executor": executor.description,
            "environment": environment(),
            "subjects": [
                {
                    "subject": r.subject,
                    "status": r.status,
                    "counts": r.counts,
                    "seconds": r.seconds,
                    "figures": r.figures,
                    "message": r.message,
                    "out_dir": path_key(r.out_dir, batch.out_dir),
                }
                for r in rows
            ],
        },
    )
    if not quiet:
        out_console().print(_batch_table(rows, names, batch.out_dir))
        out_console().print(f"summary: {summary_csv}", markup=False)
    if interrupted is not None:
        _stop_after_interrupt(interrupted, results, summary=summary_csv)
    bad = [r for r in rows if r.status not in ("done", "skipped")]
    if bad:
        raise WorkflowError(
            f"{len(bad)} of {len(rows)} subjects did not finish "
            f"({', '.join(f'{r.subject}: {r.status}' for r in bad)}); see {summary_csv}"
        )
