"""YAML documents that remember where each value came from.

:func:`load_document` parses a YAML file into plain Python values (dicts, lists, scalars as
the YAML 1.1 safe loader types them) and keeps, for every key path such as
``("steps", 3, "args", "output")``, the 1-based line it was written on, so that validation
messages can say ``workflow.yaml:14: steps[3].args.output: ...``. Duplicate mapping keys,
which the plain safe loader silently collapses, are reported as errors.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gcomreg.workflow.errors import Issue, WorkflowError, WorkflowValidationError

__all__ = ["Document", "KeyPath", "format_key_path", "load_document", "parse_document"]

KeyPath = tuple[str | int, ...]


def format_key_path(path: KeyPath) -> str:
    """``("steps", 3, "args", "output")`` → ``steps[3].args.output``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


@dataclass
class Document:
    """Parsed YAML (``data``) plus the line of every key path (``lines``, 1-based)."""

    label: str
    data: Any
    lines: dict[KeyPath, int] = field(default_factory=dict)

    def line(self, path: KeyPath) -> int | None:
        """The line of ``path``, or of its nearest ancestor that has one."""
        p = tuple(path)
        while p:
            if p in self.lines:
                return self.lines[p]
            p = p[:-1]
        return self.lines.get((), None)

    def where(self, path: KeyPath, *, note: str = "") -> str:
        """``label:line: key.path`` (and `` (note)`` if given), for messages."""
        line = self.line(path)
        head = f"{self.label}:{line}" if line is not None else self.label
        key = format_key_path(path)
        if note:
            key = f"{key} ({note})" if key else f"({note})"
        return f"{head}: {key}" if key else head

    def issue(self, path: KeyPath, message: str, *, note: str = "") -> Issue:
        return Issue(self.where(path, note=note), message)


class _Builder:
    """Turns a composed YAML node tree into Python values, recording lines per key path."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.lines: dict[KeyPath, int] = {}
        self.issues: list[Issue] = []
        self._constructor = yaml.SafeLoader("")

    def build(self, node: yaml.Node, path: KeyPath) -> Any:
        if isinstance(node, yaml.MappingNode):
            self._constructor.flatten_mapping(node)  # YAML merge keys (<<: *anchor)
            out: dict[str, Any] = {}
            for key_node, value_node in node.value:
                key = self._constructor.construct_object(key_node, deep=True)
                if not isinstance(key, str):
                    key = str(key)
                child = (*path, key)
                line = key_node.start_mark.line + 1
                if key in out:
                    where = f"{self.label}:{line}: {format_key_path(child)}"
                    self.issues.append(Issue(where, "duplicate key (the first one would be lost)"))
                    continue
                self.lines[child] = line
                out[key] = self.build(value_node, child)
            return out
        if isinstance(node, yaml.SequenceNode):
            items = []
            for i, item in enumerate(node.value):
                item_path: KeyPath = (*path, i)
                self.lines[item_path] = item.start_mark.line + 1
                items.append(self.build(item, item_path))
            return items
        return self._constructor.construct_object(node, deep=True)


def parse_document(text: str, *, label: str) -> Document:
    """Parse YAML ``text``; ``label`` (usually the file name) prefixes every message."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = exc.problem or exc.context or "invalid YAML"
        raise WorkflowError(f"{label}{line}: not valid YAML ({problem})") from exc
    except yaml.YAMLError as exc:
        raise WorkflowError(f"{label}: not valid YAML ({exc})") from exc
    if node is None:
        return Document(label=label, data=None)
    builder = _Builder(label)
    try:
        data = builder.build(node, ())
    except yaml.constructor.ConstructorError as exc:
        mark = exc.problem_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        raise WorkflowError(f"{label}{line}: {exc.problem}") from exc
    if builder.issues:
        raise WorkflowValidationError(builder.issues)
    builder.lines[()] = node.start_mark.line + 1
    return Document(label=label, data=data, lines=builder.lines)


def load_document(path: str | os.PathLike[str]) -> Document:
    """Read and parse a YAML file; the label in messages is the path as given."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise WorkflowError(f"{p}: no such workflow file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise WorkflowError(f"{p}: cannot read the workflow file ({exc})") from exc
    return parse_document(text, label=str(path))
