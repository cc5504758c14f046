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

__all__ = ["Document", "KeyPath", "format_key_path", "load_document", "parse_document", "read_text_file"]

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


#: Bounds on what a workflow document may expand to: nesting depth, and the number of values
#: after YAML aliases are expanded (an "alias bomb" of a few lines otherwise expands to
#: billions of values). Real workflows use a few thousand values at most.
MAX_DEPTH = 64
MAX_VALUES = 200_000
MAX_FILE_BYTES = 4 << 20

_MERGE_TAG = "tag:yaml.org,2002:merge"
_TIMESTAMP_TAG = "tag:yaml.org,2002:timestamp"
_PLAIN_TAGS = frozenset("tag:yaml.org,2002:" + t for t in ("str", "int", "float", "bool", "null", "seq", "map"))


class _DocumentTooBig(Exception):
    """The document nests too deeply, expands to too many values, or refers to itself."""

    def __init__(self, line: int, message: str) -> None:
        super().__init__(message)
        self.line = line
        self.message = message


class _Builder:
    """Turns a composed YAML node tree into Python values, recording lines per key path.

    Aliases are expanded here, under bounds: an anchor used inside its own definition, more
    than :data:`MAX_DEPTH` levels of nesting, or more than :data:`MAX_VALUES` values in all
    stop the build with a message instead of recursing or allocating without end. Keys must
    be scalars; tags other than the plain YAML types are refused (a timestamp stays text).
    """

    def __init__(self, label: str) -> None:
        self.label = label
        self.lines: dict[KeyPath, int] = {}
        self.issues: list[Issue] = []
        self._constructor = yaml.SafeLoader("")
        self._active: set[int] = set()
        self._count = 0

    def _enter(self, node: yaml.Node, depth: int) -> None:
        line = node.start_mark.line + 1
        self._count += 1
        if self._count > MAX_VALUES:
            raise _DocumentTooBig(
                line,
                f"the document expands to more than {MAX_VALUES} values (aliases of aliases: a YAML expansion bomb?)",
            )
        if depth > MAX_DEPTH:
            raise _DocumentTooBig(line, f"values nest more than {MAX_DEPTH} levels deep")
        if id(node) in self._active:
            raise _DocumentTooBig(line, "an alias refers to the anchor it is inside (a value cannot contain itself)")

    def scalar(self, node: yaml.Node) -> Any:
        if node.tag == _TIMESTAMP_TAG:
            return str(node.value)  # dates stay the text written (a path part, a label)
        if node.tag not in _PLAIN_TAGS:
            raise _DocumentTooBig(
                node.start_mark.line + 1,
                f"the YAML tag {node.tag.replace('tag:yaml.org,2002:', '!!')!r} is not supported "
                "(use plain strings, numbers, booleans, lists and mappings)",
            )
        try:
            return self._constructor.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, TypeError, ArithmeticError, LookupError) as exc:
            # LookupError: PyYAML's int constructor indexes the text (``!!int ''`` raised IndexError)
            raise _DocumentTooBig(
                node.start_mark.line + 1, f"{node.value!r} is not a valid {node.tag.rsplit(':', 1)[-1]}"
            ) from exc

    def build(self, node: yaml.Node, path: KeyPath, depth: int = 0) -> Any:
        self._enter(node, depth)
        self._active.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                return self._mapping(node, path, depth)
            if isinstance(node, yaml.SequenceNode):
                if node.tag not in _PLAIN_TAGS:
                    return self.scalar(node)
                items = []
                for i, item in enumerate(node.value):
                    item_path: KeyPath = (*path, i)
                    self.lines[item_path] = item.start_mark.line + 1
                    items.append(self.build(item, item_path, depth + 1))
                return items
            return self.scalar(node)
        finally:
            self._active.discard(id(node))

    def _mapping(self, node: yaml.MappingNode, path: KeyPath, depth: int) -> dict[str, Any]:
        if node.tag not in _PLAIN_TAGS:
            self.scalar(node)  # raises: !!set, !!omap, ...
        out: dict[str, Any] = {}
        merged: dict[str, tuple[Any, int]] = {}
        for key_node, value_node in node.value:
            line = key_node.start_mark.line + 1
            if key_node.tag == _MERGE_TAG:  # YAML merge keys (<<: *anchor or <<: [*a, *b])
                sources = value_node.value if isinstance(value_node, yaml.SequenceNode) else [value_node]
                for src in sources:
                    if not isinstance(src, yaml.MappingNode):
                        raise _DocumentTooBig(line, "a merge key (<<) takes a mapping or a list of mappings")
                    value = self.build(src, path, depth + 1)
                    for k, v in value.items():
                        merged.setdefault(k, (v, line))
                continue
            if not isinstance(key_node, yaml.ScalarNode):
                raise _DocumentTooBig(line, "a key must be a plain value, not a list or mapping")
            self._enter(key_node, depth + 1)
            key = self.scalar(key_node)
            if not isinstance(key, str):
                key = str(key)
            child = (*path, key)
            if key in out:
                where = f"{self.label}:{line}: {format_key_path(child)}"
                self.issues.append(Issue(where, "duplicate key (the first one would be lost)"))
                continue
            self.lines[child] = line
            out[key] = self.build(value_node, child, depth + 1)
        for k, (v, line) in merged.items():
            if k not in out:
                out[k] = v
                self.lines.setdefault((*path, k), line)
        return out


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
        raise WorkflowError(f"{label}: not valid YAML ({' '.join(str(exc).split())})") from exc
    except RecursionError as exc:
        raise WorkflowError(f"{label}: not valid YAML (nested too deeply)") from exc
    if node is None:
        return Document(label=label, data=None)
    builder = _Builder(label)
    try:
        data = builder.build(node, ())
    except _DocumentTooBig as exc:
        raise WorkflowError(f"{label}:{exc.line}: {exc.message}") from None
    except RecursionError:
        raise WorkflowError(f"{label}: values nest too deeply") from None
    if builder.issues:
        raise WorkflowValidationError(builder.issues)
    builder.lines[()] = node.start_mark.line + 1
    return Document(label=label, data=data, lines=builder.lines)


def read_text_file(path: Path, *, what: str, max_bytes: int, encoding: str = "utf-8") -> str:
    """The text of the ``what`` file (``workflow``, ``subjects``) at ``path``; a :class:`WorkflowError`
    naming the file when it is missing, unreadable, not text in ``encoding`` or over ``max_bytes``."""
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise WorkflowError(f"{path}: {size} bytes; a {what} file is at most {max_bytes} bytes")
        return path.read_text(encoding=encoding)
    except FileNotFoundError as exc:
        raise WorkflowError(f"{path}: no such {what} file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise WorkflowError(f"{path}: cannot read the {what} file ({exc})") from exc


def load_document(path: str | os.PathLike[str]) -> Document:
    """Read and parse a YAML file; the label in messages is the path as given."""
    text = read_text_file(Path(path), what="workflow", max_bytes=MAX_FILE_BYTES)
    return parse_document(text, label=str(path))
