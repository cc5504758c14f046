"""``gcomreg motion``: motion algebra on motion files (invert, compose) and export to other tools.

All arithmetic goes through :class:`gcomreg.motion.RigidMotion` (the one module that owns it);
this module only reads, pairs frames and writes.

* ``motion invert M.json -o INV.json``: every frame ``M_k`` becomes ``M_k⁻¹`` (moving → reference;
  the former moving image becomes the reference).
* ``motion compose FIRST.json SECOND.json -o OUT.json``: apply FIRST, then SECOND:
  frame ``k`` is ``SECOND_k @ FIRST_k`` (docs/conventions.md: if ``M1`` moves the reference to
  frame 1 and ``M12`` frame 1 to frame 2, frame 2 is at ``M12 @ M1``). A one-frame file pairs
  with every frame of the other; otherwise the frame counts must match.
* ``motion export M.json --ants A.mat --itk T.tfm --elastix TP.txt --reference IMG``: one file
  per frame (``NAME_<k>.ext`` with several frames, or ``--frame K`` for one).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from gcomreg.cli import options
from gcomreg.errors import InputError

if TYPE_CHECKING:
    from gcomreg.io.motionfile import MotionRecord, MotionSet


def _frames(ms: MotionSet, frame: int | None, source: Path) -> list[MotionRecord]:
    if frame is None:
        return ms.frames
    if not 0 <= frame < len(ms.frames):
        raise InputError(f"{source}: --frame {frame} out of range (the file has {len(ms.frames)} frames)")
    return [ms.frames[frame]]


def _center_after(rec: MotionRecord) -> tuple[float, float, float]:
    c = rec.motion.apply(rec.center_mm)
    return (float(c[0]), float(c[1]), float(c[2]))


def invert_motion_set(ms: MotionSet) -> MotionSet:
    """Every frame inverted; the centre (reporting point) is carried to the moving pose."""
    from gcomreg.io.motionfile import MotionRecord, MotionSet

    frames = [
        MotionRecord(
            motion=r.motion.inverse(),
            index=r.index,
            moving=ms.reference,
            method=f"inverse({r.method})",
            center_mm=_center_after(r),
            extra={"inverse_of": r.moving},
        )
        for r in ms.frames
    ]
    ref = ms.frames[0].moving if len(ms.frames) == 1 else None
    return MotionSet(frames=frames, reference=ref, extra={"motion_op": "invert"})


def compose_motion_sets(first: MotionSet, second: MotionSet) -> MotionSet:
    """Frame ``k``: ``second_k @ first_k`` (first applied first); a one-frame set is broadcast."""
    from gcomreg.io.motionfile import MotionRecord, MotionSet

    n1, n2 = len(first.frames), len(second.frames)
    if n1 != n2 and 1 not in (n1, n2):
        raise InputError(f"cannot pair {n1} frames with {n2} frames (give equal counts, or one frame)")
    n = max(n1, n2)
    frames = []
    for k in range(n):
        a = first.frames[k if n1 > 1 else 0]
        b = second.frames[k if n2 > 1 else 0]
        frames.append(
            MotionRecord(
                motion=b.motion @ a.motion,
                index=k,
                moving=b.moving,
                method=f"compose({a.method}, {b.method})",
                center_mm=a.center_mm,
                extra={"first": a.moving, "second": b.moving},
            )
        )
    return MotionSet(frames=frames, reference=first.reference, extra={"motion_op": "compose"})


def per_frame_paths(path: Path, n: int) -> list[Path]:
    """The path itself for one frame; ``stem_<k><suffix>`` (k from 0) for several."""
    if n == 1:
        return [path]
    return [path.with_name(f"{path.stem}_{k}{path.suffix}") for k in range(n)]


@click.group(short_help="Invert, compose and export motion files.")
def motion() -> None:
    """Motion algebra on gcomreg-motion/1 files, and export for ANTs, ITK and elastix.

    Motions map reference points to moving points (world mm, RAS+); see docs/conventions.md.
    """


@motion.command("invert")
@click.argument("motion_file", type=options.PATH)
@options.output_option("Motion file of the inverses ('-': stdout).")
@click.option("--frame", type=click.IntRange(min=0), default=None, help="Only frame K (from 0).")
def invert_cmd(motion_file: Path, output: Path, frame: int | None) -> None:
    """Invert every frame of MOTION_FILE: the motion from the moving image back to the reference.

    \b
    Example:
      gcomreg motion invert mov_to_ref.json -o ref_to_mov.json
    """
    from gcomreg.io.motionfile import MotionSet, read_motion_file, write_motion_file

    ms = read_motion_file(motion_file)
    ms = MotionSet(frames=_frames(ms, frame, motion_file), reference=ms.reference)
    write_motion_file(output, invert_motion_set(ms))


@motion.command("compose")
@click.argument("first", type=options.PATH)
@click.argument("second", type=options.PATH)
@options.output_option("Motion file of the compositions ('-': stdout).")
def compose_cmd(first: Path, second: Path, output: Path) -> None:
    """Apply FIRST, then SECOND: each output frame is SECOND_k @ FIRST_k.

    If FIRST moves the reference to pose 1 and SECOND moves pose 1 to pose 2, the result
    moves the reference to pose 2. A one-frame file pairs with every frame of the other.

    \b
    Example:
      gcomreg motion compose ref_to_1.json 1_to_2.json -o ref_to_2.json
    """
    from gcomreg.io.motionfile import read_motion_file, write_motion_file

    write_motion_file(output, compose_motion_sets(read_motion_file(first), read_motion_file(second)))


@motion.command("export")
@click.argument("motion_file", type=options.PATH)
@options.renamed(
    "--ants",
    options.path_option(
        "--ants-out",
        "ITK MATLAB transform (.mat, MatrixOffsetTransformBase_double_3_3) for antsApplyTransforms.",
    ),
)
@options.renamed("--itk", options.path_option("--itk-out", "ITK text transform (.tfm)."))
@options.renamed(
    "--elastix",
    options.path_option("--elastix-out", "elastix TransformParameters file for transformix (needs --reference)."),
)
@options.path_option("--reference", "The reference image (its grid is the output grid of transformix).")
@click.option("--frame", type=click.IntRange(min=0), default=None, help="Only frame K (from 0).")
def export_cmd(
    motion_file: Path,
    ants_out: Path | None,
    itk_out: Path | None,
    elastix_out: Path | None,
    reference: Path | None,
    frame: int | None,
) -> None:
    """Write the motions of MOTION_FILE for other registration tools (one file per frame:
    NAME_<k>.ext with several frames).

    All three map points of the reference (fixed) image to the moving image in LPS, so each
    tool resamples the moving image onto the reference:

    \b
      antsApplyTransforms -d 3 -i mov.nii.gz -r ref.nii.gz -t motion.mat -o landed.nii.gz
      transformix -in mov.nii.gz -tp tp.txt -out landed/

    \b
    Example:
      gcomreg motion export motion.json --ants-out motion.mat --elastix-out tp.txt --reference ref.nii.gz
    """
    from gcomreg.io.elastix import write_elastix_transform
    from gcomreg.io.images import read_volume
    from gcomreg.io.itk import write_itk_mat, write_itk_transform
    from gcomreg.io.motionfile import read_motion_file

    if ants_out is None and itk_out is None and elastix_out is None:
        raise click.UsageError("give at least one of --ants-out, --itk-out, --elastix-out")
    if elastix_out is not None and reference is None:
        raise click.UsageError("--elastix-out needs --reference (the grid transformix resamples onto)")
    if ants_out is not None and ants_out.suffix.lower() != ".mat":
        raise click.BadParameter(f"{ants_out}: use a .mat name", param_hint="--ants-out")
    records = _frames(read_motion_file(motion_file), frame, motion_file)
    ref = read_volume(reference) if elastix_out is not None and reference is not None else None
    if ants_out is not None:
        for p, r in zip(per_frame_paths(ants_out, len(records)), records, strict=True):
            write_itk_mat(p, r.motion)
    if itk_out is not None:
        for p, r in zip(per_frame_paths(itk_out, len(records)), records, strict=True):
            write_itk_transform(p, r.motion)
    if elastix_out is not None and ref is not None:
        for p, r in zip(per_frame_paths(elastix_out, len(records)), records, strict=True):
            write_elastix_transform(p, r.motion, ref)
