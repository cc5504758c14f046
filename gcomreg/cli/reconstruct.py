"""``gcomreg reconstruct`` and ``gcomreg recon-mc``: OSEM, and OSEM modelling known motion."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import out_console, progress_bar
from gcomreg.errors import FileFormatError, GeometryError, InputError
from gcomreg.io.atomic import full_suffix, output_transaction

if TYPE_CHECKING:
    import numpy as np

    from gcomreg.geometry import AcquisitionGeometry, ProjectionData
    from gcomreg.io.motionfile import MotionSet
    from gcomreg.recon.osem import OsemSettings, Reconstruction
    from gcomreg.schedule import MotionSchedule


def _osem_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Options of ``reconstruct`` and ``recon-mc``: the output, the μ-map and the shared blocks."""
    return options.apply_options(
        fn,
        [
            options.output_option(
                "Output image on the acquisition's image grid: .nii/.nii.gz, .hv (STIR Interfile), or .dcm / "
                "a folder for DICOM NM."
            ),
            options.mu_option(required=False, pose="enables attenuation correction"),
            options.recon_options(),
            options.renamed(
                "--postfilter",
                options.setting(
                    "--postfilter-fwhm-mm",
                    click.FloatRange(min=0),
                    0.0,
                    "Gaussian post-filter FWHM in mm (0: none).",
                    name="postfilter_mm",
                ),
            ),
            click.option(
                "--save-every",
                type=click.IntRange(min=1),
                default=None,
                help="Also save every K-th iteration as OUTPUT_iterNNN.nii.gz (post-filtered).",
            ),
            options.threads_option,
            options.quiet_option,
            options.image_output_options,
        ],
    )


def iteration_path(output: Path, iteration: int) -> Path:
    """``out.nii.gz`` → ``out_iter004.nii.gz``: where ``--save-every`` writes iteration 4."""
    suffix = full_suffix(output)
    stem = output.name[: len(output.name) - len(suffix)]
    return output.with_name(f"{stem}_iter{iteration:03d}{suffix}")


def states_from(ms: MotionSet, schedule: MotionSchedule, *, source: Path) -> MotionSchedule:
    """``schedule`` with its state motions taken from a motion file's frames, matched to the
    schedule's state names by the rule of :func:`gcomreg.io.motionfile.match_motions`: by name
    (the tracker and ``estimate-projections`` files name the states), else in order —
    ``n_states`` frames one for one, or ``n_states − 1`` (what ``gcomreg estimate REF MOV1 … MOVk``
    writes: state 1 is the motion file's reference pose, the identity, and the reconstruction's pose).
    """
    from gcomreg.io.motionfile import match_motions

    try:
        motions = match_motions(list(schedule.names), ms, motion_file=source)
    except FileFormatError as exc:
        raise InputError(
            f"{source}: {len(ms.frames)} motion frames for the schedule's {schedule.n_states} states (give "
            f"{schedule.n_states} frames, or {schedule.n_states - 1} with state 1 as the reference; {exc})"
        ) from exc
    return schedule.with_states(tuple(motions))


def _check_output(output: Path, image_out: options.ImageOutput) -> None:
    """The output (and the ``--save-every`` files beside it) can be written: checked before
    the reconstruction, which then writes them all or none (:func:`output_transaction`)."""
    from gcomreg.io.images import check_output

    s = str(output).lower()
    if image_out.image_format is None and not (s.endswith((".nii", ".nii.gz", ".dcm", ".hv")) or not Path(s).suffix):
        raise InputError(
            f"{output}: the output image must be .nii, .nii.gz, .hv (STIR Interfile), .dcm or a folder (DICOM)"
        )
    check_output(output, image_format=image_out.image_format, overwrite=image_out.overwrite)


def _saver(output: Path, every: int | None, geometry: AcquisitionGeometry) -> Callable[[int, np.ndarray], None] | None:
    from gcomreg.fov import acquisition_fov
    from gcomreg.io.images import write_image
    from gcomreg.volume import Volume

    if every is None:
        return None
    affine, fov = geometry.image_affine(), acquisition_fov(geometry)

    def save(iteration: int, image: np.ndarray) -> None:
        if iteration % every == 0:
            write_image(iteration_path(output, iteration), Volume(image, affine, fov))

    return save


def _summary(rec: Reconstruction, output: Path) -> str:
    parts = [
        f"{rec.iterations} iterations x {len(rec.subsets)} subsets",
        "AC" if rec.attenuation_correction else "no AC",
        "RR" if rec.resolution_model else "no RR",
    ]
    if rec.scatter != "none":
        parts.append(f"{rec.scatter.upper()} scatter")
    if rec.motion_states:
        parts.append(f"{rec.motion_states} motion states ({rec.interp} interpolation)")
    if rec.postfilter_fwhm_mm:
        parts.append(f"post-filter {rec.postfilter_fwhm_mm:g} mm")
    shape = "x".join(str(n) for n in rec.image.shape)
    return f"{output}: {shape} image, {', '.join(parts)}; {rec.seconds:.1f} s"


def _run_osem(
    projections: Path,
    solver: Callable[[ProjectionData], Callable[..., Reconstruction]],
    *,
    mu_motion_spec: str | None = None,
    output: Path,
    mu_path: Path | None,
    osem: OsemSettings,
    attenuation_correction: bool,
    postfilter_mm: float,
    save_every: int | None,
    threads: int | None,
    quiet: bool,
    image_out: options.ImageOutput,
) -> None:
    """The body both commands share: read, ``solver(data)(osem=…)``, write all or nothing, summary."""
    from gcomreg.io.images import read_mu_map, read_projection_file, write_image

    data = read_projection_file(projections)
    solve = solver(data)
    mu = read_mu_map(mu_path, data.geometry).data if mu_path is not None and attenuation_correction else None
    with output_transaction(), progress_bar(enabled=not quiet) as bar:
        try:
            rec = solve(
                mu_map_cm=mu,
                osem=dataclasses.replace(osem, postfilter_fwhm_mm=postfilter_mm),
                progress=bar,
                callback=_saver(output, save_every, data.geometry),
                threads=threads,
            )
        except GeometryError as exc:
            raise InputError(f"{projections}: {exc}") from exc
        write_image(output, rec.volume, **image_out.write_options())
    if not quiet:
        moved = f"; μ-map moved by {mu_motion_spec}" if mu_motion_spec is not None and mu is not None else ""
        out_console().print(_summary(rec, output) + moved, markup=False)


@click.command(
    "reconstruct",
    short_help="OSEM reconstruction with attenuation, resolution and scatter modelling.",
)
@click.argument("projections", type=options.PATH)
@click.option(
    "--mu-motion",
    "mu_motion_spec",
    metavar="MOTION.json[#k]",
    help="The --mu map is in the reference pose: move it into this acquisition's pose by this motion "
    "(frame k of a motion file, from 0 [default: its only frame]; reference → this acquisition).",
)
@_osem_options
def reconstruct_cmd(projections: Path, mu_motion_spec: str | None, **common: Any) -> None:
    """Reconstruct PROJECTIONS (NIfTI + JSON sidecar, or NM TOMO DICOM) with OSEM into an image.

    Attenuation correction needs --mu (cm⁻¹, on the acquisition's image grid). With one
    μ-map for several poses (one CT), --mu-motion moves it from the reference pose into this
    acquisition's pose: the moved μ-map at y is μ(M⁻¹·y), trilinear. The output carries the
    image grid's affine (voxel → world mm, RAS+).

    \b
    Examples:
      gcomreg reconstruct proj.nii.gz --mu mu.nii.gz -o recon.nii.gz
      gcomreg reconstruct proj.nii.gz --mu mu.nii.gz --scatter-correction tew --postfilter-fwhm-mm 8 -o recon.nii.gz
      gcomreg reconstruct proj.nii.gz --no-resolution-model --iterations 10 --subsets 1 -o mlem.nii.gz
      gcomreg reconstruct proj2.nii.gz --mu mu1.nii.gz --mu-motion motion.json#0 -o recon2.nii.gz
    """
    from gcomreg.io.motionfile import read_motion_frame
    from gcomreg.recon.osem import reconstruct

    _check_output(common["output"], common["image_out"])
    if mu_motion_spec is not None and common["mu_path"] is None:
        raise click.UsageError("--mu-motion moves the --mu map: give --mu too")
    mu_motion = read_motion_frame(mu_motion_spec) if mu_motion_spec is not None else None

    def solver(data: ProjectionData) -> Callable[..., Reconstruction]:
        return functools.partial(reconstruct, data, mu_motion=mu_motion)

    _run_osem(projections, solver, mu_motion_spec=mu_motion_spec, **common)


@click.command("recon-mc", short_help="OSEM that models known rigid motion per view (motion compensation).")
@click.argument("projections", type=options.PATH)
@options.renamed(
    "--motion",
    options.path_option(
        "--schedule",
        "Motion schedule (JSON, gcomreg-schedule/1): states and per-view weights.",
        name="schedule_path",
        kind=options.FILE,
        required=True,
    ),
)
@options.path_option(
    "--states-from",
    "Motion file (gcomreg-motion/1) whose frames replace the schedule's states, in order "
    "(with one frame fewer, state 1 is the motion file's reference).",
    name="states_path",
    kind=options.FILE,
)
@options.setting(
    "--interp",
    click.Choice(["gaussian", "linear"]),
    "gaussian",
    "Interpolation that moves the image: 3-D Gaussian (paper ref. [20]) or trilinear.",
)
@_osem_options
def recon_mc_cmd(projections: Path, schedule_path: Path, states_path: Path | None, interp: str, **common: Any) -> None:
    """Reconstruct motion-present PROJECTIONS in the reference pose, modelling the motion.

    The forward model of view θ is Σ_s w_θs H_θ(μ_s) M_s x with the schedule's states M_s
    (reference point → state point, world mm RAS+) and weights w_θs. --states-from takes the
    states from a motion file (e.g. from 'gcomreg estimate') and keeps the schedule's timing;
    a file with one frame fewer than the schedule has states leaves state 1 as the reference.
    --mu is the μ-map in the reference pose.

    \b
    Examples:
      gcomreg recon-mc mixed.nii.gz --schedule schedule.json --mu mu.nii.gz -o mc.nii.gz
      gcomreg recon-mc mixed.nii.gz --schedule schedule.json --states-from motion.json -o mc.nii.gz
    """
    from gcomreg.io.motionfile import read_motion_file
    from gcomreg.io.projections import read_schedule
    from gcomreg.recon.osem import reconstruct_motion

    _check_output(common["output"], common["image_out"])

    def solver(data: ProjectionData) -> Callable[..., Reconstruction]:
        schedule = read_schedule(schedule_path)
        if schedule.n_views != data.geometry.n_views:
            raise InputError(
                f"{schedule_path}: the schedule has {schedule.n_views} views but {projections} has "
                f"{data.geometry.n_views}"
            )
        if states_path is not None:
            schedule = states_from(read_motion_file(states_path), schedule, source=states_path)
        return functools.partial(reconstruct_motion, data, schedule, interp=interp)

    _run_osem(projections, solver, **common)
