"""Figures of a dynamic series' motion: traces over time, and errors against counts (Agg, no file I/O).

:func:`motion_traces_figure` draws, for every frame, the three translations (mm, about the
reference centre of mass) and the three Euler angles (deg, ``R = Rz·Ry·Rx``), and the framewise
displacement (mm), against the frame's mid-time (s; the frame index without times), each frame a
step over its duration. Frames whose motion is not their own estimate are marked: *carried* (the
early-frame rule: the motion of the nearest reliable frame) shaded grey, *excluded* hatched, the
reference frame with a vertical line. Write the figure with ``gcomreg.io.tables.save_figure``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError

__all__ = ["error_counts_figure", "motion_traces_figure", "tac_figure"]

_AXES = ("x", "y", "z")
_COLORS = ("tab:red", "tab:green", "tab:blue")


def motion_traces_figure(
    params: ArrayLike,
    *,
    start_s: ArrayLike | None = None,
    duration_s: ArrayLike | None = None,
    statuses: Sequence[str] | None = None,
    framewise_displacement_mm: ArrayLike | None = None,
    title: str = "Head motion per frame (frame relative to the reference)",
) -> Figure:
    """The motion traces of ``params`` (``(n, 6)``: trans x, y, z in mm, rot x, y, z in radians)."""
    p = np.asarray(params, dtype=np.float64).reshape(-1, 6)
    n = len(p)
    if n == 0:
        raise InputError("no frame to plot")
    if start_s is not None and duration_s is not None:
        t0 = np.asarray(start_s, dtype=np.float64)
        t1 = t0 + np.asarray(duration_s, dtype=np.float64)
        xlabel = "time (s)"
    else:
        t0 = np.arange(n, dtype=np.float64) - 0.5
        t1 = t0 + 1.0
        xlabel = "frame"
    st = list(statuses) if statuses is not None else ["estimated"] * n
    rows = 3 if framewise_displacement_mm is not None else 2
    fig = Figure(figsize=(9.0, 2.4 * rows + 0.6))
    axes = fig.subplots(rows, 1, sharex=True)

    def steps(y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        xs = np.column_stack([t0, t1]).reshape(-1)
        return xs, np.repeat(y, 2)

    for i in range(3):
        axes[0].plot(*steps(p[:, i]), color=_COLORS[i], lw=1.2, label=f"trans_{_AXES[i]}")
        axes[1].plot(*steps(np.degrees(p[:, 3 + i])), color=_COLORS[i], lw=1.2, label=f"rot_{_AXES[i]}")
    axes[0].set_ylabel("translation (mm)")
    axes[1].set_ylabel("rotation (deg)")
    if framewise_displacement_mm is not None:
        fd = np.asarray(framewise_displacement_mm, dtype=np.float64)
        axes[2].plot(*steps(np.nan_to_num(fd, nan=0.0)), color="k", lw=1.2, label="framewise displacement")
        axes[2].set_ylabel("FD (mm)")
    handles = []
    for ax in axes:
        for k in range(n):
            if st[k] == "carried":
                ax.axvspan(t0[k], t1[k], color="0.85", lw=0, zorder=0)
            elif st[k] == "excluded":
                ax.axvspan(t0[k], t1[k], facecolor="none", edgecolor="0.5", hatch="///", lw=0, zorder=0)
            elif st[k] == "reference":
                ax.axvline(0.5 * (t0[k] + t1[k]), color="k", ls=":", lw=1.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7, ncol=3)
    if "carried" in st:
        handles.append(Patch(color="0.85", label="carried (early-frame rule: motion of the nearest reliable frame)"))
    if "excluded" in st:
        handles.append(Patch(facecolor="none", edgecolor="0.5", hatch="///", label="excluded"))
    if handles:
        fig.legend(handles=handles, loc="lower center", fontsize=7, ncol=len(handles), frameon=False)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.04 if handles else 0, 1, 0.97))
    return fig


def error_counts_figure(
    series: dict[str, tuple[ArrayLike, ArrayLike]],
    *,
    threshold_counts: float | None = None,
    goal_mm: float | None = None,
    title: str = "Per-frame error against the frame's counts",
) -> Figure:
    """Mean displacement error (mm) of every frame against its counts (log scale), one marker series
    per method (``series[name] = (counts, errors_mm)``); the goal's count threshold and error line
    dashed."""
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.subplots()
    markers = "osd^v<>px*"
    for i, (name, (c, e)) in enumerate(series.items()):
        ax.scatter(
            np.asarray(c, float), np.asarray(e, float), s=12, marker=markers[i % len(markers)], label=name, alpha=0.7
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    if threshold_counts is not None:
        ax.axvline(threshold_counts, color="k", ls="--", lw=0.8)
    if goal_mm is not None:
        ax.axhline(goal_mm, color="k", ls="--", lw=0.8)
    ax.set_xlabel("frame counts")
    ax.set_ylabel("mean displacement error (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def tac_figure(
    time_min: ArrayLike,
    curves: dict[str, dict[str, ArrayLike]],
    *,
    regions: Sequence[str],
    title: str = "Region time-activity curves",
) -> Figure:
    """One panel per region: each curve set (``curves[label][region]``, e.g. motion-free, uncorrected,
    corrected) against the frames' mid-times ``time_min`` (minutes); the first set solid black."""
    t = np.asarray(time_min, dtype=np.float64)
    fig = Figure(figsize=(4.5 * len(regions), 4.0))
    axes = np.atleast_1d(fig.subplots(1, len(regions)))
    styles = ("k-", "r:", "b--", "g-.", "m-", "c--")
    for ax, region in zip(axes, regions, strict=True):
        for i, (label, c) in enumerate(curves.items()):
            ax.plot(
                t,
                np.asarray(c[region], dtype=np.float64),
                styles[i % len(styles)],
                lw=1.5 if i == 0 else 1.2,
                label=label,
            )
        ax.set_xlabel("time (min)")
        ax.set_ylabel("region mean (image units)")
        ax.set_title(region.replace("_", " "), fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
