"""Start-up of the command line: ``--help`` imports no numerical or drawing library.

A per-patient batch script or a shell completion starts ``gcomreg`` again and again; the
subcommands and their cores (numpy, scipy, nibabel, pydicom, matplotlib) and rich are imported
only when a command runs. Each check runs in a fresh interpreter, so that nothing an earlier
test imported hides an import.
"""

from __future__ import annotations

import json
import subprocess
import sys

import click
import pytest

from gcomreg.cli.main import COMMAND_HELP, COMMANDS, cli

#: Libraries ``--help`` must not import.
HEAVY = ("numpy", "scipy", "nibabel", "rich", "matplotlib", "pydicom")

_PROBE = r"""
import contextlib, io, json, sys
from gcomreg.cli.main import main
heavy = {heavy!r}
found = {{}}
for argv in {argvs!r}:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        code = main(argv)
    assert code == 0 and "Usage:" in out.getvalue(), (argv, code, out.getvalue())
    found[" ".join(argv)] = sorted(m for m in heavy if m in sys.modules)
    if found[" ".join(argv)]:
        break  # a later command line would be hidden by this one's imports
print(json.dumps(found))
"""


def _imports_of(*argvs: list[str]) -> dict[str, list[str]]:
    code = _PROBE.format(heavy=HEAVY, argvs=[list(a) for a in argvs])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _command_paths() -> list[list[str]]:
    """Every command line ``CMD --help`` and ``GROUP SUB --help`` of the CLI."""
    paths: list[list[str]] = []
    ctx = click.Context(cli)
    for name in sorted(COMMANDS):
        cmd = cli.get_command(ctx, name)
        paths.append([name, "--help"])
        if isinstance(cmd, click.Group):
            paths += [[name, sub, "--help"] for sub in cmd.list_commands(click.Context(cmd))]
    return paths


def test_gcomreg_help_imports_no_heavy_library():
    found = _imports_of(["--help"])
    assert found == {"--help": []}


@pytest.mark.slow  # imports every command module in a fresh interpreter (about 1 s quiet)
def test_every_command_help_imports_no_heavy_library():
    paths = _command_paths()
    found = _imports_of(*paths)
    offenders = {k: v for k, v in found.items() if v}
    assert not offenders, f"--help imported {offenders}"
    assert len(found) == len(paths)


def test_version_is_read_on_demand():
    from gcomreg import __version__

    out = subprocess.run(
        [sys.executable, "-c", "from gcomreg.cli.main import main; main(['--version'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.strip() == f"gcomreg, version {__version__}"


def test_the_listed_help_is_each_commands_own():
    ctx = click.Context(cli)
    assert set(COMMAND_HELP) == set(COMMANDS)
    for name in COMMANDS:
        cmd = cli.get_command(ctx, name)
        assert cmd is not None and cmd.short_help == COMMAND_HELP[name], name


@pytest.mark.parametrize(
    ("name", "owner"),
    [
        ("PHANTOM_NAMES", "gcomreg.simulate.phantoms"),
        ("GAUSSIAN_SIGMA_VOX", "gcomreg.resample"),
        ("SCATTER_METHODS", "gcomreg.recon.osem"),
        ("DEW_K_DEFAULT", "gcomreg.recon.osem"),
        ("STARTS", "gcomreg.estimate.realign"),
        ("DEFAULT_ROUNDS", "gcomreg.estimate.realign"),
        ("DEFAULT_START", "gcomreg.estimate.realign"),
        ("DEFAULT_TOL_DEG", "gcomreg.estimate.realign"),
        ("DEFAULT_TOL_MM", "gcomreg.estimate.realign"),
    ],
)
def test_the_help_defaults_are_the_cores(name, owner):
    import importlib

    from gcomreg.cli import defaults

    core = getattr(importlib.import_module(owner), name)
    mine = getattr(defaults, name)
    assert mine == core and type(mine) is type(core), name
