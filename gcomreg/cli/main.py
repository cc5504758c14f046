"""Entry point: the ``gcomreg`` click group and the error policy.

Policy: a user-facing problem (bad input, bad option, unreadable file) prints one line
``Error: <message>`` on stderr and exits with status 1 (2 for usage errors), with no
traceback. An unexpected internal failure prints ``Error: internal error ...`` and exits
with status 3; ``--debug`` (or ``GCOMREG_DEBUG=1``) shows the traceback instead.

Signals (:mod:`gcomreg._helpers`): SIGINT, SIGTERM and SIGHUP stop the command; the outputs in
progress (temporary files and folders) are removed, one ``Error: interrupted by SIGTERM ...``
line is printed and the status is 128 + the signal number (130, 143, 129).
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
from collections.abc import Sequence

import click

from gcomreg._helpers import Interrupted, SignalHandlers, signal_name
from gcomreg.cli.console import err_console, route_warnings
from gcomreg.errors import GcomregError

#: Subcommands, imported only when used (start-up time of a pipeline step matters).
COMMANDS = {
    "simulate": "gcomreg.cli.simulate:simulate",
    "reconstruct": "gcomreg.cli.reconstruct:reconstruct_cmd",
    "recon-mc": "gcomreg.cli.reconstruct:recon_mc_cmd",
    "estimate-projections": "gcomreg.cli.estimate_projections:estimate_projections",
    "estimate": "gcomreg.cli.estimate:estimate",
    "realign": "gcomreg.cli.realign:realign_cmd",
    "sum": "gcomreg.cli.sum:sum_command",
    "compare": "gcomreg.cli.compare:compare",
    "convert": "gcomreg.cli.convert:convert",
    "motion": "gcomreg.cli.motion:motion",
    "run": "gcomreg.cli.run:run",
}

#: Each subcommand's ``short_help``, for ``gcomreg --help`` without importing the subcommands
#: (their modules import the cores); tests/cli/test_startup.py checks them against the commands.
COMMAND_HELP = {
    "compare": "Compare images and motions; figures and polar maps.",
    "convert": "Convert images, projections and motions between NIfTI/JSON, DICOM and Interfile.",
    "estimate": "Estimate rigid motion (GCOM points, principal axes, refinement).",
    "estimate-projections": "Motion inside one acquisition: find the steps, fit each segment's pose.",
    "motion": "Invert, compose and export motion files.",
    "realign": "One μ-map for all poses: reconstruct and estimate until the motion settles.",
    "recon-mc": "OSEM that models known rigid motion per view (motion compensation).",
    "reconstruct": "OSEM reconstruction with attenuation, resolution and scatter modelling.",
    "run": "Run a workflow (YAML): skipping, matrix, batches, Dask.",
    "simulate": "Simulate analytic phantoms and SPECT acquisitions.",
    "sum": "Sum frames after moving them back with their motion.",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use (``COMMANDS``)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(COMMANDS))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            module, _, attr = COMMANDS[cmd_name].partition(":")
            cmd = getattr(importlib.import_module(module), attr)
            self.add_command(cmd, cmd_name)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list of ``--help`` from :data:`COMMAND_HELP`, importing no subcommand."""
        names = [n for n in self.list_commands(ctx) if n in COMMAND_HELP or n in self.commands]
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for n in names:
            cmd = self.commands.get(n)
            if cmd is not None and cmd.hidden:
                continue
            rows.append((n, cmd.get_short_help_str(limit) if cmd is not None else COMMAND_HELP[n]))
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    """``--version``: the package version, read only when asked (start-up time of every command)."""
    if not value or ctx.resilient_parsing:
        return
    from gcomreg import __version__

    click.echo(f"gcomreg, version {__version__}")
    ctx.exit()


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show the version and exit.",
)
@click.option("-v", "--verbose", count=True, help="More log output (repeatable).")
@click.option("--debug", is_flag=True, envvar="GCOMREG_DEBUG", help="Show tracebacks of internal errors.")
@click.pass_context
def cli(ctx: click.Context, verbose: int, debug: bool) -> None:
    """Rigid-body motion in emission tomography (SPECT, PET).

    Generalized centre-of-mass points (Feng et al., IEEE TNS 53(5), 2006), principal
    axes and intensity refinement; SPECT simulation, OSEM, motion compensation.
    Motions map reference points to moving points in world mm (RAS+).
    """
    level = logging.WARNING - 10 * verbose
    logging.basicConfig(level=max(level, logging.DEBUG), format="%(levelname)s %(name)s: %(message)s")
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


def _one_line(msg: str) -> str:
    return " ".join(str(msg).split())


def _interrupted(exc: BaseException) -> int:
    """One ``Error:`` line for a signal (Ctrl-C without our handler is SIGINT); 128 + its number."""
    signum = exc.signum if isinstance(exc, Interrupted) else 2  # SIGINT
    err_console().print(
        f"Error: interrupted by {signal_name(signum)}; the outputs in progress were removed", markup=False
    )
    return 128 + signum


def main(args: Sequence[str] | None = None) -> int:
    """Run the CLI; returns (and, as a console script, exits with) the status code."""
    argv = list(sys.argv[1:] if args is None else args)
    debug = "--debug" in argv or os.environ.get("GCOMREG_DEBUG") == "1"
    handlers = SignalHandlers()
    try:
        handlers.install()
        return _run(argv, debug=debug)
    except KeyboardInterrupt as exc:  # a signal after the command's own handling
        return _interrupted(exc)
    finally:
        handlers.restore()


def _run(argv: list[str], *, debug: bool) -> int:
    try:
        with route_warnings():
            rv = cli.main(args=argv, prog_name="gcomreg", standalone_mode=False)
        # click returns the code of a ``click.exceptions.Exit`` (e.g. 143 after SIGTERM)
        return rv if isinstance(rv, int) and not isinstance(rv, bool) else 0
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except click.exceptions.Abort as exc:  # click's form of KeyboardInterrupt (and of EOF at a prompt)
        if isinstance(exc.__cause__, KeyboardInterrupt):
            return _interrupted(exc.__cause__)
        err_console().print("Error: aborted", markup=False)
        return 1
    except click.UsageError as exc:
        hint = ""
        if exc.ctx is not None:
            hint = f" (see '{exc.ctx.command_path} --help')"
        err_console().print(f"Error: {_one_line(exc.format_message())}{hint}", markup=False)
        return 2
    except click.ClickException as exc:
        err_console().print(f"Error: {_one_line(exc.format_message())}", markup=False)
        return exc.exit_code or 1
    except GcomregError as exc:
        err_console().print(f"Error: {_one_line(str(exc))}", markup=False)
        return 1
    except MemoryError as exc:
        why = _one_line(str(exc))
        err_console().print(f"Error: not enough memory{f' ({why})' if why else ''}", markup=False)
        return 1
    except OSError as exc:
        err_console().print(f"Error: {_one_line(str(exc))}", markup=False)
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except Exception as exc:  # the last line of defence: never a bare traceback
        if debug:
            raise
        err_console().print(
            f"Error: internal error ({type(exc).__name__}: {_one_line(str(exc))}); "
            "rerun with --debug for the traceback",
            markup=False,
        )
        return 3


def entry() -> None:  # pragma: no cover - console script shim
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    entry()
