"""``gcomreg compare``: the paper's numbers and figures from files.

* ``compare images REFERENCE IMAGE...`` — RMSD (eq. 3) and relative RMSD of each image against
  a reference or truth image (the paper's Tables I–III);
* ``compare motion ESTIMATE.json --truth TRUTH.json`` — per-axis translations (mm, cm) and
  rotations (deg), rotation-angle, translation and mean-displacement errors (Tables I, II, IV);
* ``compare slices IMAGE... -o fig.png`` — the same slice of several images side by side
  (Figs. 1–4, 6), or the cardiac standard views (``--cardiac``: short axis, vertical and
  horizontal long axis), with a colour bar, orientation letters and ``--scale shared|each|total``;
* ``compare polar IMAGE... -o fig.png`` — LV polar maps with the 17-segment overlay (Fig. 5).

Tables print on the terminal and can be written as Markdown, CSV and JSON (``--md``, ``--csv``,
``--json``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import out_console
from gcomreg.errors import FileFormatError, InputError

if TYPE_CHECKING:
    import numpy as np

    from gcomreg.io.motionfile import MotionSet
    from gcomreg.motion import RigidMotion
    from gcomreg.report.tables import ResultTable
    from gcomreg.volume import Volume


@dataclass(frozen=True)
class TableOutput:
    """``--md``, ``--csv``, ``--json`` and ``--quiet`` of the commands that make a table, as the
    command's parameter ``tables``."""

    md_path: Path | None
    csv_path: Path | None
    json_path: Path | None
    quiet: bool


def table_outputs(f: Any) -> Any:
    """The table outputs (:class:`TableOutput`), written all together or none of them."""
    keys = ("md_path", "csv_path", "json_path")
    return options.apply_options(
        options.all_or_nothing(*keys)(options.bundle("tables", TableOutput, (*keys, "quiet"))(f)),
        [
            options.path_option("--md", "Also write the table as Markdown.", name="md_path"),
            options.path_option("--csv", "Also write the table as CSV.", name="csv_path"),
            options.path_option("--json", "Also write the table as JSON.", name="json_path"),
            options.quiet_option,
        ],
    )


def emit(table: ResultTable, tables: TableOutput, *, display: ResultTable | None = None) -> None:
    """Write ``table`` to the requested files and print it (or the compact ``display`` version)."""
    from rich.table import Table

    from gcomreg.io.tables import write_table

    for path, fmt in ((tables.md_path, "md"), (tables.csv_path, "csv"), (tables.json_path, "json")):
        if path is not None:
            write_table(path, table, fmt=fmt)
    if tables.quiet:
        return
    table = display if display is not None else table
    t = Table(title=table.title, title_justify="left")
    for c in table.columns:
        t.add_column(c, justify="right" if c not in table.columns[:1] else "left", no_wrap=True)
    for r in table.rows:
        t.add_row(*[f"{v:.4g}" if isinstance(v, float) else str(v) for v in r])
    console = out_console()
    console.print(t)
    for n in table.notes:
        console.print(n, markup=False)


def labelled_frames(paths: tuple[Path, ...]) -> list[tuple[str, Volume]]:
    """Every frame of every input with its label for tables: file name, ``#k`` for a 4-D file's frames."""
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.images import read_series

    out = []
    for p in paths:
        series = read_series(p)
        out += [(ref.display, v) for ref, v in zip(FrameRef.of_series(p, len(series)), series, strict=True)]
    return out


@click.group(short_help="Compare images and motions; figures and polar maps.")
def compare() -> None:
    """The paper's figures of merit and figures, from files."""


@compare.command("images", short_help="RMSD / relative RMSD of images against a reference or truth.")
@click.argument("reference", type=options.PATH)
@click.argument("images", nargs=-1, required=True, type=options.PATH)
@options.path_option("--mask", "Restrict the comparison to voxels where this image is > 0 (e.g. a heart label image).")
@options.fov_option
@click.option("--title", default="RMSD against the reference (eq. 3)", show_default=True)
@table_outputs
def compare_images(
    reference: Path,
    images: tuple[Path, ...],
    mask: Path | None,
    fov: tuple[Path, Path] | None,
    title: str,
    tables: TableOutput,
) -> None:
    """RMSD (paper eq. 3) of each IMAGE against REFERENCE, and the relative RMSD (RMSD divided by
    the reference's mean voxel value). With a truth image as REFERENCE this is the paper's RMSE
    (Table III). Only voxels that both fields of view hold count (and those of --mask)."""
    import numpy as np

    from gcomreg.io.images import read_volume
    from gcomreg.metrics import fov_intersection, image_rmsd
    from gcomreg.report.tables import ResultTable
    from gcomreg.volume import check_same_grid

    ref = read_volume(reference)
    sel = None
    if mask is not None:
        m = read_volume(mask)
        check_same_grid(ref, m, what="reference and mask")
        sel = m.data > 0
        if not sel.any():
            raise InputError(f"{mask}: the mask selects no voxel")
    frames = labelled_frames(images)
    ref, moved = options.fov_masks(fov, ref, [img for _, img in frames])
    rows = []
    for (name, _), img in zip(frames, moved, strict=True):
        try:
            check_same_grid(ref, img, what=f"reference and {name}")
        except InputError as exc:
            raise InputError(f"{exc}; compare images on one grid") from exc
        r, rel = image_rmsd(img, ref, mask=sel)
        both = fov_intersection(img, ref)
        keep = sel if both is None else (both if sel is None else both & sel)
        b = img.data if keep is None else img.data[keep]
        rows.append((name, r, rel, float(b.mean()) if b.size else float("nan"), float(img.data.sum(dtype=np.float64))))
    table = ResultTable(
        title=title,
        columns=("image", "RMSD", "relative RMSD", "mean (per voxel)", "total counts"),
        rows=tuple(rows),
        notes=(
            f"reference: {reference.name}"
            + (f"; voxels where {mask.name} > 0" if mask else "")
            + "; voxels inside both fields of view",
            "relative RMSD = RMSD / mean reference voxel value (dimensionless)",
        ),
    )
    emit(table, tables)


def _pair_frames(
    est: MotionSet, truth: MotionSet, *, truth_path: Path
) -> list[tuple[int, str, RigidMotion, RigidMotion, str]]:
    """Each estimated frame with its true motion: the truth file's frame for the image the
    estimate names, by the rule of :func:`gcomreg.io.motionfile.match_motions` (by name, else in order)."""
    from gcomreg.io.frames import FrameRef
    from gcomreg.io.motionfile import match_motions

    labels = [FrameRef.parse(f.moving) if f.moving else None for f in est.frames]
    try:
        true = match_motions(labels, truth, motion_file=truth_path)
    except FileFormatError as exc:
        raise InputError(f"{truth_path}: {exc}") from exc
    return [
        (f.index, lab.display if lab is not None else str(f.index), f.motion, t, f.method)
        for f, lab, t in zip(est.frames, labels, true, strict=True)
    ]


@compare.command("motion", short_help="Estimated motion against the true motion.")
@click.argument("estimate", type=options.PATH)
@options.path_option("--truth", "Motion file with the true motion.", required=True)
@options.path_option(
    "--object",
    "Image whose voxels above --threshold × max are the object (default: the estimate's reference).",
    name="object_image",
)
@options.setting(
    "--threshold", click.FloatRange(0, 1), 0.1, "Object voxels: at least this fraction of the object image's maximum."
)
@click.option("--title", default="Estimated against true motion", show_default=True)
@table_outputs
def compare_motion(
    estimate: Path,
    truth: Path,
    object_image: Path | None,
    threshold: float,
    title: str,
    tables: TableOutput,
) -> None:
    """Per-axis translations (mm and cm, about the object's centre of mass) and Euler rotations
    (deg) of ESTIMATE and the truth, the angle of the rotation between them, the translation error
    and the mean displacement error over the object's voxels."""
    import numpy as np

    from gcomreg.io.images import read_volume
    from gcomreg.io.motionfile import read_motion_file
    from gcomreg.metrics import motion_error
    from gcomreg.report.tables import ResultTable
    from gcomreg.volume import grid_points_mm

    est = read_motion_file(estimate)
    tru = read_motion_file(truth)
    obj_path = object_image
    if obj_path is None:
        if not est.reference:
            raise InputError("give --object IMAGE (the estimate names no reference image)")
        obj_path = Path(est.reference)
        if not obj_path.is_absolute() and not obj_path.exists():
            obj_path = estimate.parent / obj_path
    obj = read_volume(obj_path)
    pts = grid_points_mm(obj, obj.data >= threshold * float(obj.data.max()))
    if len(pts) == 0:
        raise InputError(f"{obj_path}: no voxel above the threshold; no object to measure displacements over")
    center = pts.mean(axis=0)
    records: list[dict[str, Any]] = []
    for index, name, m_est, m_true, method in _pair_frames(est, tru, truth_path=truth):
        e = motion_error(m_est, m_true, points_mm=pts, center_mm=center)
        rec: dict[str, Any] = {"frame": name, "method": method}
        te, tt = m_est.translation_mm(center), m_true.translation_mm(center)
        re, rt = m_est.euler_deg(), m_true.euler_deg()
        rec |= {f"T{a} (mm)": float(v) for a, v in zip("xyz", te, strict=True)}
        rec |= {f"T{a} (cm)": float(v) / 10 for a, v in zip("xyz", te, strict=True)}
        rec |= {f"true T{a} (mm)": float(v) for a, v in zip("xyz", tt, strict=True)}
        rec |= {f"R{a} (deg)": float(v) for a, v in zip("xyz", re, strict=True)}
        rec |= {f"true R{a} (deg)": float(v) for a, v in zip("xyz", rt, strict=True)}
        rec |= {
            "rotation error (deg)": e.rotation_error_deg,
            "translation error (mm)": e.translation_error_mm,
            "mean displacement error (mm)": e.mean_displacement_error_mm,
            "index": index,
        }
        records.append(rec)
    cols = (
        "frame",
        "method",
        "Tx (mm)",
        "Ty (mm)",
        "Tz (mm)",
        "Tx (cm)",
        "Ty (cm)",
        "Tz (cm)",
        "true Tx (mm)",
        "true Ty (mm)",
        "true Tz (mm)",
        "Rx (deg)",
        "Ry (deg)",
        "Rz (deg)",
        "true Rx (deg)",
        "true Ry (deg)",
        "true Rz (deg)",
        "rotation error (deg)",
        "translation error (mm)",
        "mean displacement error (mm)",
        "index",
    )
    rows = [tuple(r[c] for c in cols) for r in records]
    notes = (
        f"translations about the object's centre of mass {np.round(center, 2).tolist()} mm; Euler Rz·Ry·Rx",
        f"object: {len(pts)} voxels of {obj_path.name} at or above {threshold:g} × max",
    )

    def xyz(r: dict[str, Any], fmt: str) -> str:
        return " ".join(f"{r[fmt.format(a)]:+.2f}" for a in "xyz")

    compact = ResultTable(
        title=title,
        columns=(
            "frame",
            "method",
            "T (mm)",
            "true T (mm)",
            "R (deg)",
            "true R (deg)",
            "rot. err. (deg)",
            "trans. err. (mm)",
            "mean displ. err. (mm)",
        ),
        rows=tuple(
            (
                r["frame"],
                r["method"],
                xyz(r, "T{} (mm)"),
                xyz(r, "true T{} (mm)"),
                xyz(r, "R{} (deg)"),
                xyz(r, "true R{} (deg)"),
                r["rotation error (deg)"],
                r["translation error (mm)"],
                r["mean displacement error (mm)"],
            )
            for r in records
        ),
        notes=(*notes, "--md/--csv/--json files hold every column (also cm)"),
    )
    emit(ResultTable(title=title, columns=cols, rows=tuple(rows), notes=notes), tables, display=compact)


def _check_lv_options(path: Path | None, label: str | None) -> None:
    if path is None and label is not None:
        raise click.UsageError("--lv-label names a label of the --lv-mask label image; give --lv-mask too")


def _lv_mask(path: Path | None, label: str | None, like: Volume) -> np.ndarray | None:
    """The myocardium mask of ``--lv-mask`` (image > 0, or the ``--lv-label`` of a label image)."""
    from gcomreg.io.images import read_volume
    from gcomreg.volume import check_same_grid

    if path is None:
        return None
    if label is not None:
        from gcomreg.io.labels import read_labels

        labels = read_labels(path)
        check_same_grid(like, labels.volume, what="first image and LV label image")
        mask = labels.mask(label)
    else:
        mv = read_volume(path)
        check_same_grid(like, mv, what="first image and LV mask")
        mask = mv.data > 0
    if not mask.any():
        raise InputError(f"{path}: the LV mask selects no voxel")
    return mask


lv_mask_option = options.path_option(
    "--lv-mask",
    "Myocardium mask on the first image's grid (voxels > 0; or a label image with --lv-label) for the "
    "LV axis and centre (default: found in the first image).",
)
lv_label_option = click.option(
    "--lv-label",
    help="With --lv-mask LABELS.nii.gz: the label (name from its .json sidecar, e.g. lv_wall) that is the myocardium.",
)


titles_option = click.option("--titles", help="Comma-separated panel titles (default: file names).")
dpi_option = click.option("--dpi", type=click.IntRange(30, 600), default=100, show_default=True)


class _SlicesCommand(click.Command):
    """``--at heart`` beside ``--at X Y Z``: the word is turned into the hidden ``--at-heart`` flag."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        out: list[str] = []
        k = 0
        while k < len(args):
            a = args[k]
            if a == "--at" and k + 1 < len(args) and args[k + 1].lower() == "heart":
                out.append("--at-heart")
                k += 2
                continue
            if a.lower() == "--at=heart":
                out.append("--at-heart")
                k += 1
                continue
            out.append(a)
            k += 1
        return super().parse_args(ctx, out)


@compare.command(
    "slices",
    cls=_SlicesCommand,
    short_help="Slices of several images side by side, or the cardiac standard views (PNG).",
)
@click.argument("images", nargs=-1, required=True, type=options.PATH)
@options.output_option("PNG file.")
@titles_option
@click.option(
    "--plane",
    type=click.Choice(["transaxial", "coronal", "sagittal", "orthogonal"]),
    default="transaxial",
    show_default=True,
)
@click.option(
    "--cardiac",
    is_flag=True,
    help="The cardiac standard views instead of a plane: short axis (apex to base), vertical long axis "
    "(septal to lateral), horizontal long axis (inferior to anterior), one row per image and view.",
)
@click.option(
    "--at",
    "at_mm",
    nargs=3,
    type=float,
    metavar="X Y Z | heart",
    help="World point X Y Z (mm) the slices go through, or 'heart': the LV centre found as for polar maps "
    "(default: the LV centre with --lv-mask, else the first image's centre of mass).",
)
@click.option("--at-heart", is_flag=True, hidden=True)
@lv_mask_option
@lv_label_option
@options.setting(
    "--scale",
    click.Choice(["auto", "shared", "each", "total"]),
    "auto",
    "shared: one colour scale; each: every panel its own; total: every image scaled to the first one's "
    "total counts; auto: total when the totals differ by over 10%, else shared.",
)
@options.setting("--sa-slices", click.IntRange(1, 24), 7, "--cardiac: short-axis slices, apex to base.")
@options.setting("--la-slices", click.IntRange(1, 24), 5, "--cardiac: slices of each long-axis view.")
@click.option("--vmax", type=float, help="Top of a shared colour scale (default: the brightest panel).")
@click.option("--cmap", default="gray", show_default=True, help="matplotlib colour map.")
@dpi_option
@click.option("--title", help="Figure title.")
@options.all_or_nothing("output")
def compare_slices(
    images: tuple[Path, ...],
    output: Path,
    titles: str | None,
    plane: str,
    cardiac: bool,
    at_mm: tuple[float, float, float] | None,
    at_heart: bool,
    lv_mask: Path | None,
    lv_label: str | None,
    scale: str,
    sa_slices: int,
    la_slices: int,
    vmax: float | None,
    cmap: str,
    dpi: int,
    title: str | None,
) -> None:
    """Side-by-side slices in radiological orientation (paper Figs. 1–4, 6), or with --cardiac the
    short-axis, vertical and horizontal long-axis views in the orientation of the AHA/ASNC
    guidelines (docs/compare.md). Orientation letters on every panel, one colour bar, and a line
    saying how the panels are scaled (--scale)."""
    from gcomreg.io.tables import save_figure
    from gcomreg.report.figures import cardiac_figure, slices_figure

    if at_heart and at_mm is not None:
        raise click.UsageError("give --at X Y Z or --at heart, not both")
    if cardiac and at_mm is not None:
        raise click.UsageError("--cardiac cuts through the LV's own axes; --at X Y Z does not apply")
    _check_lv_options(lv_mask, lv_label)
    frames = labelled_frames(images)
    names = [t.strip() for t in titles.split(",")] if titles else [n for n, _ in frames]
    if len(names) != len(frames):
        raise click.BadParameter(f"{len(names)} titles for {len(frames)} images", param_hint="--titles")
    vols = [v for _, v in frames]
    mask = _lv_mask(lv_mask, lv_label, vols[0])
    if cardiac:
        fig = cardiac_figure(
            vols,
            names,
            lv_mask=mask,
            n_short_axis=sa_slices,
            n_long_axis=la_slices,
            scale=scale,
            vmax=vmax,
            cmap=cmap,
            suptitle=title,
        )
    else:
        at: Any = "heart" if at_heart else at_mm
        fig = slices_figure(
            vols, names, plane=plane, at_mm=at, lv_mask=mask, scale=scale, vmax=vmax, cmap=cmap, suptitle=title
        )
    save_figure(output, fig, dpi=dpi)


@compare.command("polar", short_help="LV polar maps (bull's-eye) with the 17-segment overlay (PNG).")
@click.argument("images", nargs=-1, required=True, type=options.PATH)
@options.output_option("PNG file.")
@titles_option
@options.setting(
    "--normalize",
    click.Choice(["max", "none"]),
    "max",
    "max: each map in percent of its maximum; none: counts on one shared scale.",
)
@lv_mask_option
@lv_label_option
@click.option("--apex-dir", nargs=3, type=float, help="Long-axis direction towards the apex (world RAS).")
@click.option(
    "--per-image-axis", is_flag=True, help="Find the LV axis in every image (default: in the first, used for all)."
)
@options.path_option("--segments-csv", "Also write the 17 segment means as CSV.")
@dpi_option
@options.all_or_nothing("output", "segments_csv")
def compare_polar(
    images: tuple[Path, ...],
    output: Path,
    titles: str | None,
    normalize: str,
    lv_mask: Path | None,
    lv_label: str | None,
    apex_dir: tuple[float, float, float] | None,
    per_image_axis: bool,
    segments_csv: Path | None,
    dpi: int,
) -> None:
    """Bull's-eye maps of the LV, maximum-count sampling, apex at the centre (paper Fig. 5)."""
    from gcomreg.io.tables import save_figure, write_table
    from gcomreg.report.cardiac import find_lv_geometry, find_lv_region
    from gcomreg.report.figures import polar_figure
    from gcomreg.report.polar import SEGMENT_NAMES, find_lv, polar_map
    from gcomreg.report.tables import ResultTable

    _check_lv_options(lv_mask, lv_label)
    frames = labelled_frames(images)
    names = [t.strip() for t in titles.split(",")] if titles else [n for n, _ in frames]
    if len(names) != len(frames):
        raise click.BadParameter(f"{len(names)} titles for {len(frames)} images", param_hint="--titles")

    def lv_of(v: Volume, mask: np.ndarray | None) -> Any:
        # Without a mask: a hot, hollow region (find_lv_region), not the brightest one (the liver).
        if apex_dir is None:
            return find_lv_geometry(v, mask=mask)
        return find_lv(v, mask=find_lv_region(v) if mask is None else mask, apex_dir=apex_dir)

    geometry = lv_of(frames[0][1], _lv_mask(lv_mask, lv_label, frames[0][1]))
    maps = []
    for _, v in frames:
        g = lv_of(v, None) if per_image_axis else geometry
        maps.append(polar_map(v, geometry=g))
    if segments_csv is not None:
        rows = []
        for seg in range(1, 18):
            rows.append((seg, SEGMENT_NAMES[seg], *[pm.segment_means()[seg] for pm in maps]))
        write_table(
            segments_csv,
            ResultTable(
                title="Polar-map segment means (maximum counts)", columns=("segment", "name", *names), rows=tuple(rows)
            ),
            fmt="csv",
        )
    save_figure(output, polar_figure(maps, names, normalize=normalize), dpi=dpi)
