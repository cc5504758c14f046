"""Figures: the same slices of several images side by side, and LV polar maps (matplotlib, Agg).

Layouts follow the paper's figures: one row of panels (Figs. 1–4, 6: transaxial slices of
summed or reconstructed images), or three rows for orthogonal views; one colour scale shared by
all panels, with a colour bar, so intensities compare at a glance. Display orientation is
radiological: transaxial slices are seen from the feet (anterior up, the patient's right on the
left); coronal from the front (superior up, right on the left); sagittal from the patient's
left (superior up, anterior on the left).

Functions return a ``matplotlib.figure.Figure`` (no pyplot state, no file I/O); write it with
``gcomreg.io.tables.save_figure``. Pixel size = ``figsize × dpi``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError
from gcomreg.report.polar import PolarMap, raster
from gcomreg.volume import Volume

__all__ = ["PLANES", "grid_figure", "polar_figure", "slices_figure", "to_ras"]

PLANES = ("transaxial", "coronal", "sagittal", "orthogonal")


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


def _slice(data: NDArray[np.float32], plane: str, idx: int) -> NDArray[np.float32]:
    """A 2-D slice in display orientation (row 0 at the top of the panel)."""
    if plane == "transaxial":  # rows: anterior at top; columns: patient's right on the left
        return data[::-1, ::-1, idx].T
    if plane == "coronal":  # rows: superior at top; columns: right on the left
        return data[::-1, idx, ::-1].T
    if plane == "sagittal":  # rows: superior at top; columns: anterior on the left
        return data[idx, ::-1, ::-1].T
    raise InputError(f"unknown plane {plane!r}; choose from {', '.join(PLANES)}")


def _crop_box(panels: Sequence[NDArray[np.float32]], *, level: float = 0.02,
              margin: float = 0.15) -> tuple[slice, slice]:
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


def _index(data: NDArray[np.float32], spacing: NDArray[np.float64], origin: NDArray[np.float64],
           axis: int, at_mm: float | None) -> int:
    n = data.shape[axis]
    if at_mm is None:
        w = np.clip(data, 0, None).astype(np.float64)
        prof = w.sum(axis=tuple(a for a in range(3) if a != axis))
        c = float((np.arange(n) * prof).sum() / prof.sum()) if prof.sum() > 0 else (n - 1) / 2
        return round(c)
    return int(np.clip(round((at_mm - origin[axis]) / spacing[axis]), 0, n - 1))


def slices_figure(
    volumes: Sequence[Volume],
    titles: Sequence[str],
    *,
    plane: str = "transaxial",
    at_mm: ArrayLike | None = None,
    vmax: float | None = None,
    cmap: str = "gray",
    panel_inches: float = 2.5,
    crop: bool = False,
    suptitle: str | None = None,
) -> Figure:
    """The same slice of several images side by side, one shared colour scale.

    ``crop`` trims each row of panels to where any of them has content (with a margin).

    ``at_mm`` is the world position (x, y, z mm) the slices go through (default: the centre of
    mass of the first image). ``plane='orthogonal'`` shows transaxial, coronal and sagittal rows.
    """
    if not volumes or len(volumes) != len(titles):
        raise InputError("give one title per image")
    if plane not in PLANES:
        raise InputError(f"unknown plane {plane!r}; choose from {', '.join(PLANES)}")
    ras = [to_ras(v) for v in volumes]
    ref_data, ref_sp, ref_or = ras[0]
    point = None if at_mm is None else np.asarray(at_mm, dtype=float)
    planes = ("transaxial", "coronal", "sagittal") if plane == "orthogonal" else (plane,)
    axis_of = {"transaxial": 2, "coronal": 1, "sagittal": 0}
    panels: list[list[NDArray[np.float32]]] = []
    for pl in planes:
        ax_i = axis_of[pl]
        idx = _index(ref_data, ref_sp, ref_or, ax_i, None if point is None else float(point[ax_i]))
        row = []
        for data, _, _ in ras:
            if data.shape != ref_data.shape:
                raise InputError("images shown side by side must share one grid")
            row.append(_slice(data, pl, idx))
        panels.append(row)
    if crop:
        panels = [[p[rs, cs] for p in row] for row, (rs, cs) in
                  ((row, _crop_box(row)) for row in panels)]
    top = vmax if vmax is not None else max(float(np.max(p)) for row in panels for p in row)
    top = top if top > 0 else 1.0
    n = len(volumes)
    fig = Figure(figsize=(panel_inches * n + 0.8, panel_inches * len(planes) + (0.5 if suptitle else 0.2)),
                 layout="constrained")
    axes = fig.subplots(len(planes), n, squeeze=False)
    im = None
    for r, pl in enumerate(planes):
        for c in range(n):
            ax = axes[r][c]
            img = panels[r][c]
            sp = ref_sp[[0, 1]] if pl == "transaxial" else (ref_sp[[0, 2]] if pl == "coronal" else ref_sp[[1, 2]])
            im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=top, interpolation="nearest",
                           aspect=float(sp[1] / sp[0]))
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(pl, fontsize=8)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8)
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
        ax.plot([c + r0 * c * np.cos(a), c + r1 * c * np.cos(a)], [c - r0 * c * np.sin(a), c - r1 * c * np.sin(a)],
                color="white", lw=0.8)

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
        ax.text(c + rr * c * np.cos(a), c - rr * c * np.sin(a), f"{seg}\n{means[seg] / scale:.0f}",
                ha="center", va="center", fontsize=6, color="white")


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
    at_mm: ArrayLike | None = None,
    scale: str = "column",
    cmap: str = "gray",
    panel_inches: float = 2.0,
    crop: bool = True,
    suptitle: str | None = None,
) -> Figure:
    """A grid of slices (the paper's Figs. 1, 2): one image per cell, ``rows[r][c]``.

    ``crop`` trims every panel to the region where any panel has content (above 2% of its
    maximum), with a margin, so a small object in a large field of view stays readable.

    ``scale='column'`` shares one colour scale down each column (e.g. one noise level: the
    compensated and uncompensated images of the same counts); ``'all'`` one scale for the grid.
    The slice goes through ``at_mm`` (default: the first image's centre of mass).
    """
    if plane not in ("transaxial", "coronal", "sagittal"):
        raise InputError("grid figures show one plane: transaxial, coronal or sagittal")
    if scale not in ("column", "all"):
        raise InputError("scale must be 'column' or 'all'")
    n_r, n_c = len(rows), len(rows[0]) if rows else 0
    if n_r == 0 or n_c == 0 or any(len(r) != n_c for r in rows):
        raise InputError("a grid figure needs rows of equal length")
    if len(row_titles) != n_r or len(col_titles) != n_c:
        raise InputError("one title per row and per column")
    axis = {"transaxial": 2, "coronal": 1, "sagittal": 0}[plane]
    ref_data, ref_sp, ref_or = to_ras(rows[0][0])
    point = None if at_mm is None else np.asarray(at_mm, dtype=float)
    idx = _index(ref_data, ref_sp, ref_or, axis, None if point is None else float(point[axis]))
    panels = [[_slice(to_ras(v)[0], plane, idx) for v in row] for row in rows]
    if crop:
        rs, cs = _crop_box([p for row in panels for p in row])
        panels = [[p[rs, cs] for p in row] for row in panels]
    col_top = [max(float(np.max(panels[r][c])) for r in range(n_r)) or 1.0 for c in range(n_c)]
    if scale == "all":
        col_top = [max(col_top)] * n_c
    fig = Figure(figsize=(panel_inches * n_c + 0.6, panel_inches * n_r + (0.5 if suptitle else 0.2)),
                 layout="constrained")
    axes = fig.subplots(n_r, n_c, squeeze=False)
    sp = ref_sp[[0, 1]] if plane == "transaxial" else (ref_sp[[0, 2]] if plane == "coronal" else ref_sp[[1, 2]])
    for r in range(n_r):
        for c in range(n_c):
            ax = axes[r][c]
            ax.imshow(panels[r][c], cmap=cmap, vmin=0.0, vmax=col_top[c], interpolation="nearest",
                      aspect=float(sp[1] / sp[0]))
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(col_titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(row_titles[r], fontsize=9)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig
