"""The workflow file schema (``gcomreg-workflow/1``): structure checks and typed specs.

The shape of a workflow document (known keys, required fields, types, names) is data: the
JSON Schema ``workflow.schema.json`` beside this module (draft 2020-12; an editor can use it
for completion). :func:`parse_workflow` checks a document against it with ``jsonschema``,
turns every error into an :class:`~gcomreg.workflow.errors.Issue` at the line of its key,
adds the few rules a schema cannot say (:func:`_cross_checks`) and returns a
:class:`WorkflowSpec` holding the raw values, ``${...}`` placeholders still in place.
Variables, matrix expansion and the dependency graph are resolved later by
:mod:`gcomreg.workflow.plan`. The reference is docs/workflows.md.

The schema's own keys ``x-message`` (a message template, or one per failing keyword),
``x-what`` (what an unknown key is in) and ``x-missing`` (the message for a missing required
key) only word gcomreg's messages; other JSON Schema tools ignore them.
"""

from __future__ import annotations

import difflib
import functools
import json
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from gcomreg.workflow.errors import WorkflowValidationError
from gcomreg.workflow.source import Document, KeyPath, load_document

if TYPE_CHECKING:
    from jsonschema import Draft202012Validator, ValidationError

__all__ = [
    "BUILTIN_VARIABLES",
    "JSON_SCHEMA",
    "SCHEMA",
    "StepSpec",
    "WorkflowSpec",
    "load_workflow",
    "parse_duration",
    "parse_workflow",
]

#: The JSON Schema of a workflow document (``workflow.schema.json``, package data).
JSON_SCHEMA: dict[str, Any] = json.loads(
    resources.files("gcomreg.workflow").joinpath("workflow.schema.json").read_text(encoding="utf-8")
)
_STEP = JSON_SCHEMA["$defs"]["step"]

# The names the schema defines, for the modules that need them in Python.
SCHEMA: str = JSON_SCHEMA["properties"]["schema"]["const"]
#: Variables the runner defines; a workflow may not declare them.
BUILTIN_VARIABLES: tuple[str, ...] = tuple(_STEP["properties"]["matrix"]["propertyNames"]["not"]["enum"])
#: Names reserved for ``${inputs.NAME}`` / ``${outputs.NAME}`` in raw argument lists.
RESERVED_NAMESPACES: tuple[str, ...] = tuple(JSON_SCHEMA["$defs"]["step_id"]["not"]["enum"])
NAME_RE = re.compile(JSON_SCHEMA["$defs"]["variable_name"]["pattern"])
STEP_ID_RE = re.compile(JSON_SCHEMA["$defs"]["step_id"]["pattern"])
FILE_KEY_RE = re.compile(JSON_SCHEMA["$defs"]["file_key"]["pattern"])
PYTHON_TARGET_RE = re.compile(_STEP["properties"]["python"]["pattern"])
WORKFLOW_NAME_RE = re.compile(JSON_SCHEMA["properties"]["name"]["pattern"])
TOP_KEYS: tuple[str, ...] = tuple(JSON_SCHEMA["properties"])
STEP_KEYS: tuple[str, ...] = tuple(_STEP["properties"])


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


#: How messages name the JSON Schema types, and the type of each YAML value.
_TYPE_NAMES = {
    "object": "a mapping",
    "array": "a list",
    "string": "a string",
    "number": "a number",
    "integer": "an integer",
    "boolean": "a boolean",
    "null": "nothing (null)",
}
_JSON_TYPES = {dict: "object", list: "array", str: "string", float: "number", int: "integer", bool: "boolean"}


def _type_name(value: Any) -> str:
    if value is None:
        return _TYPE_NAMES["null"]
    json_type = _JSON_TYPES.get(type(value))
    return _TYPE_NAMES[json_type] if json_type else type(value).__name__


@functools.cache
def _validator() -> Draft202012Validator:
    """The schema's validator, made on first use (``jsonschema`` takes a while to import)."""
    from jsonschema import Draft202012Validator

    return Draft202012Validator(JSON_SCHEMA)


def _schema_nodes(schema_path: Sequence[str | int]) -> list[dict[str, Any]]:
    """The schema nodes holding a failing keyword: the one it sits in and those ``$ref``-ing it.

    ``jsonschema`` leaves ``$ref`` hops out of an error's schema path, so they are followed
    here (local ``#/$defs/...`` references only). Outermost first.
    """

    def deref(node: dict[str, Any]) -> dict[str, Any]:
        return JSON_SCHEMA["$defs"][node["$ref"].rsplit("/", 1)[-1]]

    node: Any = JSON_SCHEMA
    for part in schema_path[:-1]:
        while isinstance(part, str) and part not in node and "$ref" in node:
            node = deref(node)
        node = node[part]
    chain = [node]
    while schema_path and schema_path[-1] not in chain[-1] and "$ref" in chain[-1]:
        chain.append(deref(chain[-1]))
    return chain


def _message(error: ValidationError, path: KeyPath, nodes: list[dict[str, Any]]) -> str:
    """gcomreg's wording of one schema error (the ``x-message`` of its ``nodes`` if they have one)."""
    for node in reversed(nodes):  # the innermost x-message for this keyword wins
        template = node.get("x-message")
        if isinstance(template, dict):
            template = template.get(error.validator)
        if template is not None:
            key = next((p for p in reversed(path) if isinstance(p, str)), "")
            return str(template).format(value=error.instance, type=_type_name(error.instance), key=key)
    if error.validator == "type":
        expected = error.validator_value if isinstance(error.validator_value, list) else [error.validator_value]
        return f"must be {' or '.join(_TYPE_NAMES[t] for t in expected)}, got {_type_name(error.instance)}"
    return error.message


def _schema_issues(doc: Document) -> Iterator[tuple[KeyPath, str]]:
    """Every schema error of the document, as (key path, message)."""
    missing_seen: set[KeyPath] = set()
    for error in _validator().iter_errors(doc.data):
        path: KeyPath = tuple(error.absolute_path)
        nodes = _schema_nodes(list(error.absolute_schema_path))
        node = nodes[-1]
        if error.validator == "additionalProperties":  # unknown keys, with a close match
            allowed = tuple(node["properties"])
            for key in error.instance:
                if key not in allowed:
                    match = difflib.get_close_matches(key, allowed, n=1)
                    hint = f"; did you mean '{match[0]}'?" if match else ""
                    yield (*path, key), f"unknown key in {node['x-what']}{hint} (allowed: {', '.join(allowed)})"
        elif error.validator == "required":  # one error per missing key; said once per mapping
            if path not in missing_seen:
                missing_seen.add(path)
                for key in error.validator_value:
                    if key not in error.instance:
                        default = f"missing required key '{key}'"
                        yield path, node["properties"][key].get("x-missing", default)
        elif "propertyNames" in error.absolute_schema_path:  # a bad key: point at the key itself
            yield (*path, error.instance), _message(error, path, nodes)
        else:
            yield path, _message(error, path, nodes)


def _mapping(value: Any) -> dict[str, Any]:
    """``value`` if it is a mapping, else ``{}`` (the schema reports what else it is)."""
    return value if isinstance(value, dict) else {}


def _cross_checks(data: dict[str, Any]) -> Iterator[tuple[KeyPath, str]]:
    """The rules the schema cannot say, each relating two or more values of the document."""
    variables, profiles = _mapping(data.get("vars")), _mapping(data.get("profiles"))
    for pname, values in profiles.items():  # profiles set declared variables only
        for key in _mapping(values):
            if key not in variables:
                yield ("profiles", pname, key), f"profile '{pname}' sets '{key}', which is not declared under vars"
    default_profile = data.get("default_profile")
    if isinstance(default_profile, str) and default_profile not in profiles:
        names = ", ".join(profiles) or "none declared"
        yield ("default_profile",), f"{default_profile!r} is not one of the profiles ({names})"
    steps = data.get("steps")
    seen: dict[str, int] = {}
    for index, raw in enumerate(steps if isinstance(steps, list) else ()):
        if not isinstance(raw, dict):
            continue
        path: KeyPath = ("steps", index)
        step_id = raw.get("id")
        if isinstance(step_id, str):  # step ids are unique
            if step_id in seen:
                yield (*path, "id"), f"duplicate step id '{step_id}' (also steps[{seen[step_id]}])"
            seen.setdefault(step_id, index)
        if ("command" in raw) == ("python" in raw):
            yield path, "a step needs exactly one of 'command' (a gcomreg subcommand) or 'python' (module:function)"
        elif "python" in raw and "args" in raw:
            yield (*path, "args"), "a python step takes 'params' (a command step takes 'args')"
        elif "command" in raw and "params" in raw:
            yield (*path, "params"), "a command step takes 'args' (a python step takes 'params')"
        inputs, outputs = _mapping(raw.get("inputs")), _mapping(raw.get("outputs"))
        for key in sorted(inputs.keys() & outputs.keys()):  # a file is read or written, not both
            yield (*path, "outputs", key), f"'{key}' is declared both as an input and an output"
        if "command" in raw:  # a file parameter is declared once
            for key in sorted(_mapping(raw.get("args")).keys() & (inputs.keys() | outputs.keys())):
                yield (*path, "args", key), f"'{key}' is also declared under inputs or outputs"
        timeout = raw.get("timeout")  # time limits: parsed here, unless written as a placeholder
        if isinstance(timeout, int | float | str) and not isinstance(timeout, bool) and "${" not in str(timeout):
            try:
                parse_duration(timeout)
            except ValueError as exc:
                yield (*path, "timeout"), str(exc)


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
    """Check the structure of a parsed workflow document; raise every problem found, by line."""
    path = Path(file)
    found = list(_schema_issues(doc))
    data = doc.data
    if isinstance(data, dict):
        found += _cross_checks(data)
    if found:
        order = sorted(range(len(found)), key=lambda i: (doc.line(found[i][0]) or 0, i))
        raise WorkflowValidationError([doc.issue(*found[i]) for i in order])
    assert isinstance(data, dict)  # the schema says so
    steps = [_step_spec(index, raw) for index, raw in enumerate(data["steps"])]
    profiles = {name: dict(values or {}) for name, values in (data.get("profiles") or {}).items()}
    default_profile = data.get("default_profile")
    if default_profile is None and "full" in profiles:
        default_profile = "full"
    return WorkflowSpec(
        name=data.get("name", path.stem),
        description=data.get("description", ""),
        file=path.resolve(),
        directory=path.resolve().parent,
        variables=dict(data.get("vars") or {}),
        profiles=profiles,
        default_profile=default_profile,
        steps=tuple(steps),
        summary=dict(data.get("summary") or {}),
        document=doc,
    )


def _step_spec(index: int, raw: dict[str, Any]) -> StepSpec:
    """The spec of one valid entry of ``steps:``."""
    after = raw.get("after", [])
    return StepSpec(
        index=index,
        id=raw["id"],
        kind="command" if "command" in raw else "python",
        target=raw.get("command", raw.get("python", "")),
        inputs=dict(raw.get("inputs") or {}),
        outputs=dict(raw.get("outputs") or {}),
        args=raw.get("args", {}),
        params=dict(raw.get("params") or {}),
        matrix=dict(raw.get("matrix") or {}),
        after=(after,) if isinstance(after, str) else tuple(after),
        description=raw.get("description", ""),
        timeout=raw.get("timeout"),
    )


def load_workflow(path: str | os.PathLike[str]) -> WorkflowSpec:
    """Read a workflow file and check its structure (see :func:`parse_workflow`)."""
    return parse_workflow(load_document(path), file=path)
