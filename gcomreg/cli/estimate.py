"""``gcomreg estimate``: rigid motion of moving images relative to a reference."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console, out_console, progress_bar
from gcomreg.errors import InputError
from gcomreg.io.atomic import check_writable

if TYPE_CHECKING:
    from rich.table import Table

    from gcomreg.estimate import Estimate, EstimationSettings
    from gcomreg.estimate.frames import FrameRule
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


#: The options that apply to a series (one 4-D or dynamic input, no MOVING): parameter → option.
_SERIES_OPTIONS = {
    "frame_reference": "--reference-frame",
    "reference_image": "--reference-image",
    "late_start_s": "--late-start-s",
    "start_s": "--start-s",
    "min_counts": "--min-counts",
    "min_similarity": "--min-similarity",
    "exclude_frames": "--exclude-frames",
    "confounds_out": "--confounds-out",
    "plot_out": "--plot-out",
    "reference_out": "--reference-out",
}


@dataclass(frozen=True)
class SeriesOptions:
    """The options of ``estimate SERIES`` (:data:`_SERIES_OPTIONS`), as the command's parameter ``series``."""

    frame_reference: str | None
    reference_image: Path | None
    late_start_s: float | None
    start_s: float | None
    min_counts: float | None
    min_similarity: float | None
    exclude_frames: str | None
    confounds_out: Path | None
    plot_out: Path | None
    reference_out: Path | None

    def given(self) -> list[str]:
        """The series options given on the command line."""
        return [opt for key, opt in _SERIES_OPTIONS.items() if getattr(self, key) is not None]

    def rule(self) -> FrameRule:
        """Which frames are estimated: ``--start-s``, ``--min-counts``, ``--min-similarity`` (-1: none)
        and ``--exclude-frames``."""
        from gcomreg.estimate.frames import DEFAULT_MIN_SIMILARITY, FrameRule

        similarity = self.min_similarity
        return FrameRule(
            start_s=self.start_s,
            min_counts=self.min_counts,
            min_similarity=DEFAULT_MIN_SIMILARITY if similarity is None else (None if similarity <= -1 else similarity),
            exclude=options.int_list(self.exclude_frames, "--exclude-frames", ": frame indices separated by commas")
            if self.exclude_frames
            else (),
        )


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
@options.fov_option
@options.renamed(
    "--reference",
    options.optional(
        "--reference-frame",
        None,
        "Series (no MOVING): the reference frame, an index (negative from the end), late-mean (the late "
        "frames aligned and averaged) or max-uptake (the reliable frame of highest uptake) [default: 0].",
        name="frame_reference",
        metavar="INDEX|late-mean|max-uptake",
    ),
)
@options.path_option("--reference-image", "Series: estimate every frame against this image instead.", kind=options.FILE)
@options.optional(
    "--late-start-s",
    click.FloatRange(min=0),
    "late-mean: the late frames start at or after this time (s) [default: half the scan].",
)
@options.optional(
    "--start-s",
    click.FloatRange(min=0),
    "Series: frames starting before this time (s) are not estimated; they take the motion of the "
    "nearest estimated frame.",
)
@options.optional(
    "--min-counts",
    click.FloatRange(min=0),
    "Series: frames with fewer counts (the decays the image accounts for: value × mL × s, from the "
    "BIDS Units and frame times) are not estimated.",
)
@options.optional(
    "--min-similarity",
    click.FloatRange(min=-1, max=1),
    "Series: reject an estimate whose aligned frame correlates less than this with the reference; "
    "the frame takes the nearest estimate's motion; -1 keeps all [default: 0.9].",
)
@options.optional(
    "--exclude-frames",
    None,
    "Series: frames left out of the estimation (they take the nearest estimated frame's motion).",
    metavar="K1,K2,...",
)
@options.path_option(
    "--confounds-out",
    "Series: the confounds table (.tsv: trans_x … rot_z, framewise_displacement, as fMRIPrep/PETPrep) and its .json.",
    kind=options.FILE,
)
@options.path_option(
    "--plot-out", "Series: the motion traces over time (.png), carried and excluded frames marked.", kind=options.FILE
)
@options.path_option(
    "--reference-out", "Series: the reference image used (NIfTI), e.g. a late mean.", kind=options.FILE
)
@options.threads_option
@options.quiet_option
@options.all_or_nothing(
    "output", "itk_out", "elastix_out", "confounds_out", "plot_out", "reference_out"
)  # checked now, renamed into place together at the end
@options.bundle("series", SeriesOptions, tuple(_SERIES_OPTIONS))
def estimate(
    reference: Path,
    moving: tuple[Path, ...],
    output: Path,
    estimation: EstimationSettings,
    itk_out: Path | None,
    elastix_out: Path | None,
    points: str,
    interp: str,
    fov: tuple[Path, Path] | None,
    series: SeriesOptions,
    threads: int | None,
    quiet: bool,
) -> None:
    """Estimate the motion of each MOVING image relative to REFERENCE.

    A series (a 4-D NIfTI with or without its BIDS-PET sidecar, a DICOM PT dynamic series, ECAT 7)
    given as REFERENCE with no MOVING estimates every frame against the reference that --reference
    or --reference-image names, with the early-frame rule (--start-s, --min-counts,
    --min-similarity, --exclude-frames; docs/methods.md): the motion file has one frame per input
    frame with its times and status (reference, estimated, carried, excluded).
    Motions map reference points to moving points (world mm, RAS+).

    \b
    Examples:
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json --refine --itk-out mov.tfm
      gcomreg estimate ref.nii.gz mov.nii.gz -o motion.json --elastix-out tp.txt
        && transformix -in mov.nii.gz -tp tp.txt -out landed/
      gcomreg estimate gates.nii.gz -o - --method pa --quiet | jq '.frames[].translation_mm'
      gcomreg estimate pet.nii.gz --reference-frame late-mean --refine -o motion.json
        --confounds-out confounds.tsv --itk-out xfm/ --plot-out motion.png
    """
    estimation = dataclasses.replace(estimation, points=points, interp=interp)
    if not moving:
        return _estimate_series(
            reference,
            series,
            output=output,
            estimation=estimation,
            itk_out=itk_out,
            elastix_out=elastix_out,
            fov=fov,
            threads=threads,
            quiet=quiet,
        )
    if given := series.given():
        raise click.UsageError(f"{', '.join(given)} apply to a series (one 4-D or dynamic input, no MOVING)")
    from gcomreg.cli.records import estimate_record
    from gcomreg.estimate import estimate_motion
    from gcomreg.io.elastix import write_elastix_transform
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import read_series, read_volume
    from gcomreg.io.itk import write_itk_transform
    from gcomreg.io.motionfile import MotionSet, write_motion_file

    pairs: list[tuple[str, int, Volume]] = []
    records: list[MotionRecord] = []
    ref = read_volume(reference)
    for p in moving:
        frames = read_series(p)
        for frame_ref, vol in zip(FrameRef.of_series(p, len(frames)), frames, strict=True):
            pairs.append((str(frame_ref), len(pairs), vol))
    ref, moved = options.fov_masks(fov, ref, [vol for _, _, vol in pairs])
    pairs = [(label, index, vol) for (label, index, _), vol in zip(pairs, moved, strict=True)]
    results: list[tuple[str, Estimate]] = []
    with progress_bar(enabled=not quiet) as bar:
        for label, index, vol in pairs:
            try:
                est = estimate_motion(ref, vol, estimation=estimation, threads=threads, progress=bar)
            except InputError as exc:
                raise InputError(f"{label} against {reference}: {exc}") from exc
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


def series_counts(series: Any) -> tuple[Any, str]:
    """Each frame's counts from a :class:`~gcomreg.io.dynamic.DynamicSeries` (the decays its images
    account for, :func:`gcomreg.estimate.frames.frame_counts`), or ``None`` and why not."""
    import numpy as np

    from gcomreg.estimate.frames import frame_counts
    from gcomreg.io.bidspet import half_life_s, unit_info

    if series.times is None:
        return None, f"the series has no frame times ({series.no_times_reason})"
    units = series.metadata.get("Units")
    info = unit_info(units) if isinstance(units, str) else None
    if info is None:
        return None, "the series' Units are not known (BIDS sidecar Units, DICOM Units)"
    if info.kind == "counts":
        return np.array([float(np.clip(v.data, 0, None).sum(dtype=np.float64)) for v in series.volumes]), ""
    if info.kind == "rate":
        return np.array(
            [
                float(np.clip(v.data, 0, None).sum(dtype=np.float64)) * d
                for v, d in zip(series.volumes, series.times.duration_s, strict=True)
            ]
        ), ""
    if info.kind != "concentration" or info.to_bq_per_ml is None:
        return None, f"counts cannot be derived from images in {info.name}"
    hl = half_life_s(series.metadata.get("TracerRadionuclide")) if series.metadata.get("ImageDecayCorrected") else None
    return frame_counts(series.volumes, series.times, unit_scale=info.to_bq_per_ml, half_life_s=hl), ""


def _estimate_series(
    path: Path,
    opts: SeriesOptions,
    *,
    output: Path,
    estimation: EstimationSettings,
    itk_out: Path | None,
    elastix_out: Path | None,
    fov: tuple[Path, Path] | None,
    threads: int | None,
    quiet: bool,
) -> None:
    """``gcomreg estimate SERIES``: every frame against one reference (gcomreg.estimate.frames)."""
    from gcomreg.estimate.frames import estimate_frames, parse_reference
    from gcomreg.io.dynamic import read_dynamic
    from gcomreg.io.elastix import write_elastix_transform
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import read_volume
    from gcomreg.io.itk import write_itk_transform
    from gcomreg.io.motionfile import MotionRecord, MotionSet, write_motion_file

    if opts.frame_reference is not None and opts.reference_image is not None:
        raise click.UsageError("give --reference-frame or --reference-image, not both")
    for opt, path_ in (("--confounds-out", opts.confounds_out), ("--plot-out", opts.plot_out)):
        want = ".tsv" if opt == "--confounds-out" else ".png"
        if path_ is not None and path_.suffix.lower() != want:
            raise click.BadParameter(f"{path_}: expected a {want} file", param_hint=opt)
    if opts.reference_out is not None and not str(opts.reference_out).lower().endswith((".nii", ".nii.gz")):
        raise click.BadParameter(f"{opts.reference_out}: expected a .nii or .nii.gz file", param_hint="--reference-out")
    series = read_dynamic(path)
    n = len(series)
    if n < 2:
        raise InputError(f"{path}: give MOVING images, or a series (4-D or dynamic) with two or more frames")
    volumes = list(series.volumes)
    if fov is not None:  # REF_MASK: the reference (frame or image), MOV_MASK: the frames
        _, volumes = options.fov_masks((fov[1], fov[1]), volumes[0], volumes)
    ref: Any
    if opts.reference_image is not None:
        ref = read_volume(opts.reference_image)
        if fov is not None:
            ref, _ = options.fov_masks(fov, ref, [])
    else:
        ref = parse_reference(opts.frame_reference or "0")
        if isinstance(ref, str) and ref not in ("late-mean", "max-uptake"):
            raise click.BadParameter(
                f"{opts.frame_reference!r}: a frame index, late-mean or max-uptake (an image: --reference-image FILE)",
                param_hint="--reference-frame",
            )
    times = series.times
    if opts.start_s is not None:
        times = series.require_times("--start-s")
    if ref == "late-mean":
        times = series.require_times("--reference-frame late-mean")
    counts, why = series_counts(series)
    if opts.min_counts is not None and counts is None:
        raise InputError(f"{path}: --min-counts needs each frame's counts, but {why}")
    rule = opts.rule()
    with progress_bar(enabled=not quiet) as bar:
        try:
            res = estimate_frames(
                volumes,
                times=times,
                counts=counts,
                reference=ref,
                rule=rule,
                late_start_s=opts.late_start_s,
                estimation=estimation,
                threads=threads,
                progress=bar,
            )
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from exc
    from gcomreg.volume import center_of_mass_mm

    center = center_of_mass_mm(res.reference, what="reference image")
    records = []
    for f in res.frames:
        label = str(FrameRef(str(path), f.index))
        extra: dict[str, Any] = {"status": f.status, "reason": f.reason}
        if f.counts is not None:
            extra["counts"] = f.counts
        if f.similarity is not None:
            extra["similarity"] = f.similarity
        if f.source is not None:
            extra["source_frame"] = f.source
        if f.estimate is not None:
            extra.update(f.estimate.details())
        t = series.times
        method = {"reference": "baseline", "carried": "carried", "excluded": "excluded"}.get(f.status, res.method)
        rec = MotionRecord(
            motion=f.motion,
            index=f.index,
            moving=label,
            method=method,
            center_mm=(float(center[0]), float(center[1]), float(center[2])),
            rmsd=f.estimate.rmsd if f.status == "estimated" and f.estimate is not None else None,
            relative_rmsd=f.estimate.relative_rmsd if f.status == "estimated" and f.estimate is not None else None,
            extra=extra,
            start_s=None if t is None else float(t.start_s[f.index]),
            duration_s=None if t is None else float(t.duration_s[f.index]),
        )
        records.append(rec)
    info = {
        "reference_policy": res.reference_policy,
        "reference_frame": res.reference_frame,
        "late_frames": list(res.late_frames),
        "reference_description": res.describe_reference(),
        "rule": res.rule.as_dict(),
        "method": res.method,
        "seconds": round(res.seconds, 3),
        "statuses": {s: res.statuses().count(s) for s in ("reference", "estimated", "carried", "excluded")},
    }
    if opts.reference_image is not None:
        info["opts.reference_image"] = str(opts.reference_image)
    ms = MotionSet(
        frames=records,
        reference=str(opts.reference_image) if opts.reference_image is not None else str(path),
        extra={"series": info},
    )
    write_motion_file(output, ms)
    motions = res.motions()
    if itk_out is not None:
        from gcomreg.io.itk import itk_frame_paths, write_itk_frames

        if itk_out.suffix.lower() in (".tfm", ".txt"):
            for p, m in zip(itk_paths(itk_out, n), motions, strict=True):
                check_writable(p)
                write_itk_transform(p, m)
        else:
            for p in itk_frame_paths(itk_out, n):
                check_writable(p)
            write_itk_frames(itk_out, motions)
    if elastix_out is not None:
        for p, m in zip(itk_paths(elastix_out, n), motions, strict=True):
            check_writable(p)
            write_elastix_transform(p, m, res.reference)
    if opts.confounds_out is not None:
        from gcomreg.io.confounds import write_confounds

        write_confounds(opts.confounds_out, motions, center_mm=center, times=series.times, statuses=res.statuses())
    if opts.plot_out is not None:
        from gcomreg.io.confounds import confound_parameters, framewise_displacement
        from gcomreg.io.tables import save_figure
        from gcomreg.report.frames import motion_traces_figure

        params = confound_parameters(motions, center_mm=center)
        t = series.times
        fig = motion_traces_figure(
            params,
            start_s=None if t is None else t.start_s,
            duration_s=None if t is None else t.duration_s,
            statuses=res.statuses(),
            framewise_displacement_mm=framewise_displacement(params),
            title=f"{path.name}: {res.method} against {res.describe_reference()}",
        )
        save_figure(opts.plot_out, fig)
    if opts.reference_out is not None:
        from gcomreg.io.nifti import write_nifti

        write_nifti(opts.reference_out, res.reference)
    if not quiet:
        console = err_console() if str(output) == "-" else out_console()
        console.print(_series_table(res, path, center))


def _series_table(res: Any, path: Path, center: Any) -> Table:
    from rich.table import Table

    t = Table(
        title=f"Motion per frame of {path.name} ({res.method}; reference: {res.describe_reference()})",
        title_justify="left",
        caption="angles: Euler Rz·Ry·Rx (deg); translations (mm) about the reference centre of mass; "
        "carried/excluded frames take the motion of the frame named",
        caption_justify="left",
    )
    for col in ("frame", "start s", "status", "Rx", "Ry", "Rz", "Tx", "Ty", "Tz", "similarity", "note"):
        t.add_column(col, justify="left" if col in ("status", "note") else "right", no_wrap=col != "note")
    for f in res.frames:
        v = f.motion.describe(center)
        st = "" if res.times is None else f"{float(res.times.start_s[f.index]):g}"
        note = "" if f.status in ("estimated", "reference") else f.reason
        t.add_row(
            str(f.index),
            st,
            f.status,
            *[f"{x:+.2f}" for x in v["rotation_deg"]],
            *[f"{x:+.2f}" for x in v["translation_mm"]],
            "" if f.similarity is None else f"{f.similarity:.3f}",
            note,
        )
    return t
