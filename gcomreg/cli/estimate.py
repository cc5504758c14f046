"""``gcomreg estimate``: rigid motion of moving images relative to a reference."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console, out_console, progress_bar
from gcomreg.errors import InputError
from gcomreg.io.atomic import check_writable

if TYPE_CHECKING:
    from rich.table import Table

    from gcomreg.estimate import Estimate
    from gcomreg.io.motionfile import MotionRecord
    from gcomreg.volume import Volume


def itk_paths(path: Path, n: int) -> list[Path]:
    """One transform file per moving image: the path itself for one, ``stem_<k>.<suffix>`` for several."""
    if n == 1:
        return [path]
    return [path.with_name(f"{path.stem}_{k}{path.suffix}") for k in range(1, n + 1)]


def _table(estimates: list[tuple[str, Estimate]]) -> Table:
    """One row per moving image; rotations (Euler, deg) and translations (mm) about the
    reference centre of mass."""
    from rich.table import Table

    from gcomreg.io.frames import FrameRef

    t = Table(
        title="Estimated motion (moving relative to reference)",
        title_justify="left",
        caption="angles: Euler Rz·Ry·Rx (deg); translations (mm) about the reference centre of mass; "
        "RMSD: eq. 3 (image units); rel.: RMSD / mean reference voxel",
        caption_justify="left",
    )
    for col in ("moving", "method", "Rx", "Ry", "Rz", "Tx", "Ty", "Tz", "RMSD", "rel.", "s"):
        t.add_column(col, justify="left" if col in ("moving", "method") else "right", no_wrap=True)
    for name, e in estimates:
        v = e.motion.describe(e.center_mm)
        rot = [f"{x:+.2f}" for x in v["rotation_deg"]]  # type: ignore[union-attr]
        tr = [f"{x:+.2f}" for x in v["translation_mm"]]  # type: ignore[union-attr]
        method = e.method
        if e.gcom is not None:
            method += f" σ={e.gcom.sigma_vox:g} n={''.join(map(str, e.gcom.powers))}"
        t.add_row(
            FrameRef.parse(name).display,
            method,
            *rot,
            *tr,
            f"{e.rmsd:.4g}",
            f"{e.relative_rmsd:.3g}",
            f"{e.seconds:.1f}",
        )
    return t


@click.command(short_help="Estimate rigid motion (GCOM points, principal axes, refinement).")
@click.argument("reference", type=options.PATH)
@click.argument("moving", nargs=-1, type=options.PATH)
@options.output_option("Motion file (JSON, gcomreg-motion/1); '-' writes it to stdout.")
@options.estimation_options(refine_default=False)
@options.path_option("--itk-out", "Also write an ITK transform (.tfm); with several moving images, FILE_<k>.tfm.")
@options.path_option(
    "--elastix-out",
    "Also write an elastix TransformParameters file for transformix (EulerTransform on the "
    "reference grid); with several moving images, FILE_<k>.txt.",
)
@options.setting(
    "--points",
    click.Choice(["best3", "all"]),
    "best3",
    "best3: best triple of powers by RMSD; all: least squares on all N points.",
)
@options.setting(
    "--interp", click.Choice(["linear", "cubic"]), "linear", "Interpolation used to move the moving image for the RMSD."
)
@options.threads_option
@options.quiet_option
@options.all_or_nothing("output", "itk_out", "elastix_out")  # checked now, renamed into place together at the end
def estimate(
    reference: Path,
    moving: tuple[Path, ...],
    output: Path,
    estimation: options.EstimationOptions,
    itk_out: Path | None,
    elastix_out: Path | None,
    points: str,
    interp: str,
    threads: int | None,
    quiet: bool,
) -> None:
    """Estimate the motion of each MOVING image relative to REFERENCE.

    A 4-D REFERENCE with no MOVING estimates every frame against frame 0 (the baseline);
    the motion file then has one frame per input frame, frame 0 being the identity.
    Motions map reference points to moving points (world mm, RAS+).

    \b
    Examples:
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json --refine --itk-out mov.tfm
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json --elastix-out tp.txt
        && transformix -in mov.nii.gz -tp tp.txt -out landed/
      gcomreg estimate gates.nii.gz -o - --method pa --quiet | jq '.frames[].translation_mm'
    """
    from gcomreg.cli.records import estimate_record
    from gcomreg.estimate import estimate_motion
    from gcomreg.io.elastix import write_elastix_transform
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import read_series, read_volume
    from gcomreg.io.itk import write_itk_transform
    from gcomreg.io.motionfile import MotionRecord, MotionSet, write_motion_file
    from gcomreg.motion import RigidMotion

    pairs: list[tuple[str, int, Volume]] = []
    records: list[MotionRecord] = []
    if moving:
        ref = read_volume(reference)
        for p in moving:
            frames = read_series(p)
            for frame_ref, vol in zip(FrameRef.of_series(p, len(frames)), frames, strict=True):
                pairs.append((str(frame_ref), len(pairs), vol))
    else:
        frames = read_series(reference)
        if len(frames) < 2:
            raise InputError(f"{reference}: give MOVING images, or a 4-D REFERENCE with two or more frames")
        ref = frames[0]
        records.append(
            MotionRecord(
                motion=RigidMotion.identity(),
                index=0,
                moving=str(FrameRef(str(reference), 0)),
                method="baseline",
                rmsd=0.0,
                relative_rmsd=0.0,
            )
        )
        pairs = [(str(FrameRef(str(reference), k)), k, vol) for k, vol in enumerate(frames) if k > 0]
    results: list[tuple[str, Estimate]] = []
    with progress_bar(enabled=not quiet) as bar:
        for label, index, vol in pairs:
            try:
                est = estimate_motion(
                    ref,
                    vol,
                    **estimation.kwargs(),
                    points=points,
                    interp=interp,
                    threads=threads,
                    progress=bar,
                )
            except InputError as exc:
                raise InputError(f"{label}: {exc}") from exc
            results.append((label, est))
            records.append(estimate_record(est, index=index, moving=label, extra=est.details()))
    ms = MotionSet(frames=records, reference=str(reference))
    write_motion_file(output, ms)  # staged: renamed into place with the transforms, at the end
    if itk_out is not None:
        for path, (_, est) in zip(itk_paths(itk_out, len(results)), results, strict=True):
            check_writable(path)
            write_itk_transform(path, est.motion)
    if elastix_out is not None:
        for path, (_, est) in zip(itk_paths(elastix_out, len(results)), results, strict=True):
            check_writable(path)
            write_elastix_transform(path, est.motion, ref)
    if not quiet:
        console = err_console() if str(output) == "-" else out_console()
        console.print(_table(results))
