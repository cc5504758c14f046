"""Planning: variables, profiles, matrix expansion, paths, command lines and the graph.

:func:`plan_run` turns a :class:`~gcomreg.workflow.schema.WorkflowSpec` into a
:class:`Plan`: every step expanded and fully resolved (absolute paths, the exact command
line), the dependency graph, and a digest of each step's invocation for the skipping
rules. It validates everything that can be checked before anything runs and raises one
:class:`~gcomreg.workflow.errors.WorkflowValidationError` listing every problem, each
with its file, line and key. Planning reads the file system only to check that inputs
nobody produces exist.

Paths: an output path is relative to the run's output folder (absolute outputs must lie
inside it). A relative input path is the output of the same name if a step declares one,
otherwise it is relative to the folder of the workflow file. Absolute paths are kept.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import os
import re
import sys
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from gcomreg.workflow.errors import Issue, WorkflowValidationError
from gcomreg.workflow.graph import Graph, find_cycle, producer_of, topological_order
from gcomreg.workflow.hashing import defines_name, json_digest, locate_module, module_source_digest
from gcomreg.workflow.schema import RESERVED_NAMESPACES, StepSpec, WorkflowSpec, parse_duration
from gcomreg.workflow.variables import (
    Override,
    Unresolved,
    coerce_like,
    format_scalar,
    interpolate,
    resolve_variables,
)

__all__ = [
    "STATE_DIR",
    "ArgvProblem",
    "CommandCatalog",
    "CommandLine",
    "FileValue",
    "Plan",
    "PlannedStep",
    "plan_run",
]

#: Folder inside the output folder holding the runner's own files (state, hashes, logs).
STATE_DIR = ".gcomreg-run"

FileValue = Path | list[Path]

#: The most steps one matrix step may expand to.
MAX_EXPANSIONS = 10_000


@dataclass(frozen=True)
class ArgvProblem:
    """A step argument the subcommand cannot take: ``section`` is inputs/outputs/args or ''."""

    section: str
    key: str
    message: str


@dataclass(frozen=True)
class CommandLine:
    """The command-line tokens for one step (``argv[0]`` is the subcommand) and any problems."""

    argv: list[str]
    problems: list[ArgvProblem] = field(default_factory=list)


class CommandCatalog(Protocol):
    """What the planner needs to know about gcomreg's subcommands.

    The command line implements it from its click group (:mod:`gcomreg.cli.catalog`), so
    the engine itself does not depend on click.
    """

    @property
    def entry_point(self) -> str:
        """``module:function`` running one command line (an argv list); returns the exit code."""
        ...

    def names(self) -> Collection[str]:
        """The subcommands a workflow step may name."""
        ...

    def build_argv(
        self,
        command: str,
        *,
        inputs: Mapping[str, str | list[str]],
        outputs: Mapping[str, str | list[str]],
        args: Mapping[str, Any],
    ) -> CommandLine:
        """The tokens for ``command`` given its file parameters (absolute paths) and other args."""
        ...


@dataclass(frozen=True)
class PlannedStep:
    """One step of a run, fully resolved.

    ``id`` is the expanded id (``recon[noise=1M,config=1]`` for a matrix step, whose
    ``matrix`` holds the combination). ``inputs``/``outputs`` map declared names to absolute
    paths; ``argv`` is the command line for a command step (empty for a python step, which
    gets ``params``). ``input_matrix[name]`` gives, for an input that is one reference to a
    matrix step (``${recon.image}``), the matrix combination of each of its paths.
    ``spec_digest`` fingerprints the invocation (paths written relative to the output and
    workflow folders, so a moved output folder does not re-run); ``seeds`` lists every
    parameter whose name contains ``seed``; ``timeout_s`` is the step's own time limit
    (seconds, None for none; not part of the digest: changing it does not re-run the step).
    """

    id: str
    base_id: str
    spec_index: int
    matrix: dict[str, Any]
    kind: str
    target: str
    argv: list[str]
    params: dict[str, Any]
    inputs: dict[str, FileValue]
    outputs: dict[str, FileValue]
    input_matrix: dict[str, list[dict[str, Any]]]
    deps: frozenset[str]
    spec_digest: str
    seeds: dict[str, Any]
    timeout_s: float | None = None

    def input_paths(self) -> list[Path]:
        return _flatten_files(self.inputs)

    def output_paths(self) -> list[Path]:
        return _flatten_files(self.outputs)


@dataclass(frozen=True)
class Plan:
    """A validated, expanded run of one workflow into one output folder.

    ``steps`` are in a dependency order (file order where free). ``label`` names the run
    in a batch (the subject), empty otherwise. ``entry_point`` runs command steps.
    """

    spec: WorkflowSpec
    out_dir: Path
    label: str
    profile: str | None
    variables: dict[str, Any]
    overrides: dict[str, Any]
    steps: tuple[PlannedStep, ...]
    graph: Graph
    entry_point: str

    @property
    def state_dir(self) -> Path:
        return self.out_dir / STATE_DIR

    @functools.cached_property
    def _by_id(self) -> dict[str, PlannedStep]:
        return {s.id: s for s in self.steps}

    def step(self, step_id: str) -> PlannedStep:
        """The step with this (expanded) id; ``KeyError`` if there is none."""
        return self._by_id[step_id]


def _flatten_files(files: Mapping[str, FileValue]) -> list[Path]:
    out: list[Path] = []
    for v in files.values():
        out.extend(v if isinstance(v, list) else [v])
    return out


_REF_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)\.([A-Za-z_][A-Za-z0-9_-]*)$")
_WHOLE_REF = re.compile(r"^\$\{\s*([A-Za-z_][A-Za-z0-9_-]*)\.([A-Za-z_][A-Za-z0-9_-]*)\s*\}$")


@dataclass
class _Draft:
    spec: StepSpec
    id: str
    combo: dict[str, Any]
    lookup: Callable[[str], Any]
    note: str
    outputs: dict[str, FileValue] = field(default_factory=dict)
    inputs: dict[str, FileValue] = field(default_factory=dict)
    input_matrix: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    args: dict[str, Any] | list[Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    argv: list[str] = field(default_factory=list)
    timeout_s: float | None = None
    ok: bool = True


class _Planner:
    def __init__(self, spec: WorkflowSpec, *, out_dir: Path, catalog: CommandCatalog, label: str) -> None:
        self.spec = spec
        self.doc = spec.document
        self.out_dir = Path(os.path.abspath(out_dir))
        self.catalog = catalog
        self.label = label
        self.issues: list[Issue] = []

    def add(self, path: tuple[str | int, ...], message: str, *, note: str = "") -> None:
        self.issues.append(self.doc.issue(path, message, note=note))

    def refuse(self, d: _Draft, path: tuple[str | int, ...], message: str) -> None:
        """An issue at ``path`` (with the step's note) that keeps step ``d`` out of the plan."""
        self.add(path, message, note=d.note)
        d.ok = False

    def check(self) -> None:
        if self.issues:
            raise WorkflowValidationError(self.issues)

    # -- variables -------------------------------------------------------------------------
    def variables(self, overrides: Sequence[Override]) -> tuple[dict[str, Any], str | None, dict[str, Any]]:
        spec = self.spec
        profile = spec.default_profile
        for ov in overrides:
            if ov.key != "profile":
                continue
            if not spec.profiles:
                self.issues.append(Issue(ov.origin, "this workflow declares no profiles"))
            elif not isinstance(ov.value, str) or ov.value not in spec.profiles:
                self.issues.append(
                    Issue(
                        ov.origin,
                        f"{ov.text!r} is not a profile of this workflow ({', '.join(spec.profiles)})",
                    )
                )
            else:
                profile = ov.value
        raw = dict(spec.variables)
        origins = {k: self.doc.where(("vars", k)) for k in raw}
        if profile is not None:
            for k, v in spec.profiles[profile].items():
                raw[k] = v
                origins[k] = self.doc.where(("profiles", profile, k))
        applied: dict[str, Any] = {}
        for ov in overrides:
            if ov.key == "profile":
                continue
            if ov.key not in spec.variables:
                known = ", ".join(sorted(spec.variables)) or "none"
                self.issues.append(
                    Issue(
                        ov.origin,
                        f"the workflow has no variable '{ov.key}' (variables: {known}; or 'profile')",
                    )
                )
                continue
            try:
                value = coerce_like(ov.value, spec.variables[ov.key], text=ov.text)
            except ValueError as exc:
                self.issues.append(Issue(ov.origin, f"{ov.text!r}: {exc}"))
                continue
            raw[ov.key] = value
            applied[ov.key] = value
            origins[ov.key] = ov.origin
        builtins = {
            "out": str(self.out_dir),
            "workflow": spec.name,
            "workflow_dir": str(spec.directory),
            "profile": profile or "",
        }
        if self.label and "subject" not in spec.variables:
            builtins["subject"] = self.label  # a batch run: the subject's id
        resolved = resolve_variables(raw, builtins=builtins)
        for name, message in resolved.errors.items():
            self.issues.append(Issue(origins[name], message))
        self.check()
        return {**builtins, **resolved.values}, profile, applied

    # -- pass A: matrix, outputs, args, params ----------------------------------------------
    def expand(self, step: StepSpec, scope: Mapping[str, Any]) -> list[_Draft]:
        def base_lookup(name: str) -> Any:
            if name in scope:
                return scope[name]
            if _REF_NAME.match(name):
                raise Unresolved(f"${{{name}}}: a step reference is allowed only under inputs")
            raise Unresolved(f"${{{name}}}: undefined variable")

        keys: list[str] = []
        lists: list[list[Any]] = []
        for key, raw in step.matrix.items():
            if key in scope:
                self.add(
                    (*step.path, "matrix", key),
                    f"'{key}' is also a workflow variable; give the matrix key another name",
                )
                continue
            try:
                values = interpolate(raw, base_lookup)
            except Unresolved as exc:
                self.add((*step.path, "matrix", key), str(exc))
                continue
            if isinstance(values, int) and not isinstance(values, bool):
                if values < 1:
                    self.add((*step.path, "matrix", key), f"a count N takes the values 0..N-1; got {values}")
                    continue
                values = list(range(values))  # a count: 0, 1, ..., N-1 (replicates)
            if not isinstance(values, list) or not values:
                self.add((*step.path, "matrix", key), f"expected a non-empty list or a count, got {values!r}")
                continue
            if any(isinstance(v, list | dict) or v is None for v in values):
                self.add(
                    (*step.path, "matrix", key),
                    "matrix values must be scalars (text, numbers, booleans)",
                )
                continue
            keys.append(key)
            lists.append(values)
        if len(keys) != len(step.matrix):
            return []
        n_combos = 1
        for values in lists:
            n_combos *= len(values)
        if n_combos > MAX_EXPANSIONS:
            self.add(
                (*step.path, "matrix"),
                f"expands to {n_combos} steps; at most {MAX_EXPANSIONS} per step "
                "(split the study into several workflows or batches)",
            )
            return []
        drafts = []
        for values in itertools.product(*lists) if keys else [()]:
            combo = dict(zip(keys, values, strict=True))
            step_id = step.id
            if combo:
                step_id += "[" + ",".join(f"{k}={format_scalar(v)}" for k, v in combo.items()) + "]"

            def lookup(name: str, combo: dict[str, Any] = combo) -> Any:
                if name in combo:
                    return combo[name]
                return base_lookup(name)

            drafts.append(_Draft(spec=step, id=step_id, combo=combo, lookup=lookup, note=step_id if combo else ""))
        for d in drafts:
            self.outputs_args_params(d)
        return drafts

    def interp(self, d: _Draft, value: Any, path: tuple[str | int, ...], lookup: Callable[[str], Any]) -> Any:
        """Fill in placeholders key by key, so that a problem is reported at its own key."""
        if isinstance(value, dict):
            out = {k: self.interp(d, v, (*path, k), lookup) for k, v in value.items()}
            return out if d.ok else None
        if isinstance(value, list):
            items = [self.interp(d, v, (*path, i), lookup) for i, v in enumerate(value)]
            return items if d.ok else None
        try:
            return interpolate(value, lookup)
        except Unresolved as exc:
            self.refuse(d, path, str(exc))
            return None

    def outputs_args_params(self, d: _Draft) -> None:
        step = d.spec
        for key, raw in step.outputs.items():
            path = (*step.path, "outputs", key)
            value = self.interp(d, raw, path, d.lookup)
            if value is None:
                continue
            texts = self.file_texts(d, value, path)
            resolved = [p for p in (self.output_path(d, t, path) for t in texts) if p is not None]
            if len(resolved) == len(texts):
                d.outputs[key] = resolved if isinstance(value, list) else resolved[0]
        if isinstance(step.args, dict):
            d.args = self.interp(d, step.args, (*step.path, "args"), d.lookup) or {}
        else:
            d.args = list(step.args)  # raw tokens: interpolated in pass B (they may name inputs)
        if step.params:
            d.params = self.interp(d, step.params, (*step.path, "params"), d.lookup) or {}
        if step.timeout is not None:
            value = self.interp(d, step.timeout, (*step.path, "timeout"), d.lookup)
            if value is not None:
                try:
                    d.timeout_s = parse_duration(value)
                except ValueError as exc:
                    self.refuse(d, (*step.path, "timeout"), str(exc))

    def file_texts(self, d: _Draft, value: Any, path: tuple[str | int, ...]) -> list[str]:
        items = value if isinstance(value, list) else [value]
        flat: list[Any] = []
        for v in items:
            flat.extend(v if isinstance(v, list) else [v])
        if not flat or not all(isinstance(v, str) and v for v in flat):
            self.refuse(d, path, f"expected a path or a list of paths, got {value!r}")
            return []
        return flat

    def output_path(self, d: _Draft, text: str, path: tuple[str | int, ...]) -> Path | None:
        p = Path(os.path.normpath(self.out_dir / os.path.expanduser(text)))
        if p != self.out_dir and self.out_dir in p.parents and STATE_DIR not in p.relative_to(self.out_dir).parts:
            if not _resolves_inside(p, self.out_dir):
                self.refuse(
                    d,
                    path,
                    f"{text!r}: a symbolic link in the way leads outside the output folder "
                    f"{self.out_dir} ({os.path.realpath(p)})",
                )
                return None
            return p
        self.refuse(
            d,
            path,
            f"{text!r}: outputs must lie inside the output folder {self.out_dir} (and outside {STATE_DIR}/)",
        )
        return None

    # -- pass B: inputs (with step references), raw argument lists ---------------------------
    def resolve_inputs(self, d: _Draft, by_base: Mapping[str, list[_Draft]], produced: Mapping[str, str]) -> None:
        step = d.spec

        def ref_value(base: str, name: str) -> list[str] | str:
            producers = by_base.get(base)
            if producers is None:
                raise Unresolved(f"${{{base}.{name}}}: no step has the id '{base}'")
            if name not in producers[0].spec.outputs:
                known = ", ".join(producers[0].spec.outputs) or "none"
                raise Unresolved(
                    f"${{{base}.{name}}}: step '{base}' declares no output '{name}' (its outputs: {known})"
                )
            if any(name not in p.outputs for p in producers):
                raise Unresolved(f"${{{base}.{name}}}: step '{base}' has errors in that output")
            if len(producers) == 1 and not producers[0].combo:
                v = producers[0].outputs[name]
                return [str(x) for x in v] if isinstance(v, list) else str(v)
            out: list[str] = []
            for p in producers:
                v = p.outputs[name]
                out.extend(str(x) for x in (v if isinstance(v, list) else [v]))
            return out

        def lookup(name: str) -> Any:
            m = _REF_NAME.match(name)
            if m and m.group(1) not in RESERVED_NAMESPACES:
                return ref_value(m.group(1), m.group(2))
            return d.lookup(name)

        for key, raw in step.inputs.items():
            path = (*step.path, "inputs", key)
            value = self.interp(d, raw, path, lookup)
            if value is None:
                continue
            texts = self.file_texts(d, value, path)
            resolved: list[Path] = []
            for t in texts:
                p = self.input_path(d, t, path, produced)
                if p is not None:
                    resolved.append(p)
            if len(resolved) != len(texts):
                continue
            d.inputs[key] = resolved if isinstance(value, list) else resolved[0]
            whole = _WHOLE_REF.match(raw) if isinstance(raw, str) else None
            if whole and whole.group(1) in by_base and any(p.combo for p in by_base[whole.group(1)]):
                combos: list[dict[str, Any]] = []
                for producer in by_base[whole.group(1)]:
                    v = producer.outputs[whole.group(2)]
                    combos.extend(dict(producer.combo) for _ in (v if isinstance(v, list) else [v]))
                d.input_matrix[key] = combos

    def input_path(self, d: _Draft, text: str, path: tuple[str | int, ...], produced: Mapping[str, str]) -> Path | None:
        expanded = os.path.expanduser(text)
        if os.path.isabs(expanded):
            p = Path(os.path.normpath(expanded))
        else:
            in_out = os.path.normpath(self.out_dir / expanded)
            if producer_of(in_out, produced) is not None:
                p = Path(in_out)
            else:
                p = Path(os.path.normpath(self.spec.directory / expanded))
        if producer_of(str(p), produced) is None and not p.exists():
            self.refuse(d, path, f"{text!r} is not produced by any step and does not exist ({p})")
            return None
        return p

    def command_line(self, d: _Draft) -> None:
        step = d.spec
        if step.kind != "command":
            return
        names = self.catalog.names()
        if step.target not in names:
            import difflib

            close = difflib.get_close_matches(step.target, list(names), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            self.refuse(
                d,
                (*step.path, "command"),
                f"'{step.target}' is not a gcomreg subcommand{hint} (subcommands: {', '.join(sorted(names))})",
            )
            return
        files_in = {k: _path_text(v) for k, v in d.inputs.items()}
        files_out = {k: _path_text(v) for k, v in d.outputs.items()}
        if isinstance(d.args, dict):
            cl = self.catalog.build_argv(step.target, inputs=files_in, outputs=files_out, args=d.args)
            for pr in cl.problems:
                where = (*step.path, pr.section, pr.key) if pr.section else step.path
                self.refuse(d, where, pr.message)
            d.argv = cl.argv
            return
        namespaces = {"inputs": files_in, "outputs": files_out}

        def lookup(name: str) -> Any:
            ns, _, key = name.partition(".")
            if ns in namespaces and key:
                if key not in namespaces[ns]:
                    raise Unresolved(f"${{{name}}}: the step declares no {ns[:-1]} '{key}'")
                return namespaces[ns][key]
            return d.lookup(name)

        argv = step.target.split()
        for i, tok in enumerate(d.args):
            value = self.interp(d, tok, (*step.path, "args", i), lookup)
            if isinstance(value, list):
                argv.extend(format_scalar(v) for v in value)
            elif value is not None:
                argv.append(format_scalar(value))
        d.argv = argv
        written = getattr(self.catalog, "written_paths", None)
        if written is None or not d.ok:
            return
        paths, problem = written(step.target, argv[len(step.target.split()) :])
        if problem:
            self.refuse(
                d,
                (*step.path, "args"),
                f"cannot be parsed as 'gcomreg {step.target}' arguments: {problem}",
            )
            return
        declared = [str(p) for p in _flatten_files(d.outputs)]
        for option, text in paths:
            if not any(text == p or text.startswith(p + os.sep) for p in declared):
                self.refuse(
                    d,
                    (*step.path, "args"),
                    f"{option} writes {text!r}, which is not a declared output; declare the file "
                    "under outputs and write '${outputs.NAME}' (a workflow writes only inside "
                    "its output folder)",
                )

    def check_python_targets(self, drafts: Sequence[_Draft]) -> None:
        problems: dict[str, str | None] = {}
        reported: set[int] = set()
        for d in drafts:
            if d.spec.kind != "python":
                continue
            target = d.spec.target
            if target not in problems:
                problems[target] = _python_target_problem(target)
            problem = problems[target]
            if problem is not None:
                d.ok = False
                if d.spec.index not in reported:
                    reported.add(d.spec.index)
                    self.add((*d.spec.path, "python"), problem)

    # -- graph ------------------------------------------------------------------------------
    def graph(
        self,
        drafts: Sequence[_Draft],
        by_base: Mapping[str, list[_Draft]],
        produced: Mapping[str, str],
    ) -> dict[str, set[str]]:
        deps: dict[str, set[str]] = {d.id: set() for d in drafts}
        for d in drafts:
            for key, value in d.inputs.items():
                for p in value if isinstance(value, list) else [value]:
                    src = producer_of(str(p), produced)
                    if src == d.id:
                        self.add(
                            (*d.spec.path, "inputs", key),
                            f"'{p}' is an output of this same step",
                            note=d.note,
                        )
                    elif src is not None:
                        deps[d.id].add(src)
            for i, base in enumerate(d.spec.after):
                if base not in by_base:
                    self.add(
                        (*d.spec.path, "after", i) if len(d.spec.after) > 1 else (*d.spec.path, "after"),
                        f"no step has the id '{base}'",
                    )
                elif base == d.spec.id:
                    self.add((*d.spec.path, "after"), "a step cannot wait for itself")
                else:
                    deps[d.id].update(x.id for x in by_base[base])
        return deps


@contextlib.contextmanager
def _on_sys_path(folder: Path) -> Iterator[None]:
    """Import python steps' modules with the workflow's folder first on ``sys.path``."""
    entry = str(folder)
    added = entry not in sys.path
    if added:
        sys.path.insert(0, entry)
    try:
        yield
    finally:
        if added and entry in sys.path:
            sys.path.remove(entry)


def _path_text(v: FileValue) -> str | list[str]:
    return [str(x) for x in v] if isinstance(v, list) else str(v)


def _resolves_inside(path: Path, folder: Path) -> bool:
    """Does ``path`` (or its nearest existing ancestor), links resolved, lie in ``folder``?"""
    probe = path
    while not os.path.lexists(probe) and probe != folder and probe != probe.parent:
        probe = probe.parent
    real, top = os.path.realpath(probe), os.path.realpath(folder)
    return real == top or real.startswith(top.rstrip(os.sep) + os.sep)


def _python_target_problem(target: str) -> str | None:
    """Why ``module:function`` cannot be called, found without importing (None if fine).

    The module's file is located on ``sys.path`` and its source parsed (:func:`locate_module`,
    :func:`gcomreg.workflow.hashing.defines_name`): planning, and ``--dry-run`` above all,
    runs none of the workflow's code. The worker imports the module when the step runs.
    """
    module, _, func = target.partition(":")
    try:
        origin = locate_module(module)
    except ModuleNotFoundError as exc:
        return f"cannot find module '{module}' ({exc}; the workflow's folder is searched first)"
    if origin is None:
        return None  # a module without a Python source (built in, compiled): checked when run
    found = defines_name(origin, func)
    if found is False:
        return f"module '{module}' has no function '{func}' ({origin})"
    return None


def _relative_text(value: Any, bases: Sequence[tuple[str, str]]) -> Any:
    if isinstance(value, Path):
        value = str(value)
    if isinstance(value, str):
        for base, name in bases:
            if value == base:
                return name
            if value.startswith(base + os.sep):
                return name + "/" + Path(value[len(base) + 1 :]).as_posix()
        return value
    if isinstance(value, list):
        return [_relative_text(v, bases) for v in value]
    if isinstance(value, dict):
        return {k: _relative_text(v, bases) for k, v in value.items()}
    return value


def _seeds(value: Any, prefix: str = "") -> dict[str, Any]:
    found: dict[str, Any] = {}
    if isinstance(value, dict):
        for k, v in value.items():
            name = f"{prefix}.{k}" if prefix else str(k)
            if "seed" in str(k).lower() and not isinstance(v, dict):
                found[name] = v
            else:
                found.update(_seeds(v, name))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            found.update(_seeds(v, f"{prefix}[{i}]"))
    return found


def _argv_seeds(argv: Sequence[str]) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for i, tok in enumerate(argv):
        if tok.startswith("--") and "seed" in tok.lower():
            name, eq, val = tok[2:].partition("=")
            if eq:
                found[name] = val
            elif i + 1 < len(argv):
                found[name] = argv[i + 1]
    return found


def plan_run(
    spec: WorkflowSpec,
    *,
    out_dir: str | os.PathLike[str],
    catalog: CommandCatalog,
    overrides: Sequence[Override] = (),
    label: str = "",
) -> Plan:
    """Validate and expand ``spec`` into a :class:`Plan` writing into ``out_dir``.

    ``overrides`` come from ``--set`` (or a batch row); ``label`` names the run in a batch.
    Raises :class:`~gcomreg.workflow.errors.WorkflowValidationError` listing every problem.
    """
    pl = _Planner(spec, out_dir=Path(out_dir), catalog=catalog, label=label)
    scope, profile, applied = pl.variables(overrides)
    drafts: list[_Draft] = []
    for step in spec.steps:
        drafts.extend(pl.expand(step, scope))
    pl.check()
    by_base: dict[str, list[_Draft]] = {}
    for d in drafts:
        by_base.setdefault(d.spec.id, []).append(d)
    produced: dict[str, str] = {}
    for d in drafts:
        for key, value in d.outputs.items():
            for p in value if isinstance(value, list) else [value]:
                text = str(p)
                other = produced.get(text)
                if other is not None:
                    pl.add(
                        (*d.spec.path, "outputs", key),
                        f"'{p}' is also an output of step '{other}'",
                        note=d.note,
                    )
                    continue
                produced[text] = d.id
    for text, sid in produced.items():
        folder = _containing_output(text, produced)
        if folder is not None and produced[folder] != sid:
            d = next(x for x in drafts if x.id == sid)
            pl.add(
                (*d.spec.path, "outputs"),
                f"'{text}' lies inside '{folder}', an output of step '{produced[folder]}'",
                note=d.note,
            )
    for d in drafts:
        pl.resolve_inputs(d, by_base, produced)
    pl.check()
    for d in drafts:
        pl.command_line(d)
    with _on_sys_path(spec.directory):
        pl.check_python_targets(drafts)
    deps = pl.graph(drafts, by_base, produced)
    pl.check()
    order = [d.id for d in drafts]
    cycle = find_cycle(deps, order)
    if cycle is not None:
        first = next(d for d in drafts if d.id == cycle[0])
        pl.add(
            first.spec.path,
            "steps depend on each other in a cycle: " + " → ".join(cycle) + " (each waits for the next)",
        )
        pl.check()
    bases = sorted(
        [(str(pl.out_dir), "${out}"), (str(spec.directory), "${workflow_dir}")],
        key=lambda b: -len(b[0]),
    )
    by_id = {d.id: d for d in drafts}
    steps: list[PlannedStep] = []
    for sid in topological_order(deps, order):
        d = by_id[sid]
        module = d.spec.target.partition(":")[0] if d.spec.kind == "python" else ""
        with _on_sys_path(spec.directory):
            module_digest = module_source_digest(module) if module else None
        digest = json_digest(
            {
                "kind": d.spec.kind,
                "target": d.spec.target,
                "argv": _relative_text(d.argv, bases),
                "params": d.params,
                "inputs": _relative_text({k: _path_text(v) for k, v in d.inputs.items()}, bases),
                "outputs": _relative_text({k: _path_text(v) for k, v in d.outputs.items()}, bases),
                "module_source": module_digest,
            }
        )
        seeds = (
            _seeds(d.params)
            if d.spec.kind == "python"
            else (_seeds(d.args) if isinstance(d.args, dict) else _argv_seeds(d.argv))
        )
        steps.append(
            PlannedStep(
                id=d.id,
                base_id=d.spec.id,
                spec_index=d.spec.index,
                matrix=dict(d.combo),
                kind=d.spec.kind,
                target=d.spec.target,
                argv=list(d.argv),
                params=dict(d.params),
                inputs=dict(d.inputs),
                outputs=dict(d.outputs),
                input_matrix=dict(d.input_matrix),
                deps=frozenset(deps[d.id]),
                spec_digest=digest,
                seeds=seeds,
                timeout_s=d.timeout_s,
            )
        )
    return Plan(
        spec=spec,
        out_dir=pl.out_dir,
        label=label,
        profile=profile,
        variables={k: v for k, v in scope.items() if k in spec.variables},
        overrides=applied,
        steps=tuple(steps),
        graph=Graph.from_deps(deps),
        entry_point=catalog.entry_point,
    )


def _containing_output(path: str, produced: Mapping[str, str]) -> str | None:
    """The declared output that is a folder above ``path``, if any."""
    p = os.path.dirname(path)
    while True:
        if p in produced:
            return p
        parent = os.path.dirname(p)
        if parent == p:
            return None
        p = parent
