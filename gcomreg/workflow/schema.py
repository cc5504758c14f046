"""The workflow file schema (``gcomreg-workflow/1``): structure checks and typed specs.

This module checks the *shape* of a workflow document (known keys, required fields,
types, names) and returns a :class:`WorkflowSpec` holding the raw values, ``${...}``
placeholders still in place. Variables, matrix expansion and the dependency graph are
resolved later by :mod:`gcomreg.workflow.plan`. The reference is docs/workflows.md.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from gcomreg.workflow.errors import Issue, WorkflowValidationError
from gcomreg.workflow.source import Document, KeyPath, load_document

__all__ = [
    "BUILTIN_VARIABLES",
    "SCHEMA",
    "StepSpec",
    "WorkflowSpec",
    "load_workflow",
    "parse_duration",
    "parse_workflow",
]

SCHEMA = "gcomreg-workflow/1"

#: Variables the runner defines; a workflow may not declare them.
BUILTIN_VARIABLES = ("out", "workflow", "workflow_dir", "profile")
#: Names reserved for ``${inputs.NAME}`` / ``${outputs.NAME}`` in raw argument lists.
RESERVED_NAMESPACES = ("inputs", "outputs")

NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
STEP_ID_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")
FILE_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")
PYTHON_TARGET_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")
WORKFLOW_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")

TOP_KEYS = (
    "schema",
    "name",
    "description",
    "vars",
    "profiles",
    "default_profile",
    "steps",
    "summary",
)
STEP_KEYS = (
    "id",
    "description",
    "command",
    "python",
    "inputs",
    "outputs",
    "args",
    "params",
    "matrix",
    "after",
    "timeout",
)


@dataclass(frozen=True)
class StepSpec:
    """One entry of ``steps:`` as written (placeholders unresolved).

    ``kind`` is ``"command"`` (``target`` is a gcomreg subcommand name) or ``"python"``
    (``target`` is ``module:function``). ``args`` is a mapping of the subcommand's parameter
    names, or a list of raw command-line tokens (command steps only); ``params`` is the
    mapping handed to a python step. ``index`` is the position in ``steps:`` (for messages).
    """

    index: int
    id: str
    kind: Literal["command", "python"]
    target: str
    inputs: dict[str, Any]
    outputs: dict[str, Any]
    args: dict[str, Any] | list[Any]
    params: dict[str, Any]
    matrix: dict[str, Any]
    after: tuple[str, ...]
    description: str = ""
    timeout: Any = None

    @property
    def path(self) -> KeyPath:
        """Key path of this step in the document: ``("steps", index)``."""
        return ("steps", self.index)


@dataclass(frozen=True)
class WorkflowSpec:
    """A structurally valid workflow document.

    ``directory`` is the folder of the workflow file: relative input paths that no step
    produces resolve against it. ``document`` keeps the line of every key for messages.
    """

    name: str
    description: str
    file: Path
    directory: Path
    variables: dict[str, Any]
    profiles: dict[str, dict[str, Any]]
    default_profile: str | None
    steps: tuple[StepSpec, ...]
    summary: dict[str, str]
    document: Document = field(repr=False)

    def step(self, step_id: str) -> StepSpec:
        for s in self.steps:
            if s.id == step_id:
                return s
        raise KeyError(step_id)


class _Checker:
    def __init__(self, doc: Document) -> None:
        self.doc = doc
        self.issues: list[Issue] = []

    def add(self, path: KeyPath, message: str) -> None:
        self.issues.append(self.doc.issue(path, message))

    def mapping(self, value: Any, path: KeyPath, *, what: str) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            self.add(path, f"{what} must be a mapping (key: value), got {_type_name(value)}")
            return {}
        return value

    def unknown_keys(self, value: Mapping[str, Any], allowed: tuple[str, ...], path: KeyPath, *, what: str) -> None:
        for key in value:
            if key not in allowed:
                hint = _close_match(key, allowed)
                self.add((*path, key), f"unknown key in {what}{hint} (allowed: {', '.join(allowed)})")

    def string(self, value: Any, path: KeyPath, *, what: str) -> str | None:
        if not isinstance(value, str):
            self.add(path, f"{what} must be a string, got {_type_name(value)}")
            return None
        return value


def _type_name(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return {
        dict: "a mapping",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
    }.get(type(value), type(value).__name__)


def _close_match(key: str, allowed: tuple[str, ...]) -> str:
    import difflib

    match = difflib.get_close_matches(key, allowed, n=1)
    return f"; did you mean '{match[0]}'?" if match else ""


def _file_section(chk: _Checker, value: Any, path: KeyPath, *, what: str) -> dict[str, Any]:
    section = chk.mapping(value, path, what=what)
    out: dict[str, Any] = {}
    for key, v in section.items():
        if not FILE_KEY_RE.match(key):
            chk.add((*path, key), "names are letters, digits, '_' and '-', starting with a letter")
            continue
        if isinstance(v, str):
            out[key] = v
        elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            out[key] = v
        else:
            chk.add((*path, key), f"a path (string) or a non-empty list of paths, got {_type_name(v)}")
    return out


def _parse_step(chk: _Checker, raw: Any, index: int) -> StepSpec | None:
    path: KeyPath = ("steps", index)
    if not isinstance(raw, dict):
        chk.add(path, f"a step must be a mapping, got {_type_name(raw)}")
        return None
    n_before = len(chk.issues)
    chk.unknown_keys(raw, STEP_KEYS, path, what="a step")
    step_id = raw.get("id")
    if step_id is None:
        chk.add(path, "missing required key 'id'")
    elif not isinstance(step_id, str) or not STEP_ID_RE.match(step_id):
        chk.add(
            (*path, "id"),
            f"{step_id!r}: a step id is letters, digits, '_' and '-', starting with a letter or '_'",
        )
    elif step_id in RESERVED_NAMESPACES:
        chk.add((*path, "id"), f"'{step_id}' is reserved (it names ${{{step_id}.NAME}} placeholders)")
    has_cmd, has_py = "command" in raw, "python" in raw
    kind: Literal["command", "python"] = "command"
    target = ""
    if has_cmd == has_py:
        chk.add(
            path,
            "a step needs exactly one of 'command' (a gcomreg subcommand) or 'python' (module:function)",
        )
    elif has_cmd:
        target = chk.string(raw["command"], (*path, "command"), what="command") or ""
    else:
        kind = "python"
        t = chk.string(raw["python"], (*path, "python"), what="python") or ""
        if t and not PYTHON_TARGET_RE.match(t):
            chk.add((*path, "python"), f"{t!r}: expected 'package.module:function'")
        target = t
    inputs = _file_section(chk, raw.get("inputs"), (*path, "inputs"), what="inputs")
    outputs = _file_section(chk, raw.get("outputs"), (*path, "outputs"), what="outputs")
    for key in inputs.keys() & outputs.keys():
        chk.add((*path, "outputs", key), f"'{key}' is declared both as an input and an output")
    args: dict[str, Any] | list[Any] = {}
    if "args" in raw:
        if kind == "python":
            chk.add((*path, "args"), "a python step takes 'params' (a command step takes 'args')")
        elif isinstance(raw["args"], list):
            args = raw["args"]
            for i, tok in enumerate(args):
                if isinstance(tok, dict | list) or tok is None:
                    chk.add(
                        (*path, "args", i),
                        f"a command-line token must be a scalar, got {_type_name(tok)}",
                    )
        elif isinstance(raw["args"], dict):
            args = raw["args"]
            for key in set(args) & (inputs.keys() | outputs.keys()):
                chk.add((*path, "args", key), f"'{key}' is also declared under inputs or outputs")
        else:
            chk.add(
                (*path, "args"),
                "args must be a mapping of the subcommand's parameters "
                f"or a list of command-line tokens, got {_type_name(raw['args'])}",
            )
    params: dict[str, Any] = {}
    if "params" in raw:
        if kind == "command":
            chk.add((*path, "params"), "a command step takes 'args' (a python step takes 'params')")
        else:
            params = chk.mapping(raw["params"], (*path, "params"), what="params")
    matrix = chk.mapping(raw.get("matrix"), (*path, "matrix"), what="matrix")
    for key, values in matrix.items():
        if not NAME_RE.match(key):
            chk.add((*path, "matrix", key), "a matrix key is a variable name (letters, digits, '_')")
        elif key in BUILTIN_VARIABLES:
            chk.add((*path, "matrix", key), f"'{key}' is a built-in variable")
        if isinstance(values, list):
            if not values:
                chk.add((*path, "matrix", key), "an empty list would remove the step")
        elif isinstance(values, int) and not isinstance(values, bool):
            if values < 1:
                chk.add((*path, "matrix", key), f"a count N takes the values 0..N-1; got {values}")
        elif not isinstance(values, str):
            chk.add(
                (*path, "matrix", key),
                f"a list of values, a count, or '${{variable}}' holding one; got {_type_name(values)}",
            )
    after_raw = raw.get("after", [])
    after: tuple[str, ...] = ()
    if isinstance(after_raw, str):
        after = (after_raw,)
    elif isinstance(after_raw, list) and all(isinstance(a, str) for a in after_raw):
        after = tuple(after_raw)
    else:
        chk.add((*path, "after"), f"a step id or a list of step ids, got {_type_name(after_raw)}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        chk.add((*path, "description"), "must be a string")
        description = ""
    timeout = raw.get("timeout")
    if timeout is not None:
        if isinstance(timeout, str) and "${" in timeout:
            pass  # checked once interpolated
        else:
            try:
                parse_duration(timeout)
            except ValueError as exc:
                chk.add((*path, "timeout"), str(exc))
    if len(chk.issues) > n_before or not isinstance(step_id, str):
        return None
    return StepSpec(
        index=index,
        id=step_id,
        kind=kind,
        target=target,
        inputs=inputs,
        outputs=outputs,
        args=args,
        params=params,
        matrix=matrix,
        after=after,
        description=description,
        timeout=timeout,
    )


_DURATION = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(s|m|min|h)?\s*$")


def parse_duration(value: Any) -> float:
    """A time limit in seconds: a positive number, or text such as ``90s``, ``10m``, ``1.5h``.

    Raises ``ValueError`` saying what is expected.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ValueError(f"a time limit is seconds (a number) or text like '10m', got {value!r}")
    if isinstance(value, str):
        m = _DURATION.match(value)
        if m is None:
            raise ValueError(f"{value!r}: a time limit is seconds (a number) or text like '90s', '10m', '2h'")
        seconds = float(m.group(1)) * {None: 1, "s": 1, "m": 60, "min": 60, "h": 3600}[m.group(2)]
    else:
        seconds = float(value)
    if not (seconds > 0 and seconds < 1e9):
        raise ValueError(f"{value!r}: a time limit must be more than 0 seconds")
    return seconds


def parse_workflow(doc: Document, *, file: str | os.PathLike[str]) -> WorkflowSpec:
    """Check the structure of a parsed workflow document; raise every problem found."""
    chk = _Checker(doc)
    path = Path(file)
    data = doc.data
    if not isinstance(data, dict):
        raise WorkflowValidationError(
            [doc.issue((), f"a workflow is a mapping with at least 'schema: {SCHEMA}' and 'steps:'")]
        )
    chk.unknown_keys(data, TOP_KEYS, (), what="the workflow")
    schema = data.get("schema")
    if schema is None:
        chk.add((), f"missing required key 'schema' (write 'schema: {SCHEMA}')")
    elif schema != SCHEMA:
        chk.add(("schema",), f"{schema!r} is not supported (this gcomreg reads {SCHEMA!r})")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not WORKFLOW_NAME_RE.match(name):
        chk.add(("name",), f"{name!r}: a workflow name is letters, digits, '_', '-' and '.'")
        name = path.stem
    description = data.get("description", "")
    if not isinstance(description, str):
        chk.add(("description",), "must be a string")
        description = ""
    variables = chk.mapping(data.get("vars"), ("vars",), what="vars")
    for key in variables:
        if not NAME_RE.match(key):
            chk.add(
                ("vars", key),
                "a variable name is letters, digits and '_', not starting with a digit",
            )
        elif key in BUILTIN_VARIABLES or key in RESERVED_NAMESPACES:
            chk.add(
                ("vars", key),
                f"'{key}' is a built-in variable (built-ins: {', '.join(BUILTIN_VARIABLES)})",
            )
    profiles_raw = chk.mapping(data.get("profiles"), ("profiles",), what="profiles")
    profiles: dict[str, dict[str, Any]] = {}
    for pname, values in profiles_raw.items():
        vals = chk.mapping(values, ("profiles", pname), what=f"profile '{pname}'")
        for key in vals:
            if key not in variables:
                chk.add(
                    ("profiles", pname, key),
                    f"profile '{pname}' sets '{key}', which is not declared under vars",
                )
        profiles[pname] = dict(vals)
    default_profile = data.get("default_profile")
    if default_profile is not None:
        if not isinstance(default_profile, str) or default_profile not in profiles:
            chk.add(
                ("default_profile",),
                f"{default_profile!r} is not one of the profiles ({', '.join(profiles) or 'none declared'})",
            )
            default_profile = None
    elif "full" in profiles:
        default_profile = "full"
    summary_raw = chk.mapping(data.get("summary"), ("summary",), what="summary")
    summary: dict[str, str] = {}
    for key, value in summary_raw.items():
        if not isinstance(value, str) or ":/" not in value:
            chk.add(("summary", key), "expected 'path/to/file.json:/json/pointer'")
        else:
            summary[key] = value
    steps_raw = data.get("steps")
    steps: list[StepSpec] = []
    if steps_raw is None:
        chk.add((), "missing required key 'steps'")
    elif not isinstance(steps_raw, list) or not steps_raw:
        chk.add(("steps",), "steps must be a non-empty list")
    else:
        seen: dict[str, int] = {}
        for i, raw in enumerate(steps_raw):
            step = _parse_step(chk, raw, i)
            if step is None:
                continue
            if step.id in seen:
                chk.add(
                    ("steps", i, "id"),
                    f"duplicate step id '{step.id}' (also steps[{seen[step.id]}])",
                )
                continue
            seen[step.id] = i
            steps.append(step)
    if chk.issues:
        raise WorkflowValidationError(chk.issues)
    return WorkflowSpec(
        name=name,
        description=description,
        file=path.resolve(),
        directory=path.resolve().parent,
        variables=dict(variables),
        profiles=profiles,
        default_profile=default_profile,
        steps=tuple(steps),
        summary=summary,
        document=doc,
    )


def load_workflow(path: str | os.PathLike[str]) -> WorkflowSpec:
    """Read a workflow file and check its structure (see :func:`parse_workflow`)."""
    return parse_workflow(load_document(path), file=path)
