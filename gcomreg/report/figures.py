"""Figures: slices of several images side by side, cardiac standard views, LV polar maps (Agg).

Layouts follow the paper's figures: one row of panels (Figs. 1–4, 6: transaxial slices of
summed or reconstructed images), three rows for orthogonal views, or the cardiac standard views
(:func:`cardiac_figure`: short axis, vertical and horizontal long axis, one row per image and
view). Display orientation is radiological: transaxial slices are seen from the feet (anterior
up, the patient's right on the left); coronal from the front (superior up, right on the left);
sagittal from the patient's left (superior up, anterior on the left). Every slice panel carries
orientation letters at its edges (R/L, A/P, S/I; for the cardiac views ANT/INF, SEPT/LAT,
APEX/BASE), and every figure a colour bar and a line saying how the panels are scaled.

Colour scales (``scale``, :func:`display_scaling`): ``'shared'`` — one scale for all panels,
from 0 to the brightest; ``'each'`` — each panel in percent of its own maximum; ``'total'`` —
each image multiplied by (first image's total counts / its total counts), then one shared
scale, so a single reconstruction, a two-frame sum and a motion-compensated reconstruction
compare like with like; ``'auto'`` (default) — ``'total'`` when the images' totals differ by
more than :data:`TOTAL_TOLERANCE`, else ``'shared'``. The totals are over the whole image, so a
slice's sum still shows where counts went.

Functions return a ``matplotlib.figure.Figure`` (no pyplot state, no file I/O); write it with
``gcomreg.io.tables.save_figure``. Pixel size = ``figsize × dpi``.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError
from gcomreg.report.cardiac import CARDIAC_VIEWS, cardiac_views, find_lv_geometry, lv_center_mm
from gcomreg.report.polar import LvGeometry, PolarMap, raster
from gcomreg.volume import Volume

__all__ = [
    "PLANES",
    "PLANE_LETTERS",
    "SCALES",
    "TOTAL_TOLERANCE",
    "DisplayScaling",
    "cardiac_figure",
    "display_scaling",
    "grid_figure",
    "heart_point_mm",
    "polar_figure",
    "slices_figure",
    "to_ras",
]

PLANES = ("transaxial", "coronal", "sagittal", "orthogonal")
SCALES = ("auto", "shared", "each", "total")

#: ``scale='auto'`` normalises to equal totals when the largest total exceeds the smallest by more.
TOTAL_TOLERANCE = 0.10

#: Letters at the (top, bottom, left, right) edges of a panel, radiological display.
PLANE_LETTERS: dict[str, tuple[str, str, str, str]] = {
    "transaxial": ("A", "P", "R", "L"),
    "coronal": ("S", "I", "R", "L"),
    "sagittal": ("S", "I", "A", "P"),
}


def to_ras(volume: Volume) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.float64]]:
    """The data with its axes permuted and flipped to the nearest RAS order.

    Returns ``(data_ras, spacing_mm, origin_mm)``: index ``[x, y, z]`` increases towards the
    patient's right, anterior and superior; ``origin_mm`` is the world position of index 0.
    """
    a = volume.affine[:3, :3]
    axes = np.argmax(np.abs(a), axis=0)  # world axis each array axis mostly follows
    if len(set(axes.tolist())) != 3:
        raise InputError("cannot display an image whose axes are oblique by 45 degrees or more")
    data = volume.data
    order = [int(np.flatnonzero(axes == w)[0]) for w in range(3)]  # array axis for world x, y, z
    data = np.transpose(data, order)
    a_ord = a[:, order]
    origin = volume.affine[:3, 3].copy()
    for w in range(3):
        if a_ord[w, w] < 0:
            data = np.flip(data, axis=w)
            origin = origin + a_ord[:, w] * (data.shape[w] - 1)
    spacing = np.sqrt((a_ord**2).sum(axis=0))
    return np.ascontiguousarray(data), spacing, origin


# ---------------------------------------------------------------------------- colour scales
@dataclass(frozen=True)
class DisplayScaling:
    """How the panels of a figure are scaled: ``mode`` (shared, each, total), one factor per
    image (``total``: first image's total / its total; else 1), the images' totals, and a line
    for the figure saying so (``note``)."""

    mode: str
    factors: tuple[float, ...]
    totals: tuple[float, ...]
    note: str


def display_scaling(volumes: Sequence[Volume], *, scale: str = "auto") -> DisplayScaling:
    """The colour scaling of a figure of ``volumes`` (module docstring)."""
    if scale not in SCALES:
        raise InputError(f"unknown scale {scale!r}; choose from {', '.join(SCALES)}")
    totals = tuple(float(np.asarray(v.data, dtype=np.float64).sum()) for v in volumes)
    pos = [t for t in totals if t > 0]
    spread = (max(pos) / min(pos) - 1.0) if pos else 0.0
    mode = scale
    why = ""
    if scale == "auto":
        mode = "total" if spread > TOTAL_TOLERANCE else "shared"
        why = f" (chosen: image totals differ by {100 * spread:.1f} %" + (
            f" > {100 * TOTAL_TOLERANCE:.0f} %)" if mode == "total" else f" ≤ {100 * TOTAL_TOLERANCE:.0f} %)"
        )
    if mode == "total":
        if any(t <= 0 for t in totals):
            raise InputError("--scale total needs images with positive total counts")
        factors = tuple(totals[0] / t for t in totals)
        note = f"colour scale: total — each image scaled to the first one's total counts ({totals[0]:.4g}){why}"
    elif mode == "each":
        factors = (1.0,) * len(volumes)
        note = f"colour scale: each — every panel from 0 to its own maximum{why}"
    else:
        factors = (1.0,) * len(volumes)
        note = f"colour scale: shared — one scale, 0 to the brightest panel{why}"
    if len(volumes) > 1:
        note += "; totals " + ", ".join(f"{t:.3g}" for t in totals)
    return DisplayScaling(mode=mode, factors=factors, totals=totals, note=note)


def _label_grid(
    axes: Any,
    letters: Sequence[tuple[str, str, str, str]],
    col_titles: Sequence[str],
    row_labels: Sequence[str],
    *,
    row_fontsize: int,
) -> None:
    """Bare panels: no ticks, each row's orientation letters, column titles on top, row labels left."""
    for r, row in enumerate(axes):
        for c, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            _letters(ax, letters[r])
            if r == 0:
                ax.set_title(col_titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(row_labels[r], fontsize=row_fontsize)


def _letters(ax, letters: tuple[str, str, str, str], *, fontsize: float = 6.0) -> None:
    """Orientation letters at the top, bottom, left and right edges of a panel."""
    kw = {"transform": ax.transAxes, "fontsize": fontsize, "color": "yellow", "fontweight": "bold"}
    top, bottom, left, right = letters
    ax.text(0.5, 0.985, top, ha="center", va="top", **kw)
    ax.text(0.5, 0.015, bottom, ha="center", va="bottom", **kw)
    ax.text(0.015, 0.5, left, ha="left", va="center", **kw)
    ax.text(0.985, 0.5, right, ha="right", va="center", **kw)


def _show_panels(
    fig: Figure,
    axes,
    panels: list[list[NDArray[np.float32]]],
    groups: list[list[int]],
    scaling: DisplayScaling,
    *,
    cmap: str,
    aspects: list[float],
    vmax: float | None = None,
    cbar_label: str = "counts",
) -> None:
    """Draw ``panels[r][c]`` (already multiplied by their image's factor) on ``axes``.

    ``groups`` lists the column indices that share one colour scale and bar (``'each'``: every
    panel to its own maximum, one 0–100 % bar).
    """
    n_r = len(panels)
    if scaling.mode == "each":
        im = None
        for r in range(n_r):
            for c, p in enumerate(panels[r]):
                top = float(np.max(p))
                im = axes[r][c].imshow(
                    100.0 * p / (top if top > 0 else 1.0),
                    cmap=cmap,
                    vmin=0.0,
                    vmax=100.0,
                    interpolation="nearest",
                    aspect=aspects[r],
                )
        if im is not None:
            cb = fig.colorbar(im, ax=np.asarray(axes).ravel().tolist(), shrink=0.8)
            cb.set_label("% of the panel's maximum", fontsize=8)
        return
    for cols in groups:
        top = vmax if vmax is not None else max(float(np.max(panels[r][c])) for r in range(n_r) for c in cols)
        top = top if top > 0 else 1.0
        im = None
        for r in range(n_r):
            for c in cols:
                im = axes[r][c].imshow(
                    panels[r][c], cmap=cmap, vmin=0.0, vmax=top, interpolation="nearest", aspect=aspects[r]
                )
        if im is not None:
            cb = fig.colorbar(
                im,
                ax=[axes[r][c] for r in range(n_r) for c in cols],
                shrink=0.8,
                location="right" if len(groups) == 1 else "bottom",
            )
            cb.set_label(cbar_label + (" (× total factor)" if scaling.mode == "total" else ""), fontsize=7)
            cb.ax.tick_params(labelsize=6)


def _footer(fig: Figure, text: str, *, width_in: float) -> None:
    """A small line (wrapped to the figure's width) under the panels, inside the layout."""
    chars = max(int(width_in * 17), 40)
    fig.supxlabel("\n".join(textwrap.wrap(text, chars)), fontsize=6, ha="left", x=0.01)


def _slice(data: NDArray[np.float32], plane: str, idx: int) -> NDArray[np.float32]:
    """A 2-D slice in display orientation (row 0 at the top of the panel)."""
    if plane == "transaxial":  # rows: anterior at top; columns: patient's right on the left
        return data[::-1, ::-1, idx].T
    if plane == "coronal":  # rows: superior at top; columns: right on the left
        return data[::-1, idx, ::-1].T
    if plane == "sagittal":  # rows: superior at top; columns: anterior on the left
        return data[idx, ::-1, ::-1].T
    raise InputError(f"unknown plane {plane!r}; choose from {', '.join(PLANES)}")


def _crop_box(
    panels: Sequence[NDArray[np.float32]], *, level: float = 0.02, margin: float = 0.15
) -> tuple[slice, slice]:
    """Rows and columns that hold every panel's content (above ``level`` × its maximum), padded."""
    mask = np.zeros(panels[0].shape, dtype=bool)
    for p in panels:
        top = float(np.max(p))
        if top > 0:
            mask |= p > level * top
    if not mask.any():
        return slice(None), slice(None)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    pad = int(np.ceil(margin * max(rows[-1] - rows[0] + 1, cols[-1] - cols[0] + 1))) + 1
    return (slice(max(rows[0] - pad, 0), rows[-1] + pad + 1), slice(max(cols[0] - pad, 0), cols[-1] + pad + 1))


def _index(
    data: NDArray[np.float32], spacing: NDArray[np.float64], origin: NDArray[np.float64], axis: int, at_mm: float | None
) -> int:
    n = data.shape[axis]
    if at_mm is None:
        w = np.clip(data, 0, None).astype(np.float64)
        prof = w.sum(axis=tuple(a for a in range(3) if a != axis))
        c = float((np.arange(n) * prof).sum() / prof.sum()) if prof.sum() > 0 else (n - 1) / 2
        return round(c)
    return int(np.clip(round((at_mm - origin[axis]) / spacing[axis]), 0, n - 1))


def heart_point_mm(volume: Volume, *, lv_mask: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """The LV centre (world mm) as the polar maps find the LV (``--at heart``).

    :func:`gcomreg.report.cardiac.lv_center_mm` of :func:`gcomreg.report.cardiac.find_lv_geometry`
    (from ``lv_mask`` when given, else from the image: a hot, hollow region).
    """
    return lv_center_mm(find_lv_geometry(volume, mask=lv_mask))


def _slice_point(
    volume: Volume, at_mm: ArrayLike | str | None, lv_mask: NDArray[np.bool_] | None
) -> NDArray[np.float64] | None:
    if isinstance(at_mm, str):
        if at_mm != "heart":
            raise InputError(f"slices go through a point X Y Z (mm) or 'heart', got {at_mm!r}")
        return heart_point_mm(volume, lv_mask=lv_mask)
    if at_mm is None:
        return None if lv_mask is None else heart_point_mm(volume, lv_mask=lv_mask)
    point = np.asarray(at_mm, dtype=float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise InputError("the slice point must be three finite numbers X Y Z (mm)")
    return point


def _plane_spacing(sp: NDArray[np.float64], plane: str) -> NDArray[np.float64]:
    return sp[[0, 1]] if plane == "transaxial" else (sp[[0, 2]] if plane == "coronal" else sp[[1, 2]])


def slices_figure(
    volumes: Sequence[Volume],
    titles: Sequence[str],
    *,
    plane: str = "transaxial",
    at_mm: ArrayLike | str | None = None,
    lv_mask: NDArray[np.bool_] | None = None,
    scale: str = "auto",
    vmax: float | None = None,
    cmap: str = "gray",
    panel_inches: float = 2.5,
    crop: bool = False,
    suptitle: str | None = None,
) -> Figure:
    """The same slice of several images side by side, with orientation letters and a colour bar.

    ``crop`` trims each row of panels to where any of them has content (with a margin).

    ``at_mm`` is the world position (x, y, z mm) the slices go through, or ``'heart'`` (the LV
    centre, :func:`heart_point_mm`, from ``lv_mask`` when given); default: the LV centre when
    ``lv_mask`` is given, else the centre of mass of the first image. ``plane='orthogonal'``
    shows transaxial, coronal and sagittal rows. ``scale``: see the module docstring; ``vmax``
    fixes the top of a shared scale.
    """
    if not volumes or len(volumes) != len(titles):
        raise InputError("give one title per image")
    if plane not in PLANES:
        raise InputError(f"unknown plane {plane!r}; choose from {', '.join(PLANES)}")
    scaling = display_scaling(volumes, scale=scale)
    ras = [to_ras(v) for v in volumes]
    ref_data, ref_sp, ref_or = ras[0]
    point = _slice_point(volumes[0], at_mm, lv_mask)
    planes = ("transaxial", "coronal", "sagittal") if plane == "orthogonal" else (plane,)
    axis_of = {"transaxial": 2, "coronal": 1, "sagittal": 0}
    panels: list[list[NDArray[np.float32]]] = []
    for pl in planes:
        ax_i = axis_of[pl]
        idx = _index(ref_data, ref_sp, ref_or, ax_i, None if point is None else float(point[ax_i]))
        row = []
        for (data, _, _), f in zip(ras, scaling.factors, strict=True):
            if data.shape != ref_data.shape:
                raise InputError("images shown side by side must share one grid")
            row.append(_slice(data, pl, idx) * np.float32(f))
        panels.append(row)
    if crop:
        panels = [[p[rs, cs] for p in row] for row, (rs, cs) in ((row, _crop_box(row)) for row in panels)]
    n = len(volumes)
    where = (
        "through the LV centre"
        if point is not None and (isinstance(at_mm, str) or at_mm is None)
        else (
            "through the first image's centre of mass"
            if point is None
            else f"through ({point[0]:.1f}, {point[1]:.1f}, {point[2]:.1f}) mm"
        )
    )
    fig = Figure(
        figsize=(panel_inches * n + 1.0, panel_inches * len(planes) + (0.8 if suptitle else 0.5)), layout="constrained"
    )
    axes = fig.subplots(len(planes), n, squeeze=False)
    aspects = []
    for pl in planes:
        sp = _plane_spacing(ref_sp, pl)
        aspects.append(float(sp[1] / sp[0]))
    _show_panels(fig, axes, panels, [list(range(n))], scaling, cmap=cmap, aspects=aspects, vmax=vmax)
    _label_grid(axes, [PLANE_LETTERS[pl] for pl in planes], titles, list(planes), row_fontsize=8)
    _footer(fig, f"slices {where}; {scaling.note}", width_in=float(fig.get_size_inches()[0]))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig


def cardiac_figure(
    volumes: Sequence[Volume],
    titles: Sequence[str],
    *,
    geometry: LvGeometry | None = None,
    lv_mask: NDArray[np.bool_] | None = None,
    views: Sequence[str] = CARDIAC_VIEWS,
    n_short_axis: int = 7,
    n_long_axis: int = 5,
    scale: str = "auto",
    vmax: float | None = None,
    cmap: str = "gray",
    panel_inches: float = 1.3,
    suptitle: str | None = None,
) -> Figure:
    """The cardiac standard views of several images: for each view, one row per image.

    Columns are the view's slices in guideline order (short axis apex → base, vertical long axis
    septal → lateral, horizontal long axis inferior → anterior; :mod:`gcomreg.report.cardiac`),
    every image cut on the same planes: those of ``geometry``, else of the LV found in the first
    image (from ``lv_mask`` when given). Row labels give the view and the image; a line under
    the figure the slice spacing (mm) of each view and the colour scaling.
    """
    if not volumes or len(volumes) != len(titles):
        raise InputError("give one title per image")
    bad = [v for v in views if v not in CARDIAC_VIEWS]
    if bad or not views:
        raise InputError(f"unknown cardiac view {bad}; choose from {', '.join(CARDIAC_VIEWS)}")
    scaling = display_scaling(volumes, scale=scale)
    g = geometry if geometry is not None else find_lv_geometry(volumes[0], mask=lv_mask)
    per_image = [cardiac_views(v, g, n_short_axis=n_short_axis, n_long_axis=n_long_axis) for v in volumes]
    rows: list[tuple[str, int]] = [(view, k) for view in views for k in range(len(volumes))]
    n_c = max(per_image[0][view].slices.shape[0] for view in views)
    panels = [
        [
            per_image[k][view].slices[c] * np.float32(scaling.factors[k])
            for c in range(per_image[k][view].slices.shape[0])
        ]
        for view, k in rows
    ]
    # Rows with fewer slices than the widest view: pad with blank panels (not drawn).
    fig = Figure(
        figsize=(panel_inches * n_c + 1.6, panel_inches * len(rows) + (0.8 if suptitle else 0.5)), layout="constrained"
    )
    axes = fig.subplots(len(rows), n_c, squeeze=False)
    for r, row in enumerate(panels):
        for c in range(len(row), n_c):
            axes[r][c].set_axis_off()
    # Draw: one colour bar for the figure.
    if scaling.mode == "each":
        im = None
        for r, row in enumerate(panels):
            for c, p in enumerate(row):
                top = float(np.max(p))
                im = axes[r][c].imshow(
                    100.0 * p / (top if top > 0 else 1.0), cmap=cmap, vmin=0.0, vmax=100.0, interpolation="bilinear"
                )
        label = "% of the panel's maximum"
    else:
        top = vmax if vmax is not None else max(float(np.max(p)) for row in panels for p in row)
        top = top if top > 0 else 1.0
        im = None
        for r, row in enumerate(panels):
            for c, p in enumerate(row):
                im = axes[r][c].imshow(p, cmap=cmap, vmin=0.0, vmax=top, interpolation="bilinear")
        label = "counts" + (" (× total factor)" if scaling.mode == "total" else "")
    if im is not None:
        cb = fig.colorbar(im, ax=[a for row in axes for a in row], shrink=0.6)
        cb.set_label(label, fontsize=8)
        cb.ax.tick_params(labelsize=6)
    for r, (view, k) in enumerate(rows):
        cv = per_image[k][view]
        for c in range(cv.slices.shape[0]):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            _letters(ax, cv.letters, fontsize=5)
            if k == 0:
                ax.set_title(f"{cv.offsets_mm[c]:+.0f} mm", fontsize=6)
        axes[r][0].set_ylabel(f"{cv.short_name}\n{titles[k]}", fontsize=7)
    first = per_image[0]
    spacing = "; ".join(f"{first[v].short_name} {first[v].order}, {first[v].spacing_mm:.1f} mm apart" for v in views)
    how = (
        "LV frame from the mask"
        if (geometry is None and lv_mask is not None)
        else ("LV frame given" if geometry is not None else "LV frame from the first image (no mask)")
    )
    _footer(fig, f"{spacing}; {how}; {scaling.note}", width_in=float(fig.get_size_inches()[0]))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig


def _segment_overlay(ax, pm: PolarMap, size: int, means: dict[int, float] | None, scale: float) -> None:
    c = (size - 1) / 2.0
    body = len(pm.rho) - pm.cap_rings
    edges = np.concatenate([[0.0], (pm.rho[1:] + pm.rho[:-1]) / 2.0, [1.0]])
    r_cap = edges[pm.cap_rings]
    r_apical = edges[pm.cap_rings + body // 3]
    r_mid = edges[pm.cap_rings + (2 * body) // 3]
    t = np.linspace(0, 2 * np.pi, 361)
    for rr in (r_cap, r_apical, r_mid, 1.0):
        ax.plot(c + rr * c * np.cos(t), c - rr * c * np.sin(t), color="white", lw=0.8)

    def spoke(deg: float, r0: float, r1: float) -> None:
        a = np.deg2rad(deg)
        ax.plot(
            [c + r0 * c * np.cos(a), c + r1 * c * np.cos(a)],
            [c - r0 * c * np.sin(a), c - r1 * c * np.sin(a)],
            color="white",
            lw=0.8,
        )

    for deg in (45, 135, 225, 315):
        spoke(deg, r_cap, r_apical)
    for deg in (0, 60, 120, 180, 240, 300):
        spoke(deg, r_apical, 1.0)
    if means is None:
        return
    centres: dict[int, tuple[float, float]] = {17: (0.0, 0.0)}
    for k, deg in enumerate((90, 180, 270, 0)):
        centres[13 + k] = ((r_cap + r_apical) / 2, deg)
    for k, deg in enumerate((90, 150, 210, 270, 330, 30)):
        centres[7 + k] = ((r_apical + r_mid) / 2, deg)
        centres[1 + k] = ((r_mid + 1.0) / 2, deg)
    for seg, (rr, at_deg) in centres.items():
        a = np.deg2rad(at_deg)
        ax.text(
            c + rr * c * np.cos(a),
            c - rr * c * np.sin(a),
            f"{seg}\n{means[seg] / scale:.0f}",
            ha="center",
            va="center",
            fontsize=6,
            color="white",
        )


def polar_figure(
    maps: Sequence[PolarMap],
    titles: Sequence[str],
    *,
    normalize: str = "max",
    segments: bool = True,
    size: int = 256,
    panel_inches: float = 2.6,
    cmap: str = "jet",
) -> Figure:
    """Bull's-eye plots side by side on one colour scale, with the 17-segment overlay.

    ``normalize='max'`` shows each map in percent of its own maximum (the usual clinical
    display); ``'none'`` shows counts on a scale shared by all maps. Segment labels give the
    segment number and its mean (percent, or counts).
    """
    if not maps or len(maps) != len(titles):
        raise InputError("give one title per polar map")
    if normalize not in ("max", "none"):
        raise InputError("normalize must be 'max' or 'none'")
    scales = [float(np.nanmax(pm.values)) / 100.0 if normalize == "max" else 1.0 for pm in maps]
    imgs = [raster(pm, size=size) / s for pm, s in zip(maps, scales, strict=True)]
    top = 100.0 if normalize == "max" else max(float(np.nanmax(i)) for i in imgs)
    fig = Figure(figsize=(panel_inches * len(maps) + 0.8, panel_inches + 0.4), layout="constrained")
    axes = fig.subplots(1, len(maps), squeeze=False)[0]
    im = None
    for ax, img, pm, title, s in zip(axes, imgs, maps, titles, scales, strict=True):
        im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=top, interpolation="nearest")
        if segments:
            _segment_overlay(ax, pm, size, pm.segment_means(), s)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.text(0.5, -0.02, "ANT top, SEPT left", transform=ax.transAxes, ha="center", va="top", fontsize=6)
    if im is not None:
        cb = fig.colorbar(im, ax=list(axes), shrink=0.8)
        cb.set_label("% of maximum" if normalize == "max" else "counts", fontsize=8)
    return fig


def grid_figure(
    rows: Sequence[Sequence[Volume]],
    *,
    row_titles: Sequence[str],
    col_titles: Sequence[str],
    plane: str = "transaxial",
    at_mm: ArrayLike | str | None = None,
    lv_mask: NDArray[np.bool_] | None = None,
    scale: str = "column",
    cmap: str = "gray",
    panel_inches: float = 2.0,
    crop: bool = True,
    suptitle: str | None = None,
) -> Figure:
    """A grid of slices (the paper's Figs. 1, 2): one image per cell, ``rows[r][c]``.

    ``crop`` trims every panel to the region where any panel has content (above 2% of its
    maximum), with a margin, so a small object in a large field of view stays readable.

    ``scale='column'`` shares one colour scale (and bar) down each column (e.g. one noise level:
    the compensated and uncompensated images of the same counts); ``'all'`` one scale for the
    grid; ``'each'`` every panel to its own maximum; ``'total'`` every image scaled to the total
    counts of ``rows[0][0]``, then one scale. The slice goes through ``at_mm`` (world mm, or
    ``'heart'``); default: the LV centre when ``lv_mask`` (myocardium of ``rows[0][0]``'s grid)
    is given, else the first image's centre of mass. Orientation letters on every panel.
    """
    if plane not in ("transaxial", "coronal", "sagittal"):
        raise InputError("grid figures show one plane: transaxial, coronal or sagittal")
    if scale not in ("column", "all", "each", "total"):
        raise InputError("scale must be 'column', 'all', 'each' or 'total'")
    n_r, n_c = len(rows), len(rows[0]) if rows else 0
    if n_r == 0 or n_c == 0 or any(len(r) != n_c for r in rows):
        raise InputError("a grid figure needs rows of equal length")
    if len(row_titles) != n_r or len(col_titles) != n_c:
        raise InputError("one title per row and per column")
    flat = [v for row in rows for v in row]
    scaling = display_scaling(flat, scale="total" if scale == "total" else ("each" if scale == "each" else "shared"))
    if scale == "column":
        scaling = DisplayScaling(
            "shared", scaling.factors, scaling.totals, "colour scale: one per column (the panels above each colour bar)"
        )
    elif scale == "all":
        scaling = DisplayScaling(
            "shared", scaling.factors, scaling.totals, "colour scale: shared — one scale, 0 to the brightest panel"
        )
    axis = {"transaxial": 2, "coronal": 1, "sagittal": 0}[plane]
    ref_data, ref_sp, ref_or = to_ras(rows[0][0])
    point = _slice_point(rows[0][0], at_mm, lv_mask)
    idx = _index(ref_data, ref_sp, ref_or, axis, None if point is None else float(point[axis]))
    panels = [
        [_slice(to_ras(v)[0], plane, idx) * np.float32(scaling.factors[r * n_c + c]) for c, v in enumerate(row)]
        for r, row in enumerate(rows)
    ]
    if crop:
        rs, cs = _crop_box([p for row in panels for p in row])
        panels = [[p[rs, cs] for p in row] for row in panels]
    fig = Figure(
        figsize=(
            panel_inches * n_c + 1.0,
            panel_inches * n_r + (0.9 if suptitle else 0.6) + (0.5 if scale == "column" else 0.0),
        ),
        layout="constrained",
    )
    axes = fig.subplots(n_r, n_c, squeeze=False)
    sp = _plane_spacing(ref_sp, plane)
    groups = [[c] for c in range(n_c)] if scale == "column" else [list(range(n_c))]
    _show_panels(fig, axes, panels, groups, scaling, cmap=cmap, aspects=[float(sp[1] / sp[0])] * n_r)
    _label_grid(axes, [PLANE_LETTERS[plane]] * n_r, col_titles, row_titles, row_fontsize=9)
    where = (
        f"{plane} slice through the LV centre"
        if point is not None and (at_mm is None or isinstance(at_mm, str))
        else (
            f"{plane} slice through the first image's centre of mass"
            if point is None
            else f"{plane} slice through ({point[0]:.1f}, {point[1]:.1f}, {point[2]:.1f}) mm"
        )
    )
    _footer(fig, f"{where}; {scaling.note}", width_in=float(fig.get_size_inches()[0]))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig
