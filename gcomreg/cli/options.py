"""The options several commands share, each declared once with one help text (rio's ``options.py``).

A command module imports this module (``from gcomreg.cli import options``) and takes an option by
decorating itself with it; the parameter names below are what the command's function receives (and
what a workflow step names in ``args:``). Blocks of options arrive as the core's own settings object
(:class:`gcomreg.recon.osem.OsemSettings`, :class:`gcomreg.estimate.EstimationSettings`,
:class:`gcomreg.simulate.acquire.CountSettings`), built here from
the options and passed on as it is; single options are declared with the
factories :func:`output_option`, :func:`path_option` (types :data:`PATH`, :data:`FILE`,
:data:`FOLDER`) and :func:`setting` (a number or a choice whose default ``--help`` shows)::

    @click.command()
    @options.output_option("Output image.")
    @options.recon_options()
    @options.setting("--postfilter-fwhm-mm", click.FloatRange(min=0), 0.0, "FWHM.", name="postfilter_mm")
    @options.image_output_options
    @options.threads_option
    @options.quiet_option
    def recon(output, osem, attenuation_correction, postfilter_mm, image_out, threads, quiet):
        ...
        osem = dataclasses.replace(osem, postfilter_fwhm_mm=postfilter_mm)
        rec = reconstruct(data, mu_map_cm=mu, osem=osem, threads=threads)
        write_image(output, volume, **image_out.write_options())

Exit codes (every command, docs/conventions.md): a usage error — a bad or missing option, options
that exclude each other — raises :class:`click.UsageError` / :class:`click.BadParameter` and exits
with 2; bad input (a file that is missing, unreadable or inconsistent) raises
:class:`gcomreg.errors.InputError` and exits with 1.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar

import click

from gcomreg.cli.defaults import DEW_K_DEFAULT, SCATTER_METHODS
from gcomreg.errors import InputError
from gcomreg.io.atomic import output_transaction

if TYPE_CHECKING:
    from gcomreg.estimate import EstimationSettings
    from gcomreg.motion import RigidMotion
    from gcomreg.simulate.acquire import CountSettings
    from gcomreg.simulate.acquisition import ScatterModel

__all__ = [
    "FILE",
    "FOLDER",
    "INTERNAL_OPTIONS",
    "OLD_SPELLINGS_UNTIL",
    "PATH",
    "SEED_HELP",
    "SHORT_OPTIONS",
    "VOCABULARY",
    "AcquisitionOptions",
    "Counts",
    "ImageOutput",
    "OldSpelling",
    "PhantomGrid",
    "PoseOptions",
    "ScheduleOptions",
    "Seed",
    "Term",
    "TrackerOptions",
    "acquisition_options",
    "all_or_nothing",
    "apply_options",
    "bundle",
    "check_counts",
    "estimation_options",
    "format_option",
    "fov_masks",
    "fov_option",
    "image_output_options",
    "image_write_options",
    "int_list",
    "keyword_arguments",
    "mu_option",
    "optional",
    "output_option",
    "overwrite_option",
    "paper_position",
    "parse_sigmas",
    "path_option",
    "phantom_grid_options",
    "pose_options",
    "quiet_option",
    "recon_options",
    "renamed",
    "schedule_options",
    "setting",
    "shown_default",
    "size_option",
    "threads_option",
    "tracker_options",
    "xyz_option",
]

F = TypeVar("F", bound=Callable[..., Any])


def apply_options(f: F, options: list[Callable[[Any], Any]]) -> F:
    """Decorate ``f`` with ``options`` so that they show in ``--help`` in the order listed."""
    for opt in reversed(options):
        f = opt(f)
    return f


#: The types of file parameters (values :class:`pathlib.Path`): any path (a file, or a folder
#: of DICOM files), a file (an existing folder is refused) and a folder (an existing file is refused).
PATH = click.Path(path_type=Path)
FILE = click.Path(dir_okay=False, path_type=Path)
FOLDER = click.Path(file_okay=False, path_type=Path)


def output_option(help: str, *, kind: click.Path = PATH) -> Callable[[F], F]:
    """``-o/--output PATH`` (required): the command's main output, a ``kind`` path (a file or a
    folder, which ``help`` says), as parameter ``output``."""
    return click.option("-o", "--output", "output", required=True, type=kind, metavar="PATH", help=help)


def path_option(
    decl: str, help: str, *, name: str | None = None, kind: click.Path = PATH, **extra: Any
) -> Callable[[F], F]:
    """An option naming a file or folder (a ``kind`` path; ``None`` when not given), as parameter
    ``name`` where it is not the option's; ``extra``: further :func:`click.option` settings."""
    decls = (decl,) if name is None else (decl, name)
    return click.option(*decls, type=kind, help=help, **extra)


def shown_default(value: Any) -> bool | str:
    """What ``--help`` shows as a default: a float rounded to 4 significant digits
    (``0.42466090014400953`` shows as ``0.4247``), anything else as click shows it."""
    if isinstance(value, float) and not isinstance(value, bool):
        short = f"{value:.4g}"
        return True if float(short) == value else short
    return True


def setting(decl: str, kind: click.ParamType, default: Any, help: str, *, name: str | None = None) -> Callable[[F], F]:
    """An option taking a number or a choice, whose default ``--help`` shows (rounded,
    :func:`shown_default`): ``setting("--rounds", click.IntRange(min=1), 6, "Rounds.")`` is
    ``click.option("--rounds", type=click.IntRange(min=1), default=6, show_default=True,
    help="Rounds.")``; ``name`` is the parameter's name where it is not the option's."""
    decls = (decl,) if name is None else (decl, name)
    return click.option(*decls, type=kind, default=default, show_default=shown_default(default), help=help)


def optional(
    decl: str, kind: click.ParamType | None, help: str, *, name: str | None = None, metavar: str | None = None
) -> Callable[[F], F]:
    """An option that is ``None`` when not given, a default ``--help`` does not show (the help says
    what leaving it out means): ``optional("--start-s", click.FloatRange(min=0), "Start (s).")`` is
    ``click.option("--start-s", type=click.FloatRange(min=0), default=None, help="Start (s).")``;
    ``kind`` ``None``: text; ``name`` as for :func:`setting`; ``metavar``: what ``--help`` shows after the name."""
    decls = (decl,) if name is None else (decl, name)
    shown: dict[str, Any] = {} if metavar is None else {"metavar": metavar}
    return click.option(*decls, type=kind, default=None, help=help, **shown)


# --------------------------------------------------------------------------- old spellings
#: The last release that accepts the old spellings of the options issue 26 renamed.
OLD_SPELLINGS_UNTIL = "0.2"


class OldSpelling(click.Option):
    """A renamed option's old spelling, kept for one release (:func:`renamed`): hidden from
    ``--help``; given on the command line it prints one ``Warning:`` line on stderr naming the
    new spelling and hands its value to the new option, as if the new spelling had been typed.
    Giving both spellings is a usage error."""

    def __init__(self, old: str, new: click.Option) -> None:
        self.old = old
        self.new = new
        self.new_spelling = max((o for o in new.opts if o.startswith("--")), key=len)
        super().__init__(
            [old, f"old_{(new.name or '').strip('_')}_{old.lstrip('-').replace('-', '_')}"],
            type=None if new.is_flag else new.type,
            nargs=1 if new.is_flag else new.nargs,
            is_flag=True if new.is_flag else None,
            multiple=new.multiple,
            metavar=new.metavar,
            hidden=True,
            is_eager=True,  # before the new spelling, whose value (and required check) it sets
            expose_value=False,
            help=f"Old spelling of {self.new_spelling}.",
        )

    def handle_parse_result(self, ctx: click.Context, opts: Any, args: list[str]) -> tuple[Any, list[str]]:
        given = self.name in opts
        if given and self.new.name in opts and not ctx.resilient_parsing:
            raise click.UsageError(f"give {self.new_spelling} or its old spelling {self.old}, not both", ctx)
        value, args = super().handle_parse_result(ctx, opts, args)
        if given:  # also when parsing resiliently: the workflow runner reads what a command line writes
            ctx.default_map = {**(ctx.default_map or {}), self.new.name or "": opts[self.name]}
            if not ctx.resilient_parsing:
                click.echo(
                    f"Warning: {self.old} is deprecated (kept until release {OLD_SPELLINGS_UNTIL}); "
                    f"use {self.new_spelling}",
                    err=True,
                )
        return value, args


def renamed(old: str, option: Callable[[F], F]) -> Callable[[F], F]:
    """``option`` (a :func:`click.option` decorator) with its old spelling ``old`` kept for one
    release (:class:`OldSpelling`): ``renamed("--postfilter", setting("--postfilter-fwhm-mm", ...))``."""

    def deco(f: F) -> F:
        f = option(f)
        new = f.__click_params__[-1]  # type: ignore[attr-defined]
        if not isinstance(new, click.Option):
            raise TypeError(f"{old}: the old spelling of an option, not of {new!r}")
        f.__click_params__.append(OldSpelling(old, new))  # type: ignore[attr-defined]
        return f

    return deco


def _fov_paths(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[Path, Path] | None:
    if value is None:
        return None
    parts = [p for p in value.split(",") if p]
    if not 1 <= len(parts) <= 2:
        raise click.BadParameter("give REF_MASK or REF_MASK,MOV_MASK (one or two mask images)", ctx, param)
    return Path(parts[0]), Path(parts[-1])


#: ``--fov REF_MASK[,MOV_MASK]`` (parameter ``fov``: ``(reference mask, moving mask)`` paths or
#: ``None``): where the images were measured, for inputs that do not carry it (docs/conventions.md,
#: "Field of view"). One mask serves both images (one scanner, the patient moved in it).
fov_option = click.option(
    "--fov",
    "fov",
    metavar="REF_MASK[,MOV_MASK]",
    callback=_fov_paths,
    default=None,
    help="Field-of-view masks (non-zero: measured) of the reference and the moving images; one mask serves "
    "both [default: each image's own: its sidecar, DICOM Reconstruction Diameter or grid box].",
)


def fov_masks(fov: tuple[Path, Path] | None, reference: Any, moving: list[Any]) -> tuple[Any, list[Any]]:
    """The reference and moving volumes with the ``--fov`` masks as their fields of view (unchanged
    when ``fov`` is ``None``)."""
    if fov is None:
        return reference, moving
    from gcomreg.io.images import read_fov_mask

    ref_fov = read_fov_mask(fov[0], reference)
    mov_fov = ref_fov if fov[1] == fov[0] else read_fov_mask(fov[1], moving[0] if moving else None)
    return reference.with_fov(ref_fov), [m.with_fov(mov_fov) for m in moving]


#: ``-q/--quiet`` (parameter ``quiet``): results go to files only; errors and warnings still show.
quiet_option = click.option(
    "-q", "--quiet", is_flag=True, help="No summary, table or progress display (errors and warnings still show)."
)

#: ``--threads`` (parameter ``threads``): threads inside this one process. Not ``run --jobs``,
#: which is the number of worker processes (steps at once).
threads_option = click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=None,
    help="Threads of this process (BLAS, FFTs, projector views) [default: all CPUs].",
)

#: ``--overwrite``: the one option that lets an output replace data gcomreg did not write.
overwrite_option = click.option(
    "--overwrite",
    is_flag=True,
    help="Let DICOM output replace an existing file or folder of DICOM files that gcomreg did "
    "not write (without it such outputs are refused; gcomreg's own earlier output is replaced).",
)

#: ``--format [nifti|dicom]`` (parameter ``image_format``) of commands that write images.
format_option = click.option(
    "--format",
    "image_format",
    type=click.Choice(["nifti", "dicom"]),
    default=None,
    help="Image output format (default: from the path: .nii/.nii.gz NIfTI; .dcm or a folder DICOM NM; NIfTI "
    "where the command names the files).",
)

#: ``--like DICOM``: the identifiers DICOM output carries.
like_option = click.option(
    "--like",
    type=PATH,
    default=None,
    help="DICOM file or folder whose patient, study and frame of reference DICOM output "
    "carries (default: new identifiers).",
)


def keyword_arguments(settings: Any, *, leave_out: tuple[str, ...] = ()) -> dict[str, Any]:
    """The fields of a settings dataclass (but ``leave_out``) as keyword arguments of a core
    function, the values as they are (:func:`dataclasses.asdict` would turn dataclasses into dicts)."""
    return {f.name: getattr(settings, f.name) for f in fields(settings) if f.name not in leave_out}


def bundle(name: str, make: Callable[..., Any], keys: tuple[str, ...]) -> Callable[[F], F]:
    """Hand the command the parameters ``keys`` as one parameter ``name`` = ``make(**those)``."""

    def deco(f: F) -> F:
        @functools.wraps(f)
        def wrapper(**kwargs: Any) -> Any:
            kwargs[name] = make(**{k: kwargs.pop(k) for k in keys})
            return f(**kwargs)

        return wrapper  # type: ignore[return-value]

    return deco


@dataclass(frozen=True)
class ImageOutput:
    """``--format``, ``--like`` and ``--overwrite``, as the command's parameter ``image_out``."""

    image_format: str | None = None
    like: Path | None = None
    overwrite: bool = False

    def write_options(self) -> dict[str, Any]:
        """Keyword arguments for :func:`gcomreg.io.images.write_image`."""
        return image_write_options(self.image_format, self.like, overwrite=self.overwrite)


def image_output_options(f: F) -> F:
    """Add ``--format [nifti|dicom]``, ``--like DICOM`` and ``--overwrite``, handed to the command
    as one parameter ``image_out`` (:class:`ImageOutput`)."""
    wrapped = bundle("image_out", ImageOutput, ("image_format", "like", "overwrite"))(f)
    return apply_options(wrapped, [format_option, like_option, overwrite_option])


def image_write_options(image_format: str | None, like: Path | None, *, overwrite: bool = False) -> dict[str, Any]:
    """Keyword arguments for :func:`gcomreg.io.images.write_image` from the options."""
    options: dict[str, Any] = {"image_format": image_format}
    if like is not None:
        from gcomreg.io.dicom import read_dicom_header  # imported on use: start-up time of every command

        options["like"] = read_dicom_header(like)
    if overwrite:
        options["overwrite"] = True
    return options


def all_or_nothing(*keys: str) -> Any:
    """Run the command inside one output transaction: the files named by the parameters
    ``keys`` are checked before the work and written all together, or none of them."""

    def deco(f: Any) -> Any:
        @functools.wraps(f)
        def wrapper(**kwargs: Any) -> Any:
            with output_transaction([kwargs.get(k) for k in keys]):
                return f(**kwargs)

        return wrapper

    return deco


# --------------------------------------------------------------------------- reconstruction
_RECON_NAMES = ("iterations", "subsets", "no_ac", "no_resolution_model", "scatter", "dew_k")


def recon_options(*, ac: bool = True, scatter: bool = True) -> Callable[[F], F]:
    """The reconstruction options block: ``--iterations``, ``--subsets``, ``--no-ac`` (with ``ac``),
    ``--no-resolution-model`` (old spelling ``--no-rr``), ``--scatter-correction`` (old spelling
    ``--scatter``) and ``--dew-k`` (with ``scatter``). The command receives them as one parameter
    ``osem``, the :class:`gcomreg.recon.osem.OsemSettings` they make (without ``scatter``: the settings'
    own ``scatter`` and ``dew_k``), and, with ``ac``, the parameter ``attenuation_correction``
    (``False`` for ``--no-ac``)."""
    opts: list[Callable[[Any], Any]] = [
        setting("--iterations", click.IntRange(min=1), 6, "OSEM iterations."),
        setting("--subsets", click.IntRange(min=1), 10, "OSEM subsets (1 = MLEM); at most the number of views."),
    ]
    if ac:
        opts.append(click.option("--no-ac", is_flag=True, help="No attenuation correction even if --mu is given."))
    opts.append(
        renamed(
            "--no-rr",
            click.option(
                "--no-resolution-model",
                "no_resolution_model",
                is_flag=True,
                help="No resolution modelling (the collimator response is not in the forward model).",
            ),
        )
    )
    if scatter:
        opts += [
            renamed(
                "--scatter",
                setting(
                    "--scatter-correction",
                    click.Choice(SCATTER_METHODS),
                    "none",
                    "Scatter correction: an estimate from the dual (dew) or triple (tew) energy window "
                    "added to the forward model.",
                    name="scatter",
                ),
            ),
            setting(
                "--dew-k", click.FloatRange(min=0), DEW_K_DEFAULT, "DEW factor k: scatter = k · lower-window counts."
            ),
        ]

    def deco(f: F) -> F:
        @functools.wraps(f)
        def wrapper(**kwargs: Any) -> Any:
            from gcomreg.recon.osem import OsemSettings  # imported when the command runs: start-up time

            got = {k: kwargs.pop(k, None) for k in _RECON_NAMES}
            block: dict[str, Any] = {}
            if scatter:
                block["scatter"] = got["scatter"] or "none"
                block["dew_k"] = DEW_K_DEFAULT if got["dew_k"] is None else got["dew_k"]
            osem = OsemSettings(
                iterations=got["iterations"],
                subsets=got["subsets"],
                resolution_model=not got["no_resolution_model"],
                **block,
            )
            if ac:
                kwargs["attenuation_correction"] = not got["no_ac"]
            return f(osem=osem, **kwargs)

        return apply_options(wrapper, opts)  # type: ignore[return-value]

    return deco


# --------------------------------------------------------------------------- phantoms
#: A length (mm) greater than 0.
_POSITIVE = click.FloatRange(min=0, min_open=True)

#: ``--size N`` (parameter ``size``) of the commands that evaluate a phantom.
size_option = setting(
    "--size", click.IntRange(min=8, max=512), 64, "Grid of N×N×N voxels (and a detector of N×N bins)."
)


@dataclass(frozen=True)
class PhantomGrid:
    """``--size``, ``--voxel-mm``, ``--cardiac-phase``, ``--voxel-subsamples``, ``--axial-fov-mm``
    and ``--transaxial-fov-mm``, as the command's parameter ``grid``."""

    size: int
    voxel_mm: float | None
    cardiac_state: Literal["ed", "es"] | None
    supersample: int
    axial_fov_mm: float | None = None
    transaxial_fov_mm: float | None = None

    def check(self, phantom: str) -> None:
        """Only the gated phantom has a cardiac state (a usage error otherwise)."""
        if self.cardiac_state is not None and phantom != "gated":
            raise click.UsageError(f"--cardiac-phase applies to the gated phantom only, not {phantom}")

    @property
    def bin_mm(self) -> float:
        """Voxel (and bin) size, mm: ``--voxel-mm`` or 400/N."""
        from gcomreg.simulate.phantoms import DEFAULT_FOV_MM

        return DEFAULT_FOV_MM / self.size if self.voxel_mm is None else float(self.voxel_mm)

    def measured(self) -> tuple[int, int] | None:
        """``(n_u, n_v)`` of the detector the field of view keeps (``None``: the whole N×N)."""
        if self.axial_fov_mm is None and self.transaxial_fov_mm is None:
            return None
        from gcomreg.simulate.acquisition import measured_detector

        return measured_detector(
            self.size, self.bin_mm, axial_fov_mm=self.axial_fov_mm, transaxial_fov_mm=self.transaxial_fov_mm
        )

    def acquisition_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.simulate.acquire.acquire_phantom`: the grid, the phase, the
        sub-samples and the measured detector."""
        return {
            "size": self.size,
            "voxel_mm": self.voxel_mm,
            "cardiac_state": self.cardiac_state,
            "supersample": self.supersample,
            "measured": self.measured(),
        }

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.simulate.phantoms.make_phantom` (the grid the field of view
        keeps: ``n_u × n_u × n_v`` voxels of the measured detector)."""
        out = keyword_arguments(self, leave_out=("axial_fov_mm", "transaxial_fov_mm"))
        cut = self.measured()
        if cut is not None:
            out["size"] = (cut[0], cut[0], cut[1])
            out["voxel_mm"] = self.bin_mm
        return out


def phantom_grid_options(f: F) -> F:
    """``--size``, ``--voxel-mm``, ``--cardiac-phase`` (old spelling ``--state``), ``--voxel-subsamples``
    (old spelling ``--supersample``) and the field of view of the commands that evaluate a phantom,
    handed to the command as one parameter ``grid`` (:class:`PhantomGrid`)."""
    return apply_options(
        bundle(
            "grid",
            PhantomGrid,
            ("size", "voxel_mm", "cardiac_state", "supersample", "axial_fov_mm", "transaxial_fov_mm"),
        )(f),
        [
            size_option,
            optional("--voxel-mm", _POSITIVE, "Voxel (and bin) size in mm [default: 400/N, a 400 mm field of view]."),
            renamed(
                "--state",
                optional(
                    "--cardiac-phase",
                    click.Choice(["ed", "es"]),
                    "Cardiac phase of the gated phantom: end-diastole or end-systole [default: ed].",
                    name="cardiac_state",
                ),
            ),
            renamed(
                "--supersample",
                setting(
                    "--voxel-subsamples",
                    click.IntRange(min=1, max=6),
                    3,
                    "Sub-samples per axis in each voxel when the phantom is evaluated (partial volume at edges).",
                    name="supersample",
                ),
            ),
            optional(
                "--axial-fov-mm",
                _POSITIVE,
                "Axial field of view (mm) smaller than the grid: the camera measures the central rows only; "
                "the body continues beyond the cut [default: the whole grid].",
            ),
            optional(
                "--transaxial-fov-mm",
                _POSITIVE,
                "Transaxial field of view (mm, detector width) smaller than the grid; the body continues "
                "beyond it [default: the whole grid].",
            ),
        ],
    )


# --------------------------------------------------------------------------- schedules
@dataclass(frozen=True)
class ScheduleOptions:
    """``--schedule-kind``, ``--step-at-views`` and ``--period-steps`` of ``simulate acquisition``,
    as the command's parameter ``schedule``."""

    schedule_kind: Literal["alternating", "periodic", "step"] | None
    step_at_text: str | None
    period_steps: int

    def kwargs(self, phantom: str) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.simulate.acquire.acquire_phantom`: the kind (``None``: the
        paper's for ``phantom``), the period and the step views, ``--step-at-views 20,40`` → ``(20, 40)``,
        which only a step schedule takes and needs (a usage error otherwise)."""
        from gcomreg.simulate.phantoms import PAPER_SCHEDULES

        text = self.step_at_text
        if (self.schedule_kind or PAPER_SCHEDULES[phantom]) != "step":
            if text is not None:
                raise click.UsageError("--step-at-views needs --schedule-kind step")
            step_at: tuple[int, ...] = ()
        elif text is None:
            raise click.UsageError("--schedule-kind step needs --step-at-views K1[,K2...]")
        else:
            step_at = int_list(text, "--step-at-views", " is not a comma-separated list of view numbers")
        return {"schedule_kind": self.schedule_kind, "period_steps": self.period_steps, "step_at": step_at}


def schedule_options(f: F) -> F:
    """``--schedule-kind`` (old spelling ``--schedule``), ``--step-at-views`` and ``--period-steps`` of
    ``simulate acquisition``, handed to the command as one parameter ``schedule`` (:class:`ScheduleOptions`)."""
    return apply_options(
        bundle("schedule", ScheduleOptions, ("schedule_kind", "step_at_text", "period_steps"))(f),
        [
            renamed(
                "--schedule",
                optional(
                    "--schedule-kind",
                    click.Choice(["alternating", "periodic", "step"]),
                    "alternating: every state at every view; periodic: the next state every --period-steps; "
                    "step: the next state at each --step-at-views [default: the paper's for the phantom].",
                    name="schedule_kind",
                ),
            ),
            optional(
                "--step-at-views",
                None,
                "With --schedule-kind step: the time steps (views per head, from 0) at which the object "
                "moves to the next state; all heads move together.",
                name="step_at_text",
                metavar="K1[,K2...]",
            ),
            setting("--period-steps", click.IntRange(min=1), 1, "Time steps per state of the periodic schedule."),
        ],
    )


# --------------------------------------------------------------------------- poses and trackers
def paper_position(phantom: str, position: int) -> tuple[str, RigidMotion]:
    """``--position K``: the name and motion (reference → pose) of the paper's K-th pose of ``phantom``."""
    from gcomreg.simulate.phantoms import paper_states

    states = paper_states(phantom)
    if not 1 <= position <= len(states):
        raise click.BadParameter(f"the {phantom} phantom has positions 1 to {len(states)}", param_hint="--position")
    return states[position - 1]


@dataclass(frozen=True)
class PoseOptions:
    """``--rotate-deg``, ``--translate-mm``, ``--center-mm`` and ``--position`` of ``simulate phantom``,
    as the command's parameter ``pose``."""

    rotate_deg: tuple[float, float, float] | None
    translate_mm: tuple[float, float, float] | None
    center_mm: tuple[float, float, float]
    position: int | None

    def resolve(self, phantom: str) -> tuple[str, RigidMotion]:
        """The pose's name and motion: the paper's ``--position`` of ``phantom``, or ``--rotate-deg`` and
        ``--translate-mm`` about ``--center-mm`` (``custom``; neither: ``reference``)."""
        from gcomreg.motion import RigidMotion

        moved = self.rotate_deg is not None or self.translate_mm is not None
        if self.position is not None and moved:
            raise click.UsageError("--position replaces --rotate-deg/--translate-mm; give one or the other")
        if self.position is not None:
            return paper_position(phantom, self.position)
        zero = (0.0, 0.0, 0.0)
        motion = RigidMotion.from_euler(
            self.rotate_deg or zero, translation_mm=self.translate_mm or zero, center_mm=self.center_mm
        )
        return "custom" if moved else "reference", motion


def pose_options(f: F) -> F:
    """``--rotate-deg``, ``--translate-mm``, ``--center-mm`` and ``--position`` of ``simulate phantom``,
    handed to the command as one parameter ``pose`` (:class:`PoseOptions`)."""
    return apply_options(
        bundle("pose", PoseOptions, ("rotate_deg", "translate_mm", "center_mm", "position"))(f),
        [
            xyz_option(
                "--rotate-deg", "RX RY RZ", "Euler angles (deg, R = Rz·Ry·Rx) of the motion, about --center-mm."
            ),
            xyz_option("--translate-mm", "TX TY TZ", "Translation of the motion (mm)."),
            xyz_option(
                "--center-mm",
                "CX CY CZ",
                "Centre of the rotation (world mm).",
                default=(0.0, 0.0, 0.0),
                show_default=True,
            ),
            optional(
                "--position", click.IntRange(min=1), "Use the paper's K-th pose of the phantom instead (1 = reference)."
            ),
        ],
    )


@dataclass(frozen=True)
class TrackerOptions:
    """``--tracker-out`` and ``--tracker-jitter`` of ``simulate acquisition``, as the command's parameter
    ``tracker``."""

    tracker_out: Path | None
    tracker_jitter: tuple[float, float] | None

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.simulate.acquire.acquire_phantom`: the tracker's measurement
        error (deg, mm; 0: exact)."""
        rot_sd, trans_sd = self.tracker_jitter or (0.0, 0.0)
        return {"tracker_rotation_sd_deg": rot_sd, "tracker_translation_sd_mm": trans_sd}


def tracker_options(f: F) -> F:
    """``--tracker-out`` and ``--tracker-jitter`` of ``simulate acquisition``, handed to the command as one
    parameter ``tracker`` (:class:`TrackerOptions`)."""
    return apply_options(
        bundle("tracker", TrackerOptions, ("tracker_out", "tracker_jitter"))(f),
        [
            path_option(
                "--tracker-out",
                "Tracker-like motion file (gcomreg-motion/1) [default: OUTPUT stem + _tracker.json].",
                kind=FILE,
            ),
            click.option(
                "--tracker-jitter",
                nargs=2,
                type=click.FloatRange(min=0),
                default=None,
                metavar="DEG MM",
                help="Measurement error of each tracker pose: SD per axis of rotation (deg) and "
                "translation (mm), e.g. 0.1 0.1 for a Polaris [default: exact].",
            ),
        ],
    )


def int_list(text: str, option: str, error: str) -> tuple[int, ...]:
    """``"20, 40"`` → ``(20, 40)``: the integers of ``option``'s comma-separated value; otherwise a usage
    error, ``repr(text)`` followed by ``error``."""
    try:
        return tuple(int(t) for t in text.replace(" ", "").split(",") if t)
    except ValueError:
        raise click.BadParameter(f"{text!r}{error}", param_hint=option) from None


# --------------------------------------------------------------------------- estimation
class Sigmas(click.ParamType):
    """GCOM presmoothing widths in voxels: ``START:STOP:STEP`` (inclusive) or a comma list ``0,1,2.5``.

    The default is parsed like any value: ``"0:5.5:0.5"`` is
    :data:`gcomreg.estimate.gcom.DEFAULT_SIGMAS_VOX`."""

    name = "SIGMAS"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        text = str(value)
        try:
            if ":" in text:
                parts = [float(p) for p in text.split(":")]
                if len(parts) != 3 or parts[2] <= 0:
                    raise ValueError
                start, stop, step = parts
                n = math.floor((stop - start) / step + 1e-9) + 1
                vals = tuple(round(start + i * step, 10) for i in range(max(n, 0)))
            else:
                vals = tuple(float(p) for p in text.split(",") if p.strip())
        except ValueError:
            self.fail(f"{text!r}: use START:STOP:STEP or a comma list, in voxels", param, ctx)
        if not vals or min(vals) < 0:
            self.fail(f"{text!r}: sigmas must be >= 0 voxels", param, ctx)
        return vals


def parse_sigmas(text: str) -> tuple[float, ...]:
    """``"0:5.5:0.5"`` → ``(0.0, 0.5, …, 5.5)``; ``"0,1,2.5"`` → ``(0.0, 1.0, 2.5)`` (voxels)."""
    return Sigmas().convert(text, None, None)


def _estimation(
    method: str, refine: bool, refine_sigma: float, powers: int, sigmas: tuple[float, ...]
) -> EstimationSettings:
    from gcomreg.estimate import EstimationSettings  # imported when the command runs: start-up time

    return EstimationSettings(
        method=method, refine=refine, refine_sigma_vox=refine_sigma, n_powers=powers, sigmas_vox=sigmas
    )


def estimation_options(*, refine_default: bool) -> Callable[[F], F]:
    """``--method``, ``--refine/--no-refine`` (default ``refine_default``), ``--refine-sigma-vox``,
    ``--powers`` and ``--sigmas-vox`` (a tuple of voxels; old spellings ``--refine-sigma``,
    ``--sigmas``) of the commands that estimate motion from images, handed to the command as one
    parameter ``estimation``, the :class:`gcomreg.estimate.EstimationSettings` they make (its other
    fields at their defaults)."""
    keys = ("method", "refine", "refine_sigma", "powers", "sigmas")
    return lambda f: apply_options(
        bundle("estimation", _estimation, keys)(f),
        [
            setting(
                "--method",
                click.Choice(["gcom", "pa"]),
                "gcom",
                "gcom: generalized centre-of-mass points (Feng 2006); pa: principal axes.",
            ),
            click.option(
                "--refine/--no-refine",
                default=refine_default,
                show_default=True,
                help="Refine the estimate by minimising the RMSD over the six rigid parameters.",
            ),
            renamed(
                "--refine-sigma",
                setting(
                    "--refine-sigma-vox",
                    click.FloatRange(min=0),
                    1.0,
                    "Presmoothing sigma (voxels) of both images inside the refinement objective.",
                    name="refine_sigma",
                ),
            ),
            setting("--powers", click.IntRange(min=3, max=12), 5, "Number N of GCOM power functions I^1..I^N."),
            renamed(
                "--sigmas",
                setting(
                    "--sigmas-vox",
                    Sigmas(),
                    "0:5.5:0.5",
                    "GCOM presmoothing sigmas (voxels): START:STOP:STEP or a comma list.",
                    name="sigmas",
                ),
            ),
        ],
    )


# --------------------------------------------------------------------------- counts and seeds
class Counts(click.ParamType):
    """A positive number of counts: ``1e6``, ``500000``, or with a suffix ``1M``, ``0.5M``, ``100k``."""

    name = "COUNTS"
    _SUFFIX: ClassVar[dict[str, float]] = {"k": 1e3, "K": 1e3, "m": 1e6, "M": 1e6, "g": 1e9, "G": 1e9}

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        if isinstance(value, int | float):
            v = float(value)
        else:
            text = str(value).strip()
            scale = self._SUFFIX.get(text[-1:], 1.0)
            try:
                v = float(text[:-1] if scale != 1.0 else text) * scale
            except ValueError:
                self.fail(f"{value!r} is not a number of counts (e.g. 1e6, 1M, 0.5M, 100k)", param, ctx)
        if not v > 0:
            self.fail(f"{value!r}: counts must be positive", param, ctx)
        return v


#: The help of a ``--seed`` that seeds Poisson noise.
SEED_HELP = "Seed of the Poisson noise: an integer, or any text (hashed to an integer)."


class Seed(click.ParamType):
    """A random seed: a non-negative integer, or text (:func:`gcomreg.simulate.acquisition.seed_from_text`)."""

    name = "SEED"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> int:
        from gcomreg.simulate.acquisition import seed_from_text

        try:
            return seed_from_text(value)
        except InputError as exc:
            self.fail(str(exc), param, ctx)


# --------------------------------------------------------------------------- acquisitions
_OVERSAMPLE_HELP = {
    "project": "K > 1: a forward model independent of the reconstruction: the images replicated onto a "
    "K-times finer grid, ray-driven projector; 1: the reconstruction's projector.",
    "acquisition": "K > 1: a forward model independent of the reconstruction: the phantom evaluated on a "
    "K-times finer grid, ray-driven projector; 1: the reconstruction's projector and grid.",
}


def _oversample_option(command: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    return renamed(
        "--oversample",
        setting("--grid-oversample", click.IntRange(min=1, max=4), 1, _OVERSAMPLE_HELP[command], name="oversample"),
    )


# --------------------------------------------------------------------------- shared options
def xyz_option(decl: str, metavar: str, help: str, **extra: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """An option of three numbers (x, y, z; ``None`` when not given unless ``extra`` sets a default)."""
    extra.setdefault("default", None)
    return click.option(decl, nargs=3, type=float, metavar=metavar, help=help, **extra)


def _orbit_options(defaults: bool) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Orbit options; with ``defaults`` False they default to the phantom's paper orbit."""

    def note(value: object) -> str:
        return f" [default: {value}]" if defaults else " [default: the paper's orbit for the phantom]"

    opts = [
        click.option(
            "--views",
            "n_views",
            type=click.IntRange(min=1),
            default=60 if defaults else None,
            help="Views per head." + note(60),
        ),
        click.option(
            "--arc-deg",
            type=click.FloatRange(min=0, min_open=True, max=360),
            default=180.0 if defaults else None,
            help="Arc per head (degrees)." + note(180),
        ),
        click.option(
            "--heads",
            type=click.IntRange(min=1, max=4),
            default=1 if defaults else None,
            help="Detector heads, on adjacent arcs." + note(1),
        ),
        click.option(
            "--start-deg",
            type=float,
            default=0.0 if defaults else None,
            help="Gantry angle of the first view (0 = detector anterior, 90 = patient's right; "
            "a cardiac 180° arc from LPO 45° to RAO 45° starts at 225)." + note(0.0),
        ),
        setting("--radius-mm", click.FloatRange(min=0, min_open=True), 250.0, "Rotation axis to collimator face (mm)."),
    ]

    keys = ("n_views", "arc_deg", "heads", "start_deg", "radius_mm")
    return lambda f: apply_options(bundle("orbit", dict, keys)(f), opts)


def acquisition_options(command: str, *, orbit_defaults: bool) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The orbit, counts and ``--grid-oversample`` (one parameter ``acquire``, :class:`AcquisitionOptions`), ``--quiet``
    and ``--overwrite`` of the commands that acquire projections (``project``, ``acquisition``)."""
    return lambda f: apply_options(
        bundle("acquire", AcquisitionOptions, ("orbit", "counts", "oversample"))(f),
        [_orbit_options(orbit_defaults), _counts_options, overwrite_option, _oversample_option(command)],
    )


def _counts_options(f: Callable[..., Any]) -> Callable[..., Any]:
    opts = [
        optional(
            "--counts-heart",
            Counts(),
            "Expected primary photopeak counts from the heart, all views (the paper: "
            "1M, 0.5M, 0.1M; suffixes k and M allowed).",
        ),
        optional("--counts-total", Counts(), "Expected photopeak counts (primary + scatter), summed over all views."),
        click.option("--noise-free", is_flag=True, help="Write the expected counts (no Poisson noise)."),
        optional(
            "--seed",
            Seed(),
            "Seed of the Poisson noise: an integer, or any text (hashed to an integer, so "
            "workflows can write '2006-1M-config1'); default: a fresh one. Recorded in the sidecar.",
        ),
        renamed(
            "--scatter",
            click.option(
                "--scatter-model",
                "scatter",
                is_flag=True,
                help="Add photopeak scatter and a lower scatter window (120 keV, 5%).",
            ),
        ),
        setting("--scatter-fraction", click.FloatRange(min=0), 0.3, "Photopeak scatter over primary counts."),
        setting(
            "--scatter-fwhm-mm",
            click.FloatRange(min=0, min_open=True),
            70.0,
            "FWHM of the scatter blur in the detector plane (mm).",
        ),
        click.option(
            "--upper-window",
            is_flag=True,
            help="With --scatter-model, also an upper window (155-161 keV) for triple-window correction.",
        ),
        setting(
            "--upper-to-lower",
            click.FloatRange(min=0),
            0.0,
            "Scatter spectrum height in the upper window relative to the lower one.",
        ),
    ]
    keys = (
        "counts_heart",
        "counts_total",
        "noise_free",
        "seed",
        "scatter",
        "scatter_fraction",
        "scatter_fwhm_mm",
        "upper_window",
        "upper_to_lower",
    )
    return apply_options(bundle("counts", _counts, keys)(f), [*opts, quiet_option])


@dataclass(frozen=True)
class AcquisitionOptions:
    """How ``project`` and ``acquisition`` acquire: the orbit (keyword arguments of the geometry),
    the counts and the forward model's oversampling (parameter ``acquire``)."""

    orbit: dict[str, Any]
    counts: CountSettings
    oversample: int

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.simulate.acquire.acquire_phantom` and
        :func:`gcomreg.simulate.acquire.acquire_images`: the orbit, the counts (noise and scatter too)
        and the oversampling."""
        from gcomreg.simulate.acquire import Orbit

        return {"orbit": Orbit(**self.orbit), "counts": self.counts, "oversample": self.oversample}


def _counts(
    *,
    counts_heart: float | None,
    counts_total: float | None,
    noise_free: bool,
    seed: int | None,
    scatter: bool,
    scatter_fraction: float,
    scatter_fwhm_mm: float,
    upper_window: bool,
    upper_to_lower: float,
) -> CountSettings:
    from gcomreg.simulate.acquire import CountSettings  # imported when the command runs: start-up time

    check_counts(counts_heart, counts_total)
    model = _scatter_model(scatter, scatter_fraction, scatter_fwhm_mm, upper_window, upper_to_lower)
    return CountSettings(
        counts_heart=counts_heart, counts_total=counts_total, scatter=model, noise=not noise_free, seed=seed
    )


def _scatter_model(scatter: bool, fraction: float, fwhm: float, upper: bool, ratio: float) -> ScatterModel | None:
    from gcomreg.simulate.acquisition import LOWER_SCATTER_WINDOW, UPPER_SCATTER_WINDOW, ScatterModel

    if not scatter:
        if upper:
            raise click.UsageError("--upper-window needs --scatter-model")
        return None
    return ScatterModel(
        fraction=fraction,
        kernel_fwhm_mm=fwhm,
        lower=LOWER_SCATTER_WINDOW,
        upper=UPPER_SCATTER_WINDOW if upper else None,
        upper_to_lower=ratio,
    )


def check_counts(counts_heart: float | None, counts_total: float | None) -> None:
    if counts_heart is not None and counts_total is not None:
        raise click.UsageError("give --counts-heart or --counts-total, not both")


# --------------------------------------------------------------------------- inputs
def mu_option(*, required: bool, pose: str) -> Callable[[F], F]:
    """``--mu MU`` (parameter ``mu_path``): the μ-map of the projections; ``pose`` completes the help
    text (which pose the map is in, or what it enables)."""
    return click.option(
        "--mu",
        "mu_path",
        required=required,
        type=FILE,
        help=f"μ-map in cm⁻¹ at 140 keV (any image format gcomreg reads) on the projections' image grid; {pose}.",
    )


# --------------------------------------------------------------------------- the vocabulary
@dataclass(frozen=True)
class Term:
    """What one option name means, the same in every command that takes it.

    ``kind``: the value's type (``flag``, ``int``, ``float``, ``text``, ``path``, ``choice``, or a
    gcomreg type: ``counts``, ``seed``, ``sigmas``; ``float×3`` for three numbers); ``metavar``:
    what ``--help`` shows after the name (``None`` for flags and choices); ``dest``: the name of the
    parameter the command (and a workflow step's ``args``) receives; ``meaning``: one line, with the
    unit; ``choices``: the choices a command may offer (each command offers some of them).
    tests/cli/test_vocabulary.py checks every option of every command against this table."""

    kind: str
    metavar: str | None
    dest: str
    meaning: str
    choices: tuple[str, ...] = ()


#: Every option name of the CLI (old spellings aside: :class:`OldSpelling`). A new option takes
#: a name here, or a new entry; one name never means two things.
VOCABULARY: dict[str, Term] = {
    # ---- inputs and outputs
    "--output": Term("path", "PATH", "output", "The command's main output: a file or a folder, as the command says."),
    "--quiet": Term("flag", None, "quiet", "No summary, table or progress display."),
    "--threads": Term("int", "INTEGER RANGE", "threads", "Threads of this one process."),
    "--overwrite": Term("flag", None, "overwrite", "DICOM output may replace DICOM files gcomreg did not write."),
    "--format": Term("choice", None, "image_format", "Image output format.", ("nifti", "dicom")),
    "--like": Term("path", "PATH", "like", "DICOM whose patient, study and frame of reference the output carries."),
    "--mu": Term("path", "FILE", "mu_path", "μ-map, cm⁻¹ at 140 keV, on the projections' image grid."),
    "--mu-motion": Term(
        "text", "MOTION.json[#k]", "mu_motion_spec", "Motion (a motion file's frame) that moves the μ-map."
    ),
    "--fov": Term("text", "REF_MASK[,MOV_MASK]", "fov", "Field-of-view masks of the reference and moving images."),
    "--reference": Term("path", "PATH", "reference", "The reference image (its grid, its pose)."),
    "--reference-image": Term("path", "FILE", "reference_image", "An image to estimate against (the reference pose)."),
    "--reference-frame": Term("text", "INDEX|late-mean|max-uptake", "frame_reference", "A series' reference frame."),
    "--reference-out": Term("path", "FILE", "reference_out", "Write the reference image used."),
    "--moving": Term("path", "PATH", "moving", "The moving DICOM series of a registration."),
    "--motion": Term("path", "PATH", "motion_file", "A motion file (gcomreg-motion/1)."),
    "--states": Term("path", "FILE", "states_path", "A motion file whose frames are the motion states."),
    "--states-from": Term("path", "FILE", "states_path", "A motion file whose frames replace the schedule's states."),
    "--schedule": Term("path", "FILE", "schedule_path", "A schedule file (gcomreg-schedule/1)."),
    "--schedule-out": Term("path", "FILE", "schedule_out", "Write a schedule file (gcomreg-schedule/1)."),
    "--tracker-out": Term("path", "FILE", "tracker_out", "Write the tracker-like motion file."),
    "--itk-out": Term("path", "PATH", "itk_out", "Write an ITK text transform (.tfm)."),
    "--elastix-out": Term("path", "PATH", "elastix_out", "Write an elastix TransformParameters file."),
    "--ants-out": Term("path", "PATH", "ants_out", "Write an ITK MATLAB transform (.mat) for ANTs."),
    "--confounds-out": Term("path", "FILE", "confounds_out", "Write the confounds table (.tsv)."),
    "--plot-out": Term("path", "FILE", "plot_out", "Write the motion traces (.png)."),
    "--corrected-out": Term("path", "PATH", "corrected_out", "Write every frame moved back, as a series."),
    "--recon-dir": Term("path", "DIRECTORY", "recon_dir", "Keep the last round's reconstructions in this folder."),
    "--heart": Term("path", "FILE", "heart_path", "The heart's part of the activity."),
    "--csv": Term("path", "PATH", "csv_path", "Also write the table as CSV."),
    "--json": Term("path", "PATH", "json_path", "Also write the table as JSON."),
    "--md": Term("path", "PATH", "md_path", "Also write the table as Markdown."),
    "--segments-csv": Term("path", "PATH", "segments_csv", "Also write the 17 segment means as CSV."),
    "--subjects": Term("path", "FILE", "subjects", "CSV of subjects, one run each."),
    "--truth": Term("path", "PATH", "truth", "Motion file of the true motion."),
    "--object": Term("path", "PATH", "object_image", "Image whose bright voxels are the object."),
    "--mask": Term("path", "PATH", "mask", "Image whose voxels > 0 are compared."),
    "--lv-mask": Term("path", "PATH", "lv_mask", "Myocardium mask (or label image)."),
    "--lv-label": Term("text", "TEXT", "lv_label", "The myocardium's label in --lv-mask."),
    "--modality": Term("choice", None, "modality", "DICOM image output modality.", ("NM", "PT")),
    "--series-description": Term("text", "TEXT", "series_description", "Series Description of DICOM output."),
    # ---- phantoms and acquisitions
    "--size": Term("int", "INTEGER RANGE", "size", "Grid of N×N×N voxels."),
    "--voxel-mm": Term("float", "FLOAT RANGE", "voxel_mm", "Voxel (and bin) size, mm."),
    "--cardiac-phase": Term("choice", None, "cardiac_state", "Cardiac phase of the gated phantom.", ("ed", "es")),
    "--voxel-subsamples": Term("int", "INTEGER RANGE", "supersample", "Sub-samples per axis in each voxel."),
    "--grid-oversample": Term(
        "int", "INTEGER RANGE", "oversample", "Simulation grid K times finer than the image grid."
    ),
    "--axial-fov-mm": Term("float", "FLOAT RANGE", "axial_fov_mm", "Axial field of view, mm."),
    "--transaxial-fov-mm": Term("float", "FLOAT RANGE", "transaxial_fov_mm", "Transaxial field of view, mm."),
    "--position": Term("int", "INTEGER RANGE", "position", "The paper's K-th pose of the phantom."),
    "--rotate-deg": Term("float×3", "RX RY RZ", "rotate_deg", "Euler angles of a motion, deg."),
    "--translate-mm": Term("float×3", "TX TY TZ", "translate_mm", "Translation of a motion, mm."),
    "--center-mm": Term("float×3", "CX CY CZ", "center_mm", "Centre of a rotation, world mm."),
    "--views": Term("int", "INTEGER RANGE", "n_views", "Views per detector head."),
    "--arc-deg": Term("float", "FLOAT RANGE", "arc_deg", "Arc per detector head, deg."),
    "--heads": Term("int", "INTEGER RANGE", "heads", "Detector heads."),
    "--start-deg": Term("float", "FLOAT", "start_deg", "Gantry angle of the first view, deg."),
    "--radius-mm": Term("float", "FLOAT RANGE", "radius_mm", "Radius of rotation, mm."),
    "--counts-heart": Term("counts", "COUNTS", "counts_heart", "Expected primary counts from the heart."),
    "--counts-total": Term("counts", "COUNTS", "counts_total", "Expected counts of the whole acquisition."),
    "--noise-free": Term("flag", None, "noise_free", "The expectation, no Poisson noise."),
    "--seed": Term("seed", "SEED", "seed", "Seed of the Poisson noise."),
    "--motion-seed": Term("seed", "SEED", "motion_seed", "Seed of the simulated head motion."),
    "--no-motion": Term("flag", None, "no_motion", "Every frame at the reference pose."),
    "--fwhm-mm": Term("float", "FLOAT RANGE", "fwhm", "Resolution FWHM, mm."),
    "--scatter-model": Term("flag", None, "scatter", "Simulate scatter: photopeak scatter and a lower window."),
    "--scatter-fraction": Term("float", "FLOAT RANGE", "scatter_fraction", "Photopeak scatter over primary counts."),
    "--scatter-fwhm-mm": Term("float", "FLOAT RANGE", "scatter_fwhm_mm", "FWHM of the simulated scatter blur, mm."),
    "--upper-window": Term("flag", None, "upper_window", "Simulate an upper scatter window too."),
    "--upper-to-lower": Term("float", "FLOAT RANGE", "upper_to_lower", "Scatter height, upper over lower window."),
    "--schedule-kind": Term(
        "choice", None, "schedule_kind", "How the motion states follow in time.", ("alternating", "periodic", "step")
    ),
    "--step-at-views": Term("text", "K1[,K2...]", "step_at_text", "Time steps at which a step schedule moves."),
    "--period-steps": Term("int", "INTEGER RANGE", "period_steps", "Time steps per state of a periodic schedule."),
    "--tracker-jitter": Term(
        "float×2", "DEG MM", "tracker_jitter", "Tracker error SD: rotation (deg), translation (mm)."
    ),
    # ---- reconstruction
    "--iterations": Term("int", "INTEGER RANGE", "iterations", "OSEM iterations."),
    "--subsets": Term("int", "INTEGER RANGE", "subsets", "OSEM subsets."),
    "--no-ac": Term("flag", None, "no_ac", "No attenuation correction."),
    "--no-resolution-model": Term("flag", None, "no_resolution_model", "No collimator response in the forward model."),
    "--scatter-correction": Term("choice", None, "scatter", "Scatter correction from energy windows.", SCATTER_METHODS),
    "--dew-k": Term("float", "FLOAT RANGE", "dew_k", "DEW factor k (scatter = k · lower-window counts)."),
    "--postfilter-fwhm-mm": Term("float", "FLOAT RANGE", "postfilter_mm", "Gaussian post-filter FWHM, mm."),
    "--save-every": Term("int", "INTEGER RANGE", "save_every", "Also save every K-th iteration."),
    "--interp": Term("choice", None, "interp", "Interpolation that moves an image.", ("gaussian", "linear", "cubic")),
    "--gaussian-sigma-vox": Term(
        "float", "FLOAT RANGE", "gaussian_sigma", "Sigma of the Gaussian interpolation, voxels."
    ),
    # ---- estimation
    "--method": Term("choice", None, "method", "Motion estimator.", ("gcom", "pa")),
    "--refine": Term("flag", None, "refine", "Refine the estimate by minimising the RMSD."),
    "--no-refine": Term("flag", None, "refine", "Do not refine the estimate."),
    "--refine-sigma-vox": Term("float", "FLOAT RANGE", "refine_sigma", "Presmoothing sigma of the refinement, voxels."),
    "--powers": Term("int", "INTEGER RANGE", "powers", "Number N of GCOM power functions."),
    "--sigmas-vox": Term("sigmas", "SIGMAS", "sigmas", "GCOM presmoothing sigmas, voxels."),
    "--points": Term("choice", None, "points", "Which GCOM points the fit uses.", ("best3", "all")),
    "--late-start-s": Term("float", "FLOAT RANGE", "late_start_s", "Start of the late frames, s."),
    "--start-s": Term("float", "FLOAT RANGE", "start_s", "Frames starting before this time are not estimated, s."),
    "--min-counts": Term("float", "FLOAT RANGE", "min_counts", "Frames with fewer counts are not estimated."),
    "--min-similarity": Term("float", "FLOAT RANGE", "min_similarity", "Reject estimates less similar than this."),
    "--exclude-frames": Term("text", "K1,K2,...", "exclude_frames", "Frames left out of the estimation."),
    "--min-step-mm": Term("float", "FLOAT RANGE", "min_step_mm", "Smallest step detected, mm."),
    "--min-segment-steps": Term("int", "INTEGER RANGE", "min_segment", "Shortest segment detected, time steps."),
    "--rounds": Term("int", "INTEGER RANGE", "rounds", "At most this many rounds of estimate ⇄ reconstruct."),
    "--start": Term("choice", None, "start", "First motion of realign.", ("identity", "nac")),
    "--tol-deg": Term("float", "FLOAT RANGE", "tol_deg", "Convergence: rotation change, deg."),
    "--tol-mm": Term("float", "FLOAT RANGE", "tol_mm", "Convergence: mean voxel displacement, mm."),
    # ---- sums, comparisons, figures, motion files
    "--no-compensation": Term("flag", None, "no_compensation", "Sum the frames as they are."),
    "--weighting": Term("choice", None, "weighting", "How the frames are weighted.", ("auto", "duration", "none")),
    "--frame": Term("int", "INTEGER RANGE", "frame", "Only frame K (from 0) of a motion file."),
    "--threshold": Term("float", "FLOAT RANGE", "threshold", "Object voxels: this fraction of the maximum or more."),
    "--title": Term("text", "TEXT", "title", "Title of the table or figure."),
    "--titles": Term("text", "TEXT", "titles", "Panel titles, comma-separated."),
    "--plane": Term("choice", None, "plane", "Slice plane.", ("transaxial", "coronal", "sagittal", "orthogonal")),
    "--cardiac": Term("flag", None, "cardiac", "The cardiac standard views."),
    "--at": Term("float×3", "X Y Z | heart", "at_mm", "World point the slices go through, mm (or 'heart')."),
    "--at-heart": Term("flag", None, "at_heart", "Internal: '--at heart' (hidden)."),
    "--scale": Term("choice", None, "scale", "Colour scale of the panels.", ("auto", "shared", "each", "total")),
    "--sa-slices": Term("int", "INTEGER RANGE", "sa_slices", "Short-axis slices."),
    "--la-slices": Term("int", "INTEGER RANGE", "la_slices", "Slices of each long-axis view."),
    "--vmax": Term("float", "FLOAT", "vmax", "Top of the colour scale, image units."),
    "--cmap": Term("text", "TEXT", "cmap", "matplotlib colour map."),
    "--dpi": Term("int", "INTEGER RANGE", "dpi", "Figure resolution, dots per inch."),
    "--normalize": Term("choice", None, "normalize", "Polar-map scale.", ("max", "none")),
    "--apex-dir": Term("float×3", "FLOAT...", "apex_dir", "Long-axis direction towards the apex (world RAS)."),
    "--per-image-axis": Term("flag", None, "per_image_axis", "Find the LV axis in every image."),
    # ---- workflows
    "--set": Term("text", "KEY=VALUE", "settings", "Set a workflow variable."),
    "--jobs": Term("int", "INTEGER RANGE", "jobs", "Steps at once (worker processes)."),
    "--force": Term("flag", None, "force", "Run every step, up to date or not."),
    "--dry-run": Term("flag", None, "dry_run", "Print the plan, run nothing."),
    "--scheduler": Term("text", "ADDRESS", "scheduler", "Dask scheduler address."),
    "--step-timeout": Term("text", "SECONDS", "step_timeout", "Time limit of a step (90, 90s, 10m, 2h)."),
}

#: The short options, each the short form of one long option everywhere.
SHORT_OPTIONS: dict[str, str] = {"-o": "--output", "-q": "--quiet", "-j": "--jobs"}

#: Hidden options that are not old spellings (what they do is internal).
INTERNAL_OPTIONS = frozenset({"--at-heart"})
