"""The workflow runner's view of the click group: names and command lines of subcommands.

:class:`ClickCatalog` implements :class:`gcomreg.workflow.plan.CommandCatalog`: it checks a
step's parameters against the subcommand's click parameters (unknown names, missing
required ones, values the parameter's type refuses, file parameters not declared as inputs
or outputs) and builds the command line that ``gcomreg.cli.main.main`` runs in a worker,
exactly as a shell user would type it.
"""

from __future__ import annotations

import difflib
from collections.abc import Collection, Mapping
from typing import Any

import click

from gcomreg.workflow.plan import ArgvProblem, CommandLine
from gcomreg.workflow.variables import Unresolved, format_scalar

__all__ = ["ClickCatalog", "is_output_param"]

#: A step's file parameters: name → absolute path, or paths (``CommandCatalog.build_argv``).
StepFiles = Mapping[str, str | list[str]]

#: Subcommands a workflow step may not run (a workflow does not start workflows).
EXCLUDED = frozenset({"run"})


def _text(value: Any) -> str:
    try:
        return format_scalar(value)
    except Unresolved as exc:
        raise ValueError(f"value {exc}") from None


def _scalars(value: Any) -> list[Any]:
    if isinstance(value, list):
        return [x for v in value for x in _scalars(v)]
    return [] if value is None else [value]


def _long_name(opt: click.Option, opts: list[str]) -> str:
    longs = [o for o in opts if o.startswith("--")]
    return max(longs, key=len) if longs else opts[0]


def _label(param: click.Parameter) -> str:
    if isinstance(param, click.Option):
        return _long_name(param, list(param.opts))
    return (param.name or "").upper()


def _public_name(param: click.Parameter) -> str:
    """How ``gcomreg CMD --help`` names a parameter: its long option without ``--``, or the
    argument's name."""
    for opt in getattr(param, "opts", []):
        if opt.startswith("--"):
            return opt[2:]
    return (param.name or "").replace("_", "-")


def _is_file_param(param: click.Parameter) -> bool:
    return isinstance(param.type, click.Path | click.File)


#: Click names of file parameters that a command writes although their name does not say so.
_WRITTEN = frozenset({"json_path", "csv_path", "md_path"})


def is_output_param(param: click.Parameter) -> bool:
    """Does the command write the file this parameter names?

    A file parameter whose path must exist (``click.Path(exists=True)``) is read. Otherwise it
    is written when click names it ``output`` (``-o``), ``*_out`` (``--itk-out``,
    ``--schedule-out``), ``*_csv`` (``--segments-csv``), one of the table outputs
    (``--json/--csv/--md``), a file opened for writing, or its help begins "Also write" or
    "Output". tests/workflow/test_hostile_workflows.py checks every file parameter of every command.
    """
    param = getattr(param, "new", param)  # an old spelling (options.OldSpelling) is its new option's
    if not _is_file_param(param):
        return False
    if isinstance(param.type, click.File):
        return any(c in param.type.mode for c in "wax+")
    if getattr(param.type, "exists", False):
        return False
    name = param.name or ""
    if name == "output" or name.endswith(("_out", "_csv")) or name in _WRITTEN:
        return True
    text = (getattr(param, "help", None) or "").lower()
    return text.startswith(("also write", "output"))


class ClickCatalog:
    """Subcommands of a click group, for workflow steps (``entry_point`` runs one command line)."""

    def __init__(self, group: click.Group, *, entry_point: str = "gcomreg.cli.main:main") -> None:
        self._group = group
        self._entry_point = entry_point

    @property
    def entry_point(self) -> str:
        return self._entry_point

    def _command(self, name: str) -> click.Command:
        """The command for ``name``; a subcommand of a group is named by its path,
        e.g. ``"simulate phantom"`` or ``"compare images"``."""
        cmd: click.Command | None = self._group
        for part in name.split():
            if not isinstance(cmd, click.Group):
                raise KeyError(name)
            cmd = cmd.get_command(click.Context(cmd), part)
            if cmd is None:
                raise KeyError(name)
        if cmd is None or isinstance(cmd, click.Group):
            raise KeyError(name)
        return cmd

    def names(self) -> Collection[str]:
        """Every runnable command: plain subcommands and ``group sub`` paths (not groups)."""
        out: list[str] = []
        ctx = click.Context(self._group)
        for n in self._group.list_commands(ctx):
            if n in EXCLUDED:
                continue
            cmd = self._group.get_command(ctx, n)
            if isinstance(cmd, click.Group):
                out += [f"{n} {sub}" for sub in cmd.list_commands(click.Context(cmd))]
            elif cmd is not None:
                out.append(n)
        return out

    def build_argv(
        self, command: str, *, inputs: StepFiles, outputs: StepFiles, args: Mapping[str, Any]
    ) -> CommandLine:
        """:meth:`gcomreg.workflow.plan.CommandCatalog.build_argv`: the command line of ``command``."""
        cmd = self._command(command)
        # A parameter is named by its long option (``mu`` for --mu, ``states-from``) or by
        # click's name for it (``mu_path``); arguments by their name; '-' and '_' alike.
        params: dict[str, click.Parameter] = {}
        for p in cmd.params:
            if not p.name:
                continue
            params[p.name] = p
            for opt in getattr(p, "opts", []):
                if opt.startswith("--"):
                    params.setdefault(opt[2:].replace("-", "_"), p)
        problems: list[ArgvProblem] = []
        given: dict[str, tuple[str, str, Any, click.Parameter]] = {}
        for section, mapping in (("inputs", inputs), ("outputs", outputs), ("args", args)):
            for key, value in mapping.items():
                name = key.replace("-", "_")
                param = params.get(name)
                if param is None:
                    known = [_public_name(p) for p in cmd.params if p.name and not getattr(p, "hidden", False)]
                    close = difflib.get_close_matches(key.replace("_", "-"), known, n=1)
                    hint = f"; did you mean '{close[0]}'?" if close else ""
                    problems.append(
                        ArgvProblem(
                            section,
                            key,
                            f"'gcomreg {command}' has no parameter '{key}'{hint} (parameters: {', '.join(known)})",
                        )
                    )
                    continue
                # one key per parameter, whichever spelling was used (an old one: options.OldSpelling)
                name = getattr(param, "new", param).name
                if name in given:
                    problems.append(ArgvProblem(section, key, f"'{key}' is given twice (also under {given[name][0]})"))
                    continue
                if section == "inputs" and is_output_param(param):
                    problems.append(
                        ArgvProblem(
                            section,
                            key,
                            f"'{key}' is a file 'gcomreg {command}' writes; declare it under "
                            "outputs (a workflow writes only inside its output folder)",
                        )
                    )
                    continue
                if section == "args" and _is_file_param(param):
                    problems.append(
                        ArgvProblem(
                            section,
                            key,
                            f"'{key}' is a file parameter of "
                            f"'gcomreg {command}'; declare it under inputs "
                            "or outputs so the runner knows the dependency",
                        )
                    )
                    continue
                given[name] = (section, key, value, param)
        for p in cmd.params:
            if p.required and p.name not in given:
                where = "inputs or outputs" if _is_file_param(p) else "args"
                problems.append(
                    ArgvProblem(
                        "",
                        "",
                        f"'gcomreg {command}' needs {_label(p)} (declare '{_public_name(p)}' under {where})",
                    )
                )
        options: list[str] = []
        positional: list[str] = []
        for p0 in cmd.params:
            if p0.name not in given:
                continue
            section, key, value, p = given[p0.name]
            try:
                tokens = self._tokens(p, value)
            except ValueError as exc:
                problems.append(ArgvProblem(section, key, str(exc)))
                continue
            if not _is_file_param(p) and not (isinstance(p, click.Option) and (p.is_flag or p.count)):
                for item in _scalars(value):
                    try:
                        p.type.convert(_text(item), p, None)
                    except click.BadParameter as exc:
                        problems.append(ArgvProblem(section, key, exc.format_message()))
            (positional if isinstance(p, click.Argument) else options).extend(tokens)
        argv = [*command.split(), *options]
        if positional:
            argv += ["--", *positional]
        return CommandLine(argv=argv, problems=problems)

    def written_paths(self, command: str, tokens: list[str]) -> tuple[list[tuple[str, str]], str]:
        """The files a raw command line would write: ``[(option, path)]``, and a problem.

        ``tokens`` are the arguments after the subcommand's name. They are parsed as click
        would, without running anything; the problem is non-empty when they cannot be parsed.
        """
        cmd = self._command(command)
        try:
            ctx = cmd.make_context(command, list(tokens), resilient_parsing=True)
        except click.ClickException as exc:
            return [], exc.format_message()
        except Exception as exc:  # a parser surprise is the user's command line to fix
            return [], f"{type(exc).__name__}: {exc}"
        out: list[tuple[str, str]] = []
        for p in cmd.params:
            if not is_output_param(p):
                continue
            value = ctx.params.get(p.name or "")
            for v in value if isinstance(value, list | tuple) else [value]:
                if v is not None and str(v) != "-":
                    out.append((_label(p), str(v)))
        return out, ""

    @staticmethod
    def _tokens(p: click.Parameter, value: Any) -> list[str]:
        """Command-line tokens for one parameter value (the option name included)."""
        items = value if isinstance(value, list) else [value]
        if isinstance(p, click.Argument):
            if p.nargs == 1 and len(items) != 1:
                raise ValueError(f"takes one value, got {len(items)}")
            if p.nargs > 1 and len(items) != p.nargs:
                raise ValueError(f"takes {p.nargs} values, got {len(items)}")
            return [_text(v) for v in items]
        assert isinstance(p, click.Option)
        name = _long_name(p, list(p.opts))
        if p.is_flag and not p.count:
            if not isinstance(value, bool):
                raise ValueError(f"{name} is a flag: write true or false, got {value!r}")
            if value:
                return [name]
            if p.secondary_opts:
                return [_long_name(p, list(p.secondary_opts))]
            if p.default:
                raise ValueError(f"{name} is on by default and has no option to turn it off")
            return []
        if p.count:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} counts: write a whole number, got {value!r}")
            return [name] * value
        if value is None:
            return []
        if p.multiple:
            out: list[str] = []
            for item in items:
                out += [name, *ClickCatalog._values(p, item, name)]
            return out
        return [name, *ClickCatalog._values(p, value, name)]

    @staticmethod
    def _values(p: click.Option, value: Any, name: str) -> list[str]:
        if p.nargs > 1:
            if not isinstance(value, list) or len(value) != p.nargs:
                raise ValueError(f"{name} takes {p.nargs} values, got {value!r}")
            return [_text(v) for v in value]
        if isinstance(value, list):
            raise ValueError(f"{name} takes one value, got a list")
        return [_text(value)]
