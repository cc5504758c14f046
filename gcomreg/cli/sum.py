"""``gcomreg sum``: move every frame back onto the reference grid and sum (motion compensation)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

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
@options.setting(
    "--gaussian-sigma",
    click.FloatRange(min=0.05),
    GAUSSIAN_SIGMA_VOX,
    "Width (voxels) of the Gaussian interpolation kernel.",
)
@click.option("--no-compensation", is_flag=True, help="Sum the frames as they are (the uncompensated sum).")
@options.path_option("--reference", "Image whose grid the sum is on (default: the first frame's grid).")
@options.threads_option
@options.quiet_option
@options.image_output_options
def sum_command(
    frames: tuple[Path, ...],
    motion_file: Path | None,
    output: Path,
    interp: str,
    gaussian_sigma: float,
    no_compensation: bool,
    reference: Path | None,
    threads: int | None,
    quiet: bool,
    image_out: options.ImageOutput,
) -> None:
    """Sum FRAMES on the reference grid, each moved back by its motion (paper Figs. 1, 3, 6).

    A 4-D file counts as its frames (path#0, path#1, ...). Each frame is matched to the motion
    file's frame that names it (the motion file's reference gets the identity).

    \b
    Examples:
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json
      gcomreg sum ref.nii.gz mov.nii.gz --motion motion.json -o summed.nii.gz
      gcomreg sum ref.nii.gz mov.nii.gz --no-compensation -o uncompensated.nii.gz
    """
    from gcomreg.compensate import sum_frames
    from gcomreg.io.images import check_output, read_volume, write_image
    from gcomreg.io.motionfile import match_motions, read_motion_file

    if not no_compensation and motion_file is None:
        raise click.UsageError("give --motion FILE, or --no-compensation for a plain sum")
    check_output(output, image_format=image_out.image_format, overwrite=image_out.overwrite)
    labels, vols = load_frames(frames)
    grid = read_volume(reference) if reference is not None else None
    motions = None
    if not no_compensation:
        assert motion_file is not None
        motions = match_motions(labels, read_motion_file(motion_file), motion_file=motion_file)
    try:
        res = sum_frames(
            vols, motions, reference=grid, interp=interp, gaussian_sigma_vox=gaussian_sigma, threads=threads
        )
    except InputError as exc:
        raise InputError(f"{exc} (frames: {', '.join(map(str, labels))})") from exc
    write_image(output, res.image, **image_out.write_options())
    if not quiet:
        what = f"compensated ({interp})" if res.compensated else "uncompensated"
        err_console().print(
            f"{output}: {what} sum of {len(vols)} frames; total counts {sum(res.counts_moved):.6g} "
            f"({100 * res.count_change:+.2f}% from moving)",
            markup=False,
        )
