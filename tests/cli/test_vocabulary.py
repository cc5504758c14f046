"""One CLI vocabulary: every option name of every command means one thing (issue 26).

gcomreg/cli/options.py holds the registry (:data:`~gcomreg.cli.options.VOCABULARY`: name → kind,
metavar, parameter, meaning). These tests walk every command and subcommand of the click CLI and
fail when an option is not in the registry, or carries another type, metavar, parameter or choice
than the registry's; when a short option stands for two long ones; when a unit in a name is not in
its help; when a hidden option is neither an old spelling nor internal. The old spellings of the
renamed options still work for one release, warn on stderr naming the new spelling and stay out
of ``--help``. The help texts are short: defaults rounded, at most three lines per option.
"""

from __future__ import annotations

import re
from pathlib import Path

import click
import pytest

from gcomreg.cli.catalog import ClickCatalog
from gcomreg.cli.main import COMMANDS, cli
from gcomreg.cli.options import INTERNAL_OPTIONS, SHORT_OPTIONS, VOCABULARY, OldSpelling

#: The width ``--help`` is checked at: the CLI's ``max_content_width``.
HELP_WIDTH = 100
#: At most this many lines of help text per option at :data:`HELP_WIDTH`.
MAX_HELP_LINES = 3


def _commands() -> list[tuple[str, click.Command]]:
    out: list[tuple[str, click.Command]] = []
    ctx = click.Context(cli)
    for name in sorted(COMMANDS):
        cmd = cli.get_command(ctx, name)
        assert cmd is not None
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(ctx):
                sub_cmd = cmd.get_command(ctx, sub)
                assert sub_cmd is not None
                out.append((f"{name} {sub}", sub_cmd))
        else:
            out.append((name, cmd))
    return out


COMMAND_LIST = _commands()


def _options(cmd: click.Command, *, old: bool = False) -> list[click.Option]:
    return [p for p in cmd.params if isinstance(p, click.Option) and isinstance(p, OldSpelling) == old]


def kind_of(p: click.Option) -> str:
    """The registry's ``kind`` of a click option."""
    if p.is_flag:
        return "flag"
    if p.count:
        return "count"
    t = p.type
    for cls, k in (
        (click.IntRange, "int"),
        (click.FloatRange, "float"),
        (click.Choice, "choice"),
        (click.Path, "path"),
    ):
        if isinstance(t, cls):
            kind = k
            break
    else:
        kind = {"integer": "int", "float": "float", "text": "text"}.get(t.name, t.name.lower())
    return f"{kind}×{p.nargs}" if p.nargs > 1 else kind


def _metavar(p: click.Option, cmd: click.Command) -> str | None:
    if p.is_flag or isinstance(p.type, click.Choice):
        return None
    return p.make_metavar(click.Context(cmd))


def _long_names(p: click.Option) -> list[str]:
    return [o for o in (*p.opts, *p.secondary_opts) if o.startswith("--")]


def test_the_cli_has_commands_and_options():
    assert len(COMMAND_LIST) >= 15
    assert sum(len(_options(c)) for _, c in COMMAND_LIST) > 150


def test_every_option_name_is_in_the_vocabulary():
    missing = {
        name: where
        for where, cmd in COMMAND_LIST
        for p in _options(cmd)
        for name in _long_names(p)
        if name not in VOCABULARY
    }
    assert not missing, f"options not in gcomreg/cli/options.py VOCABULARY: {missing}"


@pytest.mark.parametrize(("where", "cmd"), COMMAND_LIST, ids=[w for w, _ in COMMAND_LIST])
def test_each_option_has_the_vocabularys_type_metavar_and_parameter(where, cmd):
    wrong = []
    for p in _options(cmd):
        for name in _long_names(p):
            term = VOCABULARY.get(name)
            if term is None:
                continue  # test_every_option_name_is_in_the_vocabulary says so
            got = (kind_of(p), _metavar(p, cmd), p.name)
            if got != (term.kind, term.metavar, term.dest):
                wrong.append(f"{name}: {got} but the vocabulary has {(term.kind, term.metavar, term.dest)}")
            if isinstance(p.type, click.Choice) and not set(p.type.choices) <= set(term.choices):
                wrong.append(f"{name}: choices {p.type.choices} not among {term.choices}")
    assert not wrong, f"gcomreg {where}: " + "; ".join(wrong)


def test_one_name_carries_one_type_metavar_and_parameter_across_commands():
    # Independent of the table: the same name in two commands is the same kind of thing.
    seen: dict[str, dict[tuple[str, str | None, str | None], list[str]]] = {}
    for where, cmd in COMMAND_LIST:
        for p in _options(cmd):
            for name in _long_names(p):
                seen.setdefault(name, {}).setdefault((kind_of(p), _metavar(p, cmd), p.name), []).append(where)
    clashes = {name: uses for name, uses in seen.items() if len(uses) > 1}
    assert not clashes, f"one name, several meanings: {clashes}"


def test_a_short_option_stands_for_one_long_option_everywhere():
    for where, cmd in COMMAND_LIST:
        for p in _options(cmd):
            for short in (o for o in p.opts if not o.startswith("--")):
                assert short in SHORT_OPTIONS, f"gcomreg {where}: {short} is not in SHORT_OPTIONS"
                assert SHORT_OPTIONS[short] in p.opts, f"gcomreg {where}: {short} is not {SHORT_OPTIONS[short]}"


#: A unit at the end of an option name, and how its help may write it.
UNITS = {"-mm": ("mm",), "-deg": ("deg", "°"), "-s": ("(s)", " s ", "seconds"), "-vox": ("voxel",)}


def test_a_unit_in_a_name_is_in_its_help_and_in_the_vocabulary():
    checked = 0
    for where, cmd in COMMAND_LIST:
        for p in _options(cmd):
            for name in _long_names(p):
                for suffix, spellings in UNITS.items():
                    if name.endswith(suffix):
                        checked += 1
                        assert any(s in (p.help or "") for s in spellings), f"gcomreg {where} {name}: unit not in help"
                        meaning = VOCABULARY[name].meaning
                        assert any(s.strip("() ") in meaning for s in spellings), f"{name}: unit not in its meaning"
    assert checked > 15


def test_a_number_with_a_unit_names_it():
    # The renamed options: numbers in mm, voxels or time steps say so in their names.
    names = set(VOCABULARY)
    for name in ("--postfilter-fwhm-mm", "--fwhm-mm", "--sigmas-vox", "--refine-sigma-vox", "--gaussian-sigma-vox"):
        assert name in names
    for old in ("--postfilter", "--fwhm", "--sigmas", "--refine-sigma", "--gaussian-sigma", "--min-segment"):
        assert old not in names


def test_every_hidden_option_is_an_old_spelling_or_internal():
    for where, cmd in COMMAND_LIST:
        for p in cmd.params:
            if isinstance(p, click.Option) and p.hidden and not isinstance(p, OldSpelling):
                assert set(p.opts) <= INTERNAL_OPTIONS, f"gcomreg {where}: hidden {p.opts}"
            if isinstance(p, OldSpelling):
                assert p.hidden, (where, p.old)
                assert p.old not in VOCABULARY or p.old in _retired_names_reused(), (where, p.old)


def _retired_names_reused() -> set[str]:
    """Old spellings that are a current name in other commands (one release only): ``--motion`` (a
    schedule in recon-mc, now ``--schedule``), ``--schedule`` (a kind in simulate acquisition,
    now ``--schedule-kind``) and ``--reference`` (a frame in estimate, now ``--reference-frame``)."""
    return {"--motion", "--schedule", "--reference"}


# --------------------------------------------------------------------------- old spellings
OLD = [(where, cmd, p) for where, cmd in COMMAND_LIST for p in _options(cmd, old=True)]


def _sample(p: click.Option) -> list[str]:
    """Command-line tokens of one valid value for ``p`` (an option), not its default."""
    if p.is_flag:
        return []
    t = p.type
    if isinstance(t, click.Choice):
        value = next(c for c in t.choices if c != p.default)
    elif isinstance(t, click.IntRange):
        value = str(max((t.min or 0) + 1, 2) if t.max is None else t.max)
    elif isinstance(t, click.FloatRange):
        value = str(max((t.min or 0.0) + 1.5, 2.5))
    elif isinstance(t, click.Path):
        value = "some_file.json"
    else:
        value = {"COUNTS": "1M", "SEED": "7", "SIGMAS": "0,1", "INDEX|late-mean|max-uptake": "late-mean"}.get(
            t.name, "late-mean" if p.name == "frame_reference" else "x"
        )
    return [value] * max(p.nargs, 1)


def _required(cmd: click.Command, leave_out: click.Parameter) -> list[str]:
    """Tokens for the command's required parameters (but ``leave_out``)."""
    options: list[str] = []
    args: list[str] = []
    for p in cmd.params:
        if p is leave_out or not p.required:
            continue
        if isinstance(p, click.Argument):
            value = p.type.choices[0] if isinstance(p.type, click.Choice) else "x.json"
            args += [value] * (1 if p.nargs in (1, -1) else p.nargs)
        elif isinstance(p, click.Option):
            options += [p.opts[0], *_sample(p)]
    return [*options, *args]


def test_the_renames_kept_their_old_spellings():
    olds = {(where, p.old): p.new_spelling for where, _, p in OLD}
    for key, new in {
        ("recon-mc", "--motion"): "--schedule",
        ("simulate acquisition", "--schedule"): "--schedule-kind",
        ("simulate acquisition", "--scatter"): "--scatter-model",
        ("reconstruct", "--scatter"): "--scatter-correction",
        ("simulate phantom", "--state"): "--cardiac-phase",
        ("simulate phantom", "--supersample"): "--voxel-subsamples",
        ("simulate project", "--oversample"): "--grid-oversample",
        ("estimate", "--itk-out"): None,  # unchanged: motion export's --itk became --itk-out
        ("motion export", "--itk"): "--itk-out",
        ("run", "--out"): "--output",
        ("reconstruct", "--postfilter"): "--postfilter-fwhm-mm",
        ("reconstruct", "--no-rr"): "--no-resolution-model",
    }.items():
        assert olds.get(key) == new, key


@pytest.mark.parametrize(("where", "cmd", "alias"), OLD, ids=[f"{w} {p.old}" for w, _, p in OLD])
def test_an_old_spelling_works_warns_and_is_hidden(where, cmd, alias, capsys):
    new = alias.new
    tokens = [alias.old, *_sample(new)]
    ctx = cmd.make_context(where, [*tokens, *_required(cmd, new)])
    expected = cmd.make_context(where, [alias.new_spelling, *_sample(new), *_required(cmd, new)])
    assert ctx.params[new.name] == expected.params[new.name]
    assert ctx.params[new.name] != new.get_default(click.Context(cmd)) or new.is_flag
    err = capsys.readouterr().err
    assert f"Warning: {alias.old} is deprecated" in err and f"use {alias.new_spelling}" in err, err
    assert err.count("Warning:") == 1
    help_text = cmd.get_help(click.Context(cmd, info_name=where, terminal_width=HELP_WIDTH))
    assert not re.search(rf"(?<![\w-]){re.escape(alias.old)}(?![\w-])", _options_section(help_text)), alias.old
    with pytest.raises(click.UsageError, match="not both"):
        cmd.make_context(where, [*tokens, alias.new_spelling, *_sample(new), *_required(cmd, new)])


def test_the_new_spelling_does_not_warn(capsys):
    cmd = dict(COMMAND_LIST)["reconstruct"]
    cmd.make_context("reconstruct", ["--postfilter-fwhm-mm", "4", "-o", "x.nii.gz", "p.nii.gz"])
    assert capsys.readouterr().err == ""


def test_an_old_spelling_runs_through_the_command_line(tmp_path, capsys):
    from gcomreg.cli.main import main

    code = main(["recon-mc", str(tmp_path / "missing.nii.gz"), "--motion", "s.json", "-o", str(tmp_path / "o.nii")])
    err = capsys.readouterr().err
    assert "Warning: --motion is deprecated" in err and "use --schedule" in err
    assert code == 1 and "Missing option" not in err  # the schedule was taken; the missing input is the error


def test_a_workflow_step_with_an_old_key_still_builds():
    catalog = ClickCatalog(cli)
    line = catalog.build_argv(
        "recon-mc",
        inputs={"projections": "/d/p.nii.gz", "motion": "/d/s.json"},
        outputs={"output": "/d/o.nii.gz"},
        args={"postfilter": 4},
    )
    assert not line.problems, line.problems
    assert "--motion" in line.argv and "--postfilter" in line.argv
    both = catalog.build_argv(
        "recon-mc",
        inputs={"projections": "/d/p.nii.gz", "motion": "/d/s.json", "schedule": "/d/s.json"},
        outputs={"output": "/d/o.nii.gz"},
        args={},
    )
    assert any("given twice" in p.message for p in both.problems)


def test_the_runner_sees_what_an_old_spelling_writes():
    # A raw command line in a workflow: the runner checks every file it writes (inside --output).
    written, problem = ClickCatalog(cli).written_paths("motion export", ["m.json", "--itk", "/out/t.tfm"])
    assert not problem and written == [("--itk-out", "/out/t.tfm")]


# --------------------------------------------------------------------------- help texts
def _options_section(help_text: str) -> str:
    return help_text.split("\nOptions:\n", 1)[-1]


def _option_records(help_text: str) -> list[list[str]]:
    """The lines of each option's entry in the Options section of ``--help``."""
    records: list[list[str]] = []
    for line in _options_section(help_text).splitlines():
        if re.match(r"^  -", line):
            records.append([line])
        elif records and line.startswith("    "):
            records[-1].append(line)
    return records


@pytest.mark.parametrize(("where", "cmd"), COMMAND_LIST, ids=[w for w, _ in COMMAND_LIST])
def test_help_is_short_and_its_defaults_rounded(where, cmd):
    help_text = cmd.get_help(click.Context(cmd, info_name=where, terminal_width=HELP_WIDTH))
    long_numbers = re.findall(r"\d+\.\d{5,}", help_text)
    assert not long_numbers, f"gcomreg {where} --help shows unrounded numbers {long_numbers}"
    records = _option_records(help_text)
    assert len(records) == len([p for p in _options(cmd) if not p.hidden]) + 1  # + --help
    for rec in records:
        # the name line holds help text unless the name is too long for the first column
        name_only = "  " not in rec[0].strip()
        text_lines = len(rec) - (1 if name_only and len(rec) > 1 else 0)
        assert text_lines <= MAX_HELP_LINES, f"gcomreg {where}: {text_lines} lines:\n" + "\n".join(rec)


def test_the_gaussian_sigma_default_shows_rounded_but_is_exact():
    from gcomreg.cli.defaults import GAUSSIAN_SIGMA_VOX

    cmd = dict(COMMAND_LIST)["sum"]
    p = next(p for p in cmd.params if p.name == "gaussian_sigma" and not isinstance(p, OldSpelling))
    assert p.default == GAUSSIAN_SIGMA_VOX
    help_text = cmd.get_help(click.Context(cmd, info_name="sum", terminal_width=HELP_WIDTH))
    assert "0.4247" in help_text and str(GAUSSIAN_SIGMA_VOX) not in help_text


def test_the_docs_use_no_old_spelling():
    # README, docs, workflows, Makefile and examples name the options by their new spellings.
    root = Path(__file__).resolve().parents[2]
    olds = {p.old for _, _, p in OLD} - _retired_names_reused() - {"--out"}
    files = [root / "README.md", root / "Makefile", *root.glob("docs/*.md"), *root.glob("examples/**/*")]
    files += [*root.glob("workflows/*.yaml"), *root.glob("scripts/*")]
    found = []
    for f in files:
        if not f.is_file() or f.suffix not in ("", ".md", ".yaml", ".py", ".sh", ".csv"):
            continue
        text = f.read_text(encoding="utf-8", errors="replace")
        if f.name == "conventions.md":  # its table of renames names the old spellings
            text = re.sub(r"## Option names.*?(?=\n## )", "", text, flags=re.S)
        for old in olds:
            if re.search(rf"(?<![\w-]){re.escape(old)}(?![\w-])", text):
                found.append(f"{f.relative_to(root)}: {old}")
    assert not found, found
