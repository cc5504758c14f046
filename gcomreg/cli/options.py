"""The options several commands share, each declared once with one help text (rio's ``options.py``).

A command module imports this module (``from gcomreg.cli import options``) and takes an option by
decorating itself with it; the parameter names below are what the command's function receives (and
what a workflow step names in ``args:``). Blocks of options arrive as the core's own settings object
(:class:`gcomreg.recon.OsemSettings`, :class:`gcomreg.estimate.EstimationSettings`), built here from
the options and passed on as it is; single options are declared with the
factories :func:`output_option`, :func:`path_option` (types :data:`PATH`, :data:`FILE`,
:data:`FOLDER`) and :func:`setting` (a number or a choice whose default ``--help`` shows)::

    @click.command()
    @options.output_option("Output image.")
    @options.recon_options()
    @options.setting("--postfilter", click.FloatRange(min=0), 0.0, "FWHM in mm.", name="postfilter_mm")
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
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import click

from gcomreg.cli.defaults import DEW_K_DEFAULT, SCATTER_METHODS
from gcomreg.io.atomic import output_transaction

if TYPE_CHECKING:
    from gcomreg.estimate import EstimationSettings

__all__ = [
    "FILE",
    "FOLDER",
    "PATH",
    "ImageOutput",
    "PhantomGrid",
    "all_or_nothing",
    "apply_options",
    "bundle",
    "estimation_options",
    "format_option",
    "fov_masks",
    "fov_option",
    "image_output_options",
    "image_write_options",
    "keyword_arguments",
    "mu_option",
    "output_option",
    "overwrite_option",
    "parse_sigmas",
    "path_option",
    "phantom_grid_options",
    "quiet_option",
    "recon_options",
    "setting",
    "threads_option",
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


def output_option(help: str, *, name: str = "output", kind: click.Path = PATH) -> Callable[[F], F]:
    """``-o/--output`` (required): the command's main output, a ``kind`` path, as parameter ``name``."""
    return click.option("-o", "--output", name, required=True, type=kind, help=help)


def path_option(
    decl: str, help: str, *, name: str | None = None, kind: click.Path = PATH, **extra: Any
) -> Callable[[F], F]:
    """An option naming a file or folder (a ``kind`` path; ``None`` when not given), as parameter
    ``name`` where it is not the option's; ``extra``: further :func:`click.option` settings."""
    decls = (decl,) if name is None else (decl, name)
    return click.option(*decls, type=kind, help=help, **extra)


def setting(decl: str, kind: click.ParamType, default: Any, help: str, *, name: str | None = None) -> Callable[[F], F]:
    """An option taking a number or a choice, whose default ``--help`` shows:
    ``setting("--rounds", click.IntRange(min=1), 6, "Rounds.")`` is ``click.option("--rounds",
    type=click.IntRange(min=1), default=6, show_default=True, help="Rounds.")``; ``name`` is the
    parameter's name where it is not the option's."""
    decls = (decl,) if name is None else (decl, name)
    return click.option(*decls, type=kind, default=default, show_default=True, help=help)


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
    help="Field-of-view masks (non-zero: measured) for the reference and the moving images; one mask serves "
    "both [default: each image's own field of view: its sidecar or DICOM Reconstruction Diameter, else its "
    "grid box].",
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
    ``--no-resolution-model`` (old spelling ``--no-rr`` still accepted), ``--scatter`` and ``--dew-k``
    (with ``scatter``). The command receives them as one parameter ``osem``, the
    :class:`gcomreg.recon.OsemSettings` they make (without ``scatter``: the settings' own
    ``scatter`` and ``dew_k``), and, with ``ac``, the parameter ``attenuation_correction``
    (``False`` for ``--no-ac``)."""
    opts: list[Callable[[Any], Any]] = [
        setting("--iterations", click.IntRange(min=1), 6, "OSEM iterations."),
        setting("--subsets", click.IntRange(min=1), 10, "OSEM subsets (1 = MLEM); at most the number of views."),
    ]
    if ac:
        opts.append(click.option("--no-ac", is_flag=True, help="No attenuation correction even if --mu is given."))
    opts += [
        click.option(
            "--no-resolution-model",
            "no_resolution_model",
            is_flag=True,
            help="No resolution modelling (the collimator response is not in the forward model).",
        ),
        click.option("--no-rr", "no_rr", is_flag=True, hidden=True, help="Old name of --no-resolution-model."),
    ]
    if scatter:
        opts += [
            setting(
                "--scatter",
                click.Choice(SCATTER_METHODS),
                "none",
                "Scatter estimate added to the forward model: dual (dew) or triple (tew) energy window.",
            ),
            setting(
                "--dew-k", click.FloatRange(min=0), DEW_K_DEFAULT, "DEW factor k: scatter = k · lower-window counts."
            ),
        ]

    def deco(f: F) -> F:
        @functools.wraps(f)
        def wrapper(**kwargs: Any) -> Any:
            from gcomreg.recon import OsemSettings  # imported when the command runs: start-up time

            no_rr = kwargs.pop("no_rr")
            got = {k: kwargs.pop(k, None) for k in _RECON_NAMES}
            block: dict[str, Any] = {}
            if scatter:
                block["scatter"] = got["scatter"] or "none"
                block["dew_k"] = DEW_K_DEFAULT if got["dew_k"] is None else got["dew_k"]
            osem = OsemSettings(
                iterations=got["iterations"],
                subsets=got["subsets"],
                resolution_model=not (got["no_resolution_model"] or no_rr),
                **block,
            )
            if ac:
                kwargs["attenuation_correction"] = not got["no_ac"]
            return f(osem=osem, **kwargs)

        return apply_options(wrapper, opts)  # type: ignore[return-value]

    return deco


# --------------------------------------------------------------------------- phantoms
@dataclass(frozen=True)
class PhantomGrid:
    """``--size``, ``--voxel-mm``, ``--state``, ``--supersample``, ``--axial-fov-mm`` and
    ``--transaxial-fov-mm``, as the command's parameter ``grid``."""

    size: int
    voxel_mm: float | None
    cardiac_state: Literal["ed", "es"] | None
    supersample: int
    axial_fov_mm: float | None = None
    transaxial_fov_mm: float | None = None

    def check(self, phantom: str) -> None:
        """Only the gated phantom has a cardiac state (a usage error otherwise)."""
        if self.cardiac_state is not None and phantom != "gated":
            raise click.UsageError(f"--state applies to the gated phantom only, not {phantom}")

    @property
    def bin_mm(self) -> float:
        """Voxel (and bin) size, mm: ``--voxel-mm`` or 400/N."""
        from gcomreg.phantoms import DEFAULT_FOV_MM

        return DEFAULT_FOV_MM / self.size if self.voxel_mm is None else float(self.voxel_mm)

    def measured(self) -> tuple[int, int] | None:
        """``(n_u, n_v)`` of the detector the field of view keeps (``None``: the whole N×N)."""
        if self.axial_fov_mm is None and self.transaxial_fov_mm is None:
            return None
        from gcomreg.simulate import measured_detector

        return measured_detector(
            self.size, self.bin_mm, axial_fov_mm=self.axial_fov_mm, transaxial_fov_mm=self.transaxial_fov_mm
        )

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gcomreg.phantoms.make_phantom` (the grid the field of view
        keeps: ``n_u × n_u × n_v`` voxels of the measured detector)."""
        out = keyword_arguments(self, leave_out=("axial_fov_mm", "transaxial_fov_mm"))
        cut = self.measured()
        if cut is not None:
            out["size"] = (cut[0], cut[0], cut[1])
            out["voxel_mm"] = self.bin_mm
        return out


def phantom_grid_options(f: F) -> F:
    """``--size``, ``--voxel-mm``, ``--state`` and ``--supersample`` of the commands that evaluate a
    phantom, handed to the command as one parameter ``grid`` (:class:`PhantomGrid`)."""
    return apply_options(
        bundle(
            "grid",
            PhantomGrid,
            ("size", "voxel_mm", "cardiac_state", "supersample", "axial_fov_mm", "transaxial_fov_mm"),
        )(f),
        [
            setting("--size", click.IntRange(min=8, max=512), 64, "Grid of N×N×N voxels (and a detector of N×N bins)."),
            click.option(
                "--voxel-mm",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Voxel (and bin) size in mm [default: 400/N, a 400 mm field of view].",
            ),
            click.option(
                "--state",
                "cardiac_state",
                type=click.Choice(["ed", "es"]),
                default=None,
                help="Cardiac state of the gated phantom [default: ed].",
            ),
            setting(
                "--supersample",
                click.IntRange(min=1, max=6),
                3,
                "Sub-samples per axis and voxel (partial volume at edges).",
            ),
            click.option(
                "--axial-fov-mm",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Axial field of view (mm) smaller than the grid: the camera measures the central rows only; "
                "the body continues beyond the cut [default: the whole grid].",
            ),
            click.option(
                "--transaxial-fov-mm",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Transaxial field of view (mm, detector width) smaller than the grid; the body continues "
                "beyond it [default: the whole grid].",
            ),
        ],
    )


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
    """``--method``, ``--refine/--no-refine`` (default ``refine_default``), ``--refine-sigma``,
    ``--powers`` and ``--sigmas`` (a tuple of voxels) of the commands that estimate motion from
    images, handed to the command as one parameter ``estimation``, the
    :class:`gcomreg.estimate.EstimationSettings` they make (its other fields at their defaults)."""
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
            setting(
                "--refine-sigma",
                click.FloatRange(min=0),
                1.0,
                "Presmoothing (voxels) of both images inside the refinement objective.",
            ),
            setting("--powers", click.IntRange(min=3, max=12), 5, "Number N of GCOM power functions I^1..I^N."),
            setting(
                "--sigmas",
                Sigmas(),
                "0:5.5:0.5",
                "GCOM presmoothing sigmas in voxels: START:STOP:STEP or a comma list.",
            ),
        ],
    )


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
