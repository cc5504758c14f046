"""``gcomreg sum``: move every frame back onto the reference grid and sum (motion compensation)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console
from gcomreg.cli.defaults import GAUSSIAN_SIGMA_VOX
from gcomreg.errors import InputError

if TYPE_CHECKING:
    from gcomreg.io.frames import FrameRef
    from gcomreg.volume import Volume


def load_frames(paths: tuple[Path, ...]) -> tuple[list[FrameRef], list[Volume]]:
    """Every frame of every input, labelled ``path`` (3-D) or ``path#k`` (frame k of a 4-D file)."""
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import read_series

    labels: list[FrameRef] = []
    frames: list[Volume] = []
    for p in paths:
        series = read_series(p)
        labels += FrameRef.of_series(p, len(series))
        frames += series
    return labels, frames


def _with_fov(
    fov: tuple[Path, Path] | None, grid: Volume | None, frames: list[Volume]
) -> tuple[Volume | None, list[Volume]]:
    """``--fov REF_MASK[,MOV_MASK]``: REF_MASK on the sum's grid (the first frame without
    --reference), MOV_MASK on the frames."""
    if fov is None:
        return grid, frames
    if grid is not None:
        return options.fov_masks(fov, grid, frames)
    first, rest = options.fov_masks(fov, frames[0], frames[1:])
    return None, [first, *rest]


@dataclass(frozen=True)
class SumOptions:
    """The options of ``gcomreg sum``, as the command's parameter ``opts``: the motion file, the output
    and how the frames are moved (the same for a series and for separate frames)."""

    motion_file: Path | None
    output: Path
    interp: str
    gaussian_sigma: float
    no_compensation: bool
    reference: Path | None
    fov: tuple[Path, Path] | None
    corrected_out: Path | None
    weighting: str
    threads: int | None
    quiet: bool
    image_out: options.ImageOutput


@click.command(name="sum", short_help="Sum frames after moving them back with their motion.")
@click.argument("frames", nargs=-1, required=True, type=options.PATH)
@options.path_option(
    "--motion", "Motion file (gcomreg-motion/1) with a frame for every input image.", name="motion_file"
)
@options.output_option("Summed image: .nii/.nii.gz, or .dcm / a folder for DICOM NM.")
@options.setting(
    "--interp",
    click.Choice(["gaussian", "linear", "cubic"]),
    "gaussian",
    "Interpolation used to move the frames (gaussian: 3-D Gaussian, the paper's ref. [20]).",
)
@options.renamed(
    "--gaussian-sigma",
    options.setting(
        "--gaussian-sigma-vox",
        click.FloatRange(min=0.05),
        GAUSSIAN_SIGMA_VOX,
        "Sigma (voxels) of the Gaussian interpolation kernel (the default: FWHM = 1 voxel).",
        name="gaussian_sigma",
    ),
)
@click.option("--no-compensation", is_flag=True, help="Sum the frames as they are (the uncompensated sum).")
@options.path_option("--reference", "Image whose grid the sum is on (default: the first frame's grid).")
@options.fov_option
@options.path_option(
    "--corrected-out",
    "A series: also write every frame moved back, as a series with its frame times (4-D NIfTI + BIDS-PET "
    "sidecar, or a DICOM PT folder), for kinetic modelling.",
)
@options.setting(
    "--weighting",
    click.Choice(["auto", "duration", "none"]),
    "auto",
    "duration: the mean Σ d·frame / Σ d (frames in Bq/mL); none: the plain sum; auto: duration when the "
    "frames have times and a concentration or rate unit.",
)
@options.threads_option
@options.quiet_option
@options.image_output_options
@options.bundle("opts", SumOptions, tuple(f.name for f in fields(SumOptions)))
def sum_command(frames: tuple[Path, ...], opts: SumOptions) -> None:
    """Sum FRAMES on the reference grid, each moved back by its motion (paper Figs. 1, 3, 6).

    A 4-D file counts as its frames (path#0, path#1, ...). Each frame is matched to the motion
    file's frame that names it (the motion file's reference gets the identity). Where a frame's
    field of view does not cover a voxel after its move, the sum there is scaled from the frames
    that do (what was not measured is not zero activity).

    \b
    Examples:
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json
      gcomreg sum ref.nii.gz mov.nii.gz --motion motion.json -o summed.nii.gz
      gcomreg sum ref.nii.gz mov.nii.gz --no-compensation -o uncompensated.nii.gz
      gcomreg sum pet.nii.gz --motion motion.json -o pet_sum.nii.gz --corrected-out pet_mc.nii.gz
    """
    if len(frames) == 1 and (opts.corrected_out is not None or opts.weighting != "none"):
        if _sum_series(frames[0], opts):
            return
    elif opts.corrected_out is not None:
        raise click.UsageError("--corrected-out needs one series (a 4-D or dynamic input)")
    elif opts.weighting == "duration":
        raise click.UsageError("--weighting duration needs one series with frame times")
    from gcomreg.compensate.summation import sum_frames
    from gcomreg.io.images import check_output, read_volume, write_image
    from gcomreg.io.motionfile import match_motions, read_motion_file

    if not opts.no_compensation and opts.motion_file is None:
        raise click.UsageError("give --motion FILE, or --no-compensation for a plain sum")
    check_output(opts.output, image_format=opts.image_out.image_format, overwrite=opts.image_out.overwrite)
    labels, vols = load_frames(frames)
    grid = read_volume(opts.reference) if opts.reference is not None else None
    grid, vols = _with_fov(opts.fov, grid, vols)
    motions = None
    if not opts.no_compensation:
        assert opts.motion_file is not None
        motions = match_motions(labels, read_motion_file(opts.motion_file), motion_file=opts.motion_file)
    try:
        res = sum_frames(
            vols,
            motions,
            reference=grid,
            interp=opts.interp,
            gaussian_sigma_vox=opts.gaussian_sigma,
            threads=opts.threads,
        )
    except InputError as exc:
        raise InputError(f"{exc} (frames: {', '.join(map(str, labels))})") from exc
    write_image(opts.output, res.image, **opts.image_out.write_options())
    if not opts.quiet:
        what = f"compensated ({opts.interp})" if res.compensated else "uncompensated"
        err_console().print(
            f"{opts.output}: {what} sum of {len(vols)} frames; total counts {sum(res.counts_moved):.6g} "
            f"({100 * res.count_change:+.2f}% from moving)",
            markup=False,
        )


def _sum_series(path: Path, opts: SumOptions) -> bool:
    """``gcomreg sum SERIES``: a dynamic series moved back frame by frame (and summed, weighted by
    duration). Returns False when the input is not a series this applies to (``auto`` weighting of a
    series without times or with a counts unit and no --corrected-out: the plain sum does it)."""
    from gcomreg.compensate.summation import correct_series
    from gcomreg.io.dynamic import read_dynamic
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import check_output, read_volume, write_image
    from gcomreg.io.motionfile import match_motions, read_motion_file
    from gcomreg.motion import RigidMotion

    if not opts.no_compensation and opts.motion_file is None:
        raise click.UsageError("give --motion FILE, or --no-compensation for a plain sum")
    series = read_dynamic(path)
    kind = series.units_kind
    by_duration = opts.weighting == "duration" or (
        opts.weighting == "auto" and series.times is not None and kind in ("concentration", "rate", "suv")
    )
    if opts.weighting == "auto" and not by_duration and opts.corrected_out is None:
        return False
    if by_duration:
        series.require_times("--weighting duration")
    check_output(opts.output, image_format=opts.image_out.image_format, overwrite=opts.image_out.overwrite)
    if opts.corrected_out is not None:
        check_output(opts.corrected_out, overwrite=opts.image_out.overwrite)
    labels = FrameRef.of_series(path, len(series))
    if opts.no_compensation:
        motions = [RigidMotion.identity() for _ in labels]
    else:
        assert opts.motion_file is not None
        ms = read_motion_file(opts.motion_file)
        motions = match_motions(labels, ms, motion_file=opts.motion_file)
        mt = ms.frame_times()
        if mt is not None and series.times is not None:
            import numpy as np

            if len(mt) == len(series.times) and not (
                np.allclose(mt.start_s, series.times.start_s, atol=1e-3)
                and np.allclose(mt.duration_s, series.times.duration_s, atol=1e-3)
            ):
                raise InputError(
                    f"{opts.motion_file}: its frame times differ from those of {path} "
                    "(a motion file of another series?)"
                )
    grid = read_volume(opts.reference) if opts.reference is not None else None
    grid, volumes = _with_fov(opts.fov, grid, list(series.volumes))
    res = correct_series(
        volumes,
        motions,
        durations_s=series.times.duration_s if by_duration and series.times is not None else None,
        reference=grid,
        interp=opts.interp,
        gaussian_sigma_vox=opts.gaussian_sigma,
        threads=opts.threads,
    )
    write_options = opts.image_out.write_options()
    if series.source == "dicom" and not str(opts.output).lower().endswith((".nii", ".nii.gz")):
        write_options.setdefault("modality", "PT")
    from gcomreg.io.atomic import output_transaction

    with output_transaction():  # the sum and the corrected series land together, or neither
        write_image(opts.output, res.summed, **write_options)
        if opts.corrected_out is not None:
            _write_corrected(opts.corrected_out, series, res, opts)
    if not opts.quiet:
        what = "duration-weighted mean" if res.weighting == "duration" else "sum"
        change = 100 * (sum(res.counts_moved) / max(sum(res.counts_in), 1e-300) - 1)
        how = "compensated" if not opts.no_compensation else "uncompensated"
        err_console().print(
            f"{opts.output}: {how} {what} of {len(series)} frames ({opts.interp}); counts {change:+.2f}% from moving"
            + (f"; corrected series {opts.corrected_out}" if opts.corrected_out is not None else ""),
            markup=False,
        )
    return True


def _write_corrected(path: Path, series: Any, res: Any, opts: SumOptions) -> None:
    """The frames moved back, as a series with the input's times and metadata (and how they were moved)."""
    from gcomreg.io.dynamic import write_dynamic

    meta = dict(series.metadata)
    meta["gcomreg_correction"] = {
        "motion_file": None if opts.motion_file is None else str(opts.motion_file),
        "interpolation": opts.interp,
        "description": "motion-corrected by gcomreg" if not opts.no_compensation else "frames as they were",
    }
    corrected = type(series)(list(res.frames), series.times, meta, series.source, series.path, series.no_times_reason)
    write_dynamic(path, corrected, **{k: v for k, v in opts.image_out.write_options().items() if k != "image_format"})
