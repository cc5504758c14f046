"""Batches: one run of a workflow per row of a subjects CSV, and the summary table.

The CSV has a header row. The column ``subject`` (or, without one, ``id``) names each
subject: its run writes into ``OUT/<subject>/`` and the workflow sees it as ``${subject}``.
Every other column must be a variable the workflow declares; the row's cells override the
defaults for that subject (typed like ``--set`` values). A subject whose plan does not
validate (say, a missing input file) is recorded as ``invalid`` and the others run.

The workflow's ``summary:`` section names figures to collect from each subject's outputs,
``name: path/inside/subject/folder.json:/json/pointer`` (RFC 6901), for ``summary.csv``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcomreg.io.atomic import atomic_write_text
from gcomreg.workflow.errors import Issue, WorkflowError, WorkflowValidationError
from gcomreg.workflow.plan import CommandCatalog, Plan, plan_run
from gcomreg.workflow.runner import RunResult
from gcomreg.workflow.schema import WorkflowSpec
from gcomreg.workflow.source import read_text_file
from gcomreg.workflow.variables import Override, Unresolved, interpolate, parse_yaml_value

__all__ = [
    "BatchPlan",
    "Subject",
    "SubjectSummary",
    "json_pointer",
    "plan_batch",
    "read_figure",
    "read_subjects",
    "summarize_batch",
    "write_summary_csv",
]

SUBJECT_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
ID_COLUMNS = ("subject", "id")


@dataclass(frozen=True)
class Subject:
    """One CSV row: ``id`` (its folder name), the 1-based ``line``, the other cells by column."""

    id: str
    line: int
    values: dict[str, str]


#: Names the batch itself writes in its output folder; no subject may be named so.
BATCH_FILES = ("summary.csv", "batch.json")
#: Bounds on a subjects file: its size and the number of subjects.
MAX_SUBJECTS_BYTES = 16 << 20
MAX_SUBJECTS = 100_000


def read_subjects(path: str | os.PathLike[str]) -> list[Subject]:
    """Read a subjects CSV (UTF-8, header row, a ``subject`` or ``id`` column).

    Every problem is a :class:`WorkflowError` naming the file and line: unreadable or
    binary text, a malformed row, missing or duplicated columns, bad or repeated subject
    ids (also ids differing only in case, which share a folder on case-insensitive
    storage), and ids the batch uses for its own files (``summary.csv``, ``batch.json``).
    """
    p = Path(path)
    text = read_text_file(p, what="subjects", max_bytes=MAX_SUBJECTS_BYTES, encoding="utf-8-sig")
    if "\0" in text:
        line = text.count("\n", 0, text.index("\0")) + 1
        raise WorkflowError(f"{p}:{line}: a NUL character: not a text CSV file")
    try:
        return _parse_subjects(p, text)
    except csv.Error as exc:
        raise WorkflowError(f"{p}: not a valid CSV file ({exc})") from exc


def _parse_subjects(p: Path, text: str) -> list[Subject]:
    reader = csv.DictReader(io.StringIO(text, newline=""), restkey="\0extra")
    header = [h.strip() for h in (reader.fieldnames or [])]
    if not header:
        raise WorkflowError(f"{p}: empty; expected a header row with a 'subject' column")
    if any(not h for h in header) or len(set(header)) != len(header):
        raise WorkflowError(f"{p}:1: column names must be non-empty and distinct")
    id_col = next((c for c in ID_COLUMNS if c in header), None)
    if id_col is None:
        raise WorkflowError(f"{p}:1: no 'subject' (or 'id') column naming each subject's folder")
    reader.fieldnames = header
    subjects: list[Subject] = []
    seen: dict[str, tuple[int, str]] = {}
    for row in reader:
        line = reader.line_num
        if "\0extra" in row:
            raise WorkflowError(f"{p}:{line}: more cells than columns")
        if any(v is None for v in row.values()):
            raise WorkflowError(f"{p}:{line}: fewer cells than columns")
        cells = {k: v.strip() for k, v in row.items()}
        if not any(cells.values()):
            continue
        sid = cells[id_col]
        if not SUBJECT_ID_RE.match(sid) or len(sid) > 200:
            raise WorkflowError(
                f"{p}:{line}: subject {sid[:80]!r}: use letters, digits, '_', '-' and '.' "
                "(at most 200; it names a folder)"
            )
        if sid.lower() in BATCH_FILES:
            raise WorkflowError(
                f"{p}:{line}: subject '{sid}': the batch writes its own '{sid.lower()}' in the "
                "output folder; rename the subject"
            )
        folded = sid.casefold()
        if folded in seen:
            other_line, other = seen[folded]
            same = "also" if other == sid else f"the same folder as '{other}' (case differs)"
            raise WorkflowError(f"{p}:{line}: subject '{sid}' is {same} on line {other_line}")
        seen[folded] = (line, sid)
        subjects.append(Subject(id=sid, line=line, values={k: v for k, v in cells.items() if k != id_col}))
        if len(subjects) > MAX_SUBJECTS:
            raise WorkflowError(f"{p}: more than {MAX_SUBJECTS} subjects; split the batch")
    if not subjects:
        raise WorkflowError(f"{p}: no subjects (only a header row)")
    return subjects


@dataclass(frozen=True)
class BatchPlan:
    """Plans of the subjects that validated, and the problems of those that did not."""

    out_dir: Path
    subjects: list[Subject]
    plans: list[Plan]
    invalid: dict[str, str] = field(default_factory=dict)


def plan_batch(
    spec: WorkflowSpec,
    subjects: Sequence[Subject],
    *,
    out_dir: str | os.PathLike[str],
    catalog: CommandCatalog,
    overrides: Sequence[Override] = (),
    subjects_label: str = "subjects.csv",
) -> BatchPlan:
    """One plan per subject, writing into ``out_dir/<subject>``.

    ``overrides`` (``--set``) apply to every subject; a row's cells come after them. Raises
    if a column is not a workflow variable, or if no subject validates.
    """
    columns = sorted({c for s in subjects for c in s.values})
    unknown = [c for c in columns if c not in spec.variables]
    if unknown:
        known = ", ".join(sorted(spec.variables)) or "none"
        raise WorkflowValidationError(
            [
                Issue(
                    f"{subjects_label}:1: column '{c}'",
                    f"is not a variable of workflow '{spec.name}' (variables: {known})",
                )
                for c in unknown
            ]
        )
    base = Path(os.path.abspath(out_dir))
    _check_subject_folders(spec, subjects, base, subjects_label=subjects_label)
    plans: list[Plan] = []
    invalid: dict[str, str] = {}
    errors: list[WorkflowValidationError] = []
    for s in subjects:
        row = [
            Override(key=k, value=parse_yaml_value(v), text=v, origin=f"{subjects_label}:{s.line}: {k}")
            for k, v in s.values.items()
        ]
        if "subject" in spec.variables and "subject" not in s.values:
            row.append(
                Override(
                    key="subject",
                    value=s.id,
                    text=s.id,
                    origin=f"{subjects_label}:{s.line}: subject",
                )
            )
        try:
            plans.append(
                plan_run(
                    spec,
                    out_dir=base / s.id,
                    catalog=catalog,
                    overrides=[*overrides, *row],
                    label=s.id,
                )
            )
        except WorkflowValidationError as exc:
            invalid[s.id] = str(exc)
            errors.append(exc)
    if not plans:
        first = errors[0]
        raise WorkflowValidationError([Issue(f"subject {subjects[0].id}", str(first))]) from first
    _check_cross_subject_writes(plans)
    return BatchPlan(out_dir=base, subjects=list(subjects), plans=plans, invalid=invalid)


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _check_subject_folders(spec: WorkflowSpec, subjects: Sequence[Subject], base: Path, *, subjects_label: str) -> None:
    """Refuse subjects whose folder would collide with files the batch does not own."""
    issues: list[Issue] = []
    csv_path = Path(os.path.abspath(subjects_label))
    for s in subjects:
        folder = base / s.id
        where = f"{subjects_label}:{s.line}: subject '{s.id}'"
        if folder.exists() and not folder.is_dir():
            issues.append(
                Issue(where, f"{folder} exists and is not a folder; rename the subject or choose another --output")
            )
            continue
        for what, f in (("the workflow file", spec.file), ("the subjects file", csv_path)):
            if _inside(Path(os.path.abspath(f)), folder):
                issues.append(Issue(where, f"its output folder {folder} holds {what} {f}; choose another --output"))
    if issues:
        raise WorkflowValidationError(issues)


def _check_cross_subject_writes(plans: Sequence[Plan]) -> None:
    """Refuse a batch where one subject's outputs would replace another's input files."""
    writers: dict[Path, str] = {p: plan.label for plan in plans for step in plan.steps for p in step.output_paths()}
    issues: list[Issue] = []
    for plan in plans:
        for step in plan.steps:
            for p in step.input_paths():
                if _inside(p, plan.out_dir):
                    continue  # its own run's files: the planner linked them to their steps
                for q in (p, *p.parents):
                    label = writers.get(q)
                    if label is not None:
                        issues.append(
                            Issue(
                                f"subject {plan.label}: {step.id}",
                                f"reads {p}, which subject {label}'s run would write; "
                                "keep inputs outside the batch's output folder",
                            )
                        )
                        break
    if issues:
        raise WorkflowValidationError(issues)


def json_pointer(doc: Any, pointer: str) -> Any:
    """The value at an RFC 6901 pointer (``/frames/0/rmsd``); ``KeyError`` if absent."""
    if pointer in ("", "/"):
        return doc
    value = doc
    for raw in pointer.lstrip("/").split("/"):
        part = raw.replace("~1", "/").replace("~0", "~")
        if isinstance(value, list):
            if not part.isdigit() or int(part) >= len(value):
                raise KeyError(pointer)
            value = value[int(part)]
        elif isinstance(value, dict) and part in value:
            value = value[part]
        else:
            raise KeyError(pointer)
    return value


@dataclass(frozen=True)
class Figure:
    """A summary figure: its ``value`` (None if it could not be read) and the ``problem``."""

    value: Any
    problem: str = ""


def read_figure(out_dir: Path, spec_text: str, *, variables: Mapping[str, Any]) -> Figure:
    """Read ``path.json:/pointer`` from a subject's output folder (``${...}`` filled in)."""
    try:
        text = str(interpolate(spec_text, lambda n: variables[n] if n in variables else _undefined(n)))
    except Unresolved as exc:
        return Figure(None, str(exc))
    rel, _, pointer = text.partition(":/")
    path = out_dir / rel
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return Figure(None, f"{rel} not found")
    except (OSError, ValueError) as exc:
        return Figure(None, f"{rel}: not readable JSON ({exc})")
    try:
        return Figure(json_pointer(doc, "/" + pointer))
    except KeyError:
        return Figure(None, f"{rel} has no /{pointer}")


def _undefined(name: str) -> Any:
    raise Unresolved(f"${{{name}}}: undefined variable")


@dataclass(frozen=True)
class SubjectSummary:
    """One row of the batch summary."""

    subject: str
    status: str
    counts: dict[str, int]
    seconds: float
    figures: dict[str, Any]
    message: str
    out_dir: Path


def summarize_batch(batch: BatchPlan, results: Sequence[RunResult], *, spec: WorkflowSpec) -> list[SubjectSummary]:
    """One :class:`SubjectSummary` per subject, in CSV order, figures read from the outputs."""
    by_label = {r.plan.label: r for r in results}
    rows: list[SubjectSummary] = []
    for s in batch.subjects:
        out = batch.out_dir / s.id
        if s.id in batch.invalid:
            rows.append(
                SubjectSummary(
                    subject=s.id,
                    status="invalid",
                    counts={},
                    seconds=0.0,
                    figures=dict.fromkeys(spec.summary),
                    message=batch.invalid[s.id],
                    out_dir=out,
                )
            )
            continue
        res = by_label[s.id]
        variables = {**res.plan.variables, "subject": s.id, "out": str(out)}
        figures: dict[str, Any] = {}
        problems: list[str] = []
        for name, text in spec.summary.items():
            fig = read_figure(out, text, variables=variables)
            figures[name] = fig.value
            if fig.problem:
                problems.append(f"{name}: {fig.problem}")
        message = res.first_problem() or (("figures: " + "; ".join(problems)) if problems else "")
        rows.append(
            SubjectSummary(
                subject=s.id,
                status=res.status(),
                counts=res.counts(),
                seconds=res.seconds,
                figures=figures,
                message=message,
                out_dir=out,
            )
        )
    return rows


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    return json.dumps(value)


def write_summary_csv(path: Path, rows: Sequence[SubjectSummary], *, figure_names: Sequence[str]) -> None:
    """``summary.csv``: subject, status, step counts, seconds, the figures, message, folder."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "subject",
            "status",
            "done",
            "skipped",
            "failed",
            "blocked",
            "seconds",
            *figure_names,
            "message",
            "out_dir",
        ]
    )
    for r in rows:
        c = r.counts
        w.writerow(
            [
                r.subject,
                r.status,
                c.get("done", ""),
                c.get("skipped", ""),
                c.get("failed", ""),
                c.get("blocked", ""),
                f"{r.seconds:.3f}",
                *(_cell(r.figures.get(n)) for n in figure_names),
                r.message,
                str(r.out_dir),
            ]
        )
    atomic_write_text(path, buf.getvalue())
