"""Post-reconstruction motion compensation: move every frame back and sum (paper sec. II.A, Fig. 1, 3, 6).

Frame ``k`` was acquired with the object moved by ``M_k`` (reference point → frame point, world
mm). Moving it back onto the reference grid samples it at ``M_k·x`` for every reference voxel
centre ``x`` (``gcomreg.resample``); the compensated sum is ``Σ_k frame_k(M_k·x)``. The paper
moves images with 3-D Gaussian interpolation (its ref. [20]), the default here; trilinear and
cubic B-spline are available. Without compensation the frames are summed as they are. All
frames must be on one grid.

Counts: the interpolations are normalised, so a rigid motion keeps the total counts of an object
that stays inside the field of view (within about 0.5% for Gaussian and trilinear interpolation,
tested); ``SumResult`` reports the totals before and after.

Field of view (docs/conventions.md, "Field of view"): a reference voxel ``x`` is *covered* by
frame ``k`` when ``M_k·x`` lies inside frame ``k``'s field of view and grid (one voxel inside,
for the interpolations that read a 3x3x3 neighbourhood). Where every frame covers ``x`` the sum is
the plain ``Σ_k frame_k(M_k·x)``; where only some do, it is their sum scaled by ``n / (number
covering)``: what was not measured is not counted as zero activity. Outside the reference grid's
own field of view the sum is 0, and the result carries that field of view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import InputError
from gcomreg.estimate.overlap import move_back
from gcomreg.motion import RigidMotion
from gcomreg.resample import GAUSSIAN_SIGMA_VOX, INTERPOLATIONS, KEPT_COUNTS_WARN, warn_counts_outside
from gcomreg.volume import Volume, check_same_grid

__all__ = [
    "KEPT_COUNTS_WARN",
    "CorrectedSeries",
    "SumResult",
    "correct_series",
    "move_back",
    "sum_frames",
    "warn_counts_outside",
]


@dataclass(frozen=True)
class SumResult:
    """The summed image (on the reference grid) and the counts of every frame before/after moving."""

    image: Volume
    counts_in: tuple[float, ...]  # Σ of each input frame
    counts_moved: tuple[float, ...]  # Σ of each frame after moving it onto the reference grid
    compensated: bool
    interp: str
    covered_by_all: float = 1.0  # share of the covered voxels that every frame covers

    @property
    def count_change(self) -> float:
        """Relative change of the total counts caused by moving the frames."""
        a, b = sum(self.counts_in), sum(self.counts_moved)
        return (b - a) / a if a else 0.0


def sum_frames(
    frames: list[Volume],
    motions: list[RigidMotion] | None,
    *,
    reference: Volume | None = None,
    interp: str = "gaussian",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> SumResult:
    """Sum ``frames`` on the reference grid, each moved back by its motion (``None``: no compensation).

    All frames must be on one grid (shape and affine); ``reference`` (default: the first frame)
    must be on it too. Reconstructions of one acquisition protocol are; resample first if not.
    A frame whose move leaves most of its counts outside the grid is warned about
    (:func:`warn_counts_outside`).
    """
    if not frames:
        raise InputError("no frames to sum")
    if interp not in INTERPOLATIONS:
        raise InputError(f"unknown interpolation {interp!r}; choose from {', '.join(INTERPOLATIONS)}")
    grid = reference if reference is not None else frames[0]
    if motions is not None and len(motions) != len(frames):
        raise InputError(f"{len(frames)} frames but {len(motions)} motions")
    for k, f in enumerate(frames):
        check_same_grid(grid, f, what=f"reference grid and frame {k}")
    total: NDArray[np.float64] = np.zeros(grid.shape, dtype=np.float64)
    cover = np.zeros(grid.shape, dtype=np.float64)
    counts_in, counts_moved = [], []
    for k, f in enumerate(frames):
        m = motions[k] if motions is not None else None
        moved, covered = move_back(f, grid, m, interp=interp, gaussian_sigma_vox=gaussian_sigma_vox, threads=threads)
        counts_in.append(float(f.data.sum(dtype=np.float64)))
        counts_moved.append(float(moved.sum(dtype=np.float64)))
        if m is not None:
            warn_counts_outside(f"frame {k}", counts_in[-1], counts_moved[-1], m)
        total += moved
        cover += covered
    n = len(frames)
    partial = (cover > 0) & (cover < n)
    total[partial] *= n / cover[partial]
    return SumResult(
        image=grid.with_data(total.astype(np.float32)),
        counts_in=tuple(counts_in),
        counts_moved=tuple(counts_moved),
        compensated=motions is not None,
        interp=interp,
        covered_by_all=float(np.count_nonzero(cover == n)) / max(float(np.count_nonzero(cover)), 1.0),
    )


@dataclass(frozen=True)
class CorrectedSeries:
    """Every frame of a series moved back onto the reference grid (``frames``, in frame order), and
    their duration-weighted mean ``summed`` (``Σ d_k·frame_k / Σ d_k``: the image a static scan over
    the same time gives, in the frames' units) or, without durations, their plain sum."""

    frames: tuple[Volume, ...]
    summed: Volume
    weighting: str  # "duration" or "none"
    counts_in: tuple[float, ...]
    counts_moved: tuple[float, ...]


def correct_series(
    frames: list[Volume],
    motions: list[RigidMotion],
    *,
    durations_s: NDArray[np.float64] | list[float] | None = None,
    reference: Volume | None = None,
    interp: str = "gaussian",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> CorrectedSeries:
    """Move every frame of a dynamic series back by its motion (reference → frame, world mm) onto the
    reference grid (default: the first frame's), and sum them: duration-weighted
    (``Σ d_k·f_k / Σ d_k``) when ``durations_s`` are given — frames of a concentration (Bq/mL) are
    means over their duration — else a plain sum. A frame whose motion is the identity is kept as
    it is (no interpolation); one whose move leaves most counts outside the grid is warned about.
    Each corrected frame is 0 where its field of view does not cover the reference grid after its
    move; the sum there comes from the frames that cover it (:func:`move_back`)."""
    if not frames:
        raise InputError("no frames to correct")
    if len(motions) != len(frames):
        raise InputError(f"{len(frames)} frames but {len(motions)} motions")
    if interp not in INTERPOLATIONS:
        raise InputError(f"unknown interpolation {interp!r}; choose from {', '.join(INTERPOLATIONS)}")
    grid = reference if reference is not None else frames[0]
    for k, f in enumerate(frames):
        check_same_grid(grid, f, what=f"reference grid and frame {k}")
    w = None
    if durations_s is not None:
        w = np.asarray(durations_s, dtype=np.float64).reshape(-1)
        if len(w) != len(frames) or not np.all(w > 0):
            raise InputError(f"{len(frames)} frames need {len(frames)} positive durations")
    out, cin, cmov = [], [], []
    total = np.zeros(grid.shape, dtype=np.float64)
    cover = np.zeros(grid.shape, dtype=np.float64)
    weights = np.ones(len(frames)) if w is None else w
    for k, (f, m) in enumerate(zip(frames, motions, strict=True)):
        moved, covered = move_back(f, grid, m, interp=interp, gaussian_sigma_vox=gaussian_sigma_vox, threads=threads)
        cin.append(float(f.data.sum(dtype=np.float64)))
        cmov.append(float(moved.sum(dtype=np.float64)))
        warn_counts_outside(f"frame {k}", cin[-1], cmov[-1], m)
        out.append(grid.with_data(moved))
        total += moved * weights[k]
        cover += covered * weights[k]
    # Where a frame's field of view does not cover a voxel, the others' weights stand in for it
    # (module docstring, "Field of view"): Σ w_k f_k over the covering frames, scaled to Σ w_k.
    full = float(weights.sum())
    seen = cover > 0
    total[seen] *= full / cover[seen]
    if w is not None:
        total /= full
    return CorrectedSeries(
        frames=tuple(out),
        summed=grid.with_data(total.astype(np.float32)),
        weighting="none" if w is None else "duration",
        counts_in=tuple(cin),
        counts_moved=tuple(cmov),
    )
