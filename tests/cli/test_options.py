"""The shared options of gcomreg/cli/options.py: one declaration, one help text, the same parse."""

from __future__ import annotations

import click
import pytest

from gcomreg.cli.main import COMMANDS, cli
from gcomreg.cli.options import parse_sigmas
from gcomreg.estimate.gcom import DEFAULT_SIGMAS_VOX


def _commands():
    ctx = click.Context(cli)
    for name in COMMANDS:
        cmd = cli.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(ctx):
                yield f"{name} {sub}", cmd.get_command(ctx, sub)
        else:
            yield name, cmd


def test_the_default_sigmas_parse_to_the_estimator_default():
    # Regression: estimate and realign compared the text with "0:5.5:0.5" instead of parsing it.
    assert parse_sigmas("0:5.5:0.5") == DEFAULT_SIGMAS_VOX
    assert parse_sigmas("0,1,2.5") == (0.0, 1.0, 2.5)
    with pytest.raises(click.BadParameter):
        parse_sigmas("1:2")
    for name in ("estimate", "realign"):
        opt = next(p for p in dict(_commands())[name].params if p.name == "sigmas")
        assert opt.type_cast_value(click.Context(click.Command("x")), opt.default) == DEFAULT_SIGMAS_VOX


@pytest.mark.parametrize(
    "option",
    [
        "--quiet",
        "--threads",
        "--format",
        "--like",
        "--overwrite",
        "--iterations",
        "--subsets",
        "--no-ac",
        "--no-resolution-model",
        "--dew-k",
        "--size",
        "--voxel-mm",
        "--voxel-subsamples",
        "--mu",
        "--sigmas-vox",
        "--powers",
        "--method",
    ],
)
def test_a_shared_option_has_one_help_text_everywhere(option):
    # (--scatter was two ideas; now --scatter-model in simulate, --scatter-correction in the reconstructions.)
    helps = {}
    for name, cmd in _commands():
        for p in cmd.params:
            if isinstance(p, click.Option) and option in p.opts:
                helps.setdefault((p.help or "").split(";")[0], []).append(name)
    assert helps, f"no command has {option}"
    assert len(helps) == 1, f"{option} has {len(helps)} help texts: {helps}"


def test_commands_that_run_in_threads_take_threads():
    have = {name for name, cmd in _commands() if any(p.name == "threads" for p in cmd.params)}
    assert {"reconstruct", "recon-mc", "estimate", "realign", "estimate-projections", "sum"} <= have
