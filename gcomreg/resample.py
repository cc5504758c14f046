"""Moving images with a rigid motion: trilinear, cubic B-spline and 3-D Gaussian interpolation.

Direction (docs/conventions.md): to bring a moving image onto a reference grid
we **sample the moving image at M·x** for every reference voxel centre ``x``
(world mm, RAS+), so ``resample(moving, motion=M)`` ≈ reference. In voxel
indices this is ``ijk_moving = A_m⁻¹ · M · A_r · ijk_reference``.

Interpolation kernels
---------------------
``nearest``, ``linear`` (trilinear, 8 taps), ``cubic`` (cubic B-spline with its
prefilter, scipy.ndimage order 3): through ``scipy.ndimage.affine_transform``,
split into slabs on a thread pool. Samples falling outside the input are 0 with
nothing interpolated across the edge: a sample point outside ``[0, n − 1]`` along
any axis is 0 (scipy's ``constant`` mode; the explicit linear matrix below does the same).

``gaussian``: 3-D Gaussian interpolation (Feng et al., IEEE TMI 25(7), 2006,
the paper's ref. [20]): the value at a sample point ``y`` (continuous voxel
index) is the Gaussian-weighted mean of the 3x3x3 voxels around the voxel
nearest to ``y``, weights ``exp(−|y − k|² / 2σ²)`` (distances in voxels)
normalised to sum to one, voxels outside the grid counting as zeros. The
weights factor into three 1-D kernels, so the normalised 27-tap kernel is a
tensor product, like trilinear. The width is not stated in the TNS paper; the
default ``σ = 0.4247`` voxel (FWHM one voxel) is this project's choice.

For motion-modelled reconstruction the exact transposes are needed, so both
``linear`` and ``gaussian`` are also available as explicit sparse matrices
(:func:`interpolation_matrix`), whose ``.T`` is the adjoint.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import default_threads, slabs, thread_map
from gcomreg.errors import MethodWarning
from gcomreg.geometry import fwhm_to_sigma
from gcomreg.motion import RigidMotion
from gcomreg.volume import Volume

__all__ = [
    "GAUSSIAN_SIGMA_VOX",
    "INTERPOLATIONS",
    "KEPT_COUNTS_WARN",
    "VoxelMap",
    "interpolation_matrix",
    "move_image",
    "resample",
    "resample_onto",
    "resample_volume",
    "voxel_map",
    "warn_counts_outside",
]

INTERPOLATIONS = ("nearest", "linear", "cubic", "gaussian")

#: Default width of the 3-D Gaussian interpolation kernel: FWHM = 1 voxel.
GAUSSIAN_SIGMA_VOX = float(fwhm_to_sigma(1.0))

_ORDER = {"nearest": 0, "linear": 1, "cubic": 3}


@dataclass(frozen=True)
class VoxelMap:
    """``ijk_in = matrix @ ijk_out + offset``: the voxel-index form of a resampling."""

    matrix: NDArray[np.float64]
    offset: NDArray[np.float64]

    def strided(self, stride: int) -> VoxelMap:
        """The map for an output grid that keeps every ``stride``-th voxel of each axis."""
        return VoxelMap(self.matrix * float(stride), self.offset)

    def shifted(self, start: tuple[int, int, int]) -> VoxelMap:
        """The map for an output block that starts at output voxel ``start``."""
        return VoxelMap(self.matrix, self.offset + self.matrix @ np.asarray(start, dtype=float))


def voxel_map(
    *,
    reference_affine: ArrayLike,
    moving_affine: ArrayLike,
    motion: RigidMotion | None = None,
) -> VoxelMap:
    """Voxel-index map from reference-grid voxels to the moving image's voxels.

    ``ijk_moving = A_m⁻¹ · M · A_r · ijk_reference`` (M: reference point → moving point).
    """
    m = np.eye(4) if motion is None else motion.matrix
    t = np.linalg.inv(np.asarray(moving_affine, dtype=float)) @ m @ np.asarray(reference_affine, dtype=float)
    return VoxelMap(t[:3, :3], t[:3, 3])


def resample(
    moving: NDArray[np.floating],
    vmap: VoxelMap,
    *,
    output_shape: tuple[int, int, int],
    interp: str = "linear",
    stride: int = 1,
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
    spline_coefficients: NDArray[np.floating] | None = None,
) -> NDArray[np.float32]:
    """Sample ``moving`` at ``vmap`` (output voxel → input voxel) on an output grid.

    ``stride > 1`` samples only every ``stride``-th output voxel along each axis
    (output shape ``ceil(shape / stride)``), an exact sub-lattice of the full
    result. For ``cubic``, precomputed ``spline_coefficients``
    (``scipy.ndimage.spline_filter(moving, 3, mode='constant')``) may be
    passed to avoid recomputing the prefilter.
    """
    if interp not in INTERPOLATIONS:
        raise ValueError(f"unknown interpolation {interp!r}; choose from {', '.join(INTERPOLATIONS)}")
    vm = vmap.strided(stride) if stride != 1 else vmap
    out_shape = tuple(-(-int(n) // stride) for n in output_shape)
    n_threads = default_threads() if threads is None else threads
    if interp == "gaussian":
        return _gaussian_gather(
            np.asarray(moving, dtype=np.float32),
            vm,
            out_shape,  # type: ignore[arg-type]
            gaussian_sigma_vox,
            n_threads,
        )
    order = _ORDER[interp]
    src = moving
    prefilter = False
    if order > 1:
        src = (
            spline_coefficients
            if spline_coefficients is not None
            else ndi.spline_filter(np.asarray(moving, dtype=np.float32), order, output=np.float32, mode="constant")
        )
    out = np.empty(out_shape, dtype=np.float32)
    parts = list(slabs(out_shape[0], n_threads if out_shape[0] * out_shape[1] > 4096 else 1))

    def work(s: slice) -> None:
        sub = vm.shifted((s.start, 0, 0))
        ndi.affine_transform(
            src,
            sub.matrix,
            offset=sub.offset,
            output_shape=(s.stop - s.start, *out_shape[1:]),
            output=out[s],
            order=order,
            mode="constant",
            cval=0.0,
            prefilter=prefilter,
        )

    thread_map(work, parts, threads=n_threads)
    return out


def resample_volume(
    moving: NDArray[np.floating],
    *,
    moving_affine: ArrayLike,
    reference_shape: tuple[int, int, int],
    reference_affine: ArrayLike,
    motion: RigidMotion | None,
    interp: str = "linear",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> NDArray[np.float32]:
    """Bring ``moving`` onto the reference grid: sample it at ``M·x`` for each reference voxel ``x``."""
    vm = voxel_map(reference_affine=reference_affine, moving_affine=moving_affine, motion=motion)
    return resample(
        moving,
        vm,
        output_shape=reference_shape,
        interp=interp,
        gaussian_sigma_vox=gaussian_sigma_vox,
        threads=threads,
    )


def resample_onto(
    moving: Volume,
    grid: Volume,
    *,
    motion: RigidMotion | None,
    interp: str = "linear",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> NDArray[np.float32]:
    """:func:`resample_volume` of the volume ``moving`` onto the grid of the volume ``grid``: each
    voxel centre ``x`` of ``grid`` (world mm) takes ``moving`` sampled at ``M·x``, ``M`` = ``motion``
    (reference points → moving points, world mm; ``None``: the identity). ``interp``,
    ``gaussian_sigma_vox`` (voxels) and ``threads`` as :func:`resample_volume`."""
    return resample_volume(
        moving.data,
        moving_affine=moving.affine,
        reference_shape=grid.shape,
        reference_affine=grid.affine,
        motion=motion,
        interp=interp,
        gaussian_sigma_vox=gaussian_sigma_vox,
        threads=threads,
    )


def move_image(
    image: NDArray[np.floating],
    *,
    affine: ArrayLike,
    motion: RigidMotion,
    interp: str = "linear",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> NDArray[np.float32]:
    """The content of ``image`` moved by ``motion``, on the same grid (``affine``: voxel → world mm).

    The point at ``x`` goes to ``M·x`` (reference point → moving point), so the moved image at
    ``y`` is ``image(M⁻¹·y)``: this puts an image given in the reference pose (a μ-map from one
    CT, an activity map) into the moving pose. It is the inverse direction of
    :func:`resample_volume`, which brings a moving image back onto the reference.

    ``linear`` (trilinear, the default) conserves values: inside a uniform region the moved
    image holds exactly the region's value, and only voxels within one voxel of an edge mix
    the two sides (partial-volume weights summing to 1); nothing is blurred beyond those edge
    voxels, and no overshoot (the moved values lie between the neighbouring input values).
    Content moved beyond the grid is lost and the space it leaves is 0 (scipy's ``constant``
    mode). ``gaussian`` adds the 3-D Gaussian kernel's smoothing (σ ``gaussian_sigma_vox``);
    ``cubic`` can overshoot at edges (negative μ) and is not recommended for μ-maps.

    >>> a = np.eye(4); img = np.zeros((5, 5, 5), np.float32); img[1, 2, 2] = 1.0
    >>> moved = move_image(img, affine=a, motion=RigidMotion.from_translation((2.0, 0.0, 0.0)))
    >>> [int(i) for i in np.argwhere(moved > 0.5)[0]]
    [3, 2, 2]
    """
    x = np.asarray(image)
    if x.ndim != 3:
        raise ValueError(f"move_image needs a 3-D image, got shape {x.shape}")
    shape = (int(x.shape[0]), int(x.shape[1]), int(x.shape[2]))
    return resample_volume(
        x,
        moving_affine=affine,
        reference_shape=shape,
        reference_affine=affine,
        motion=motion.inverse(),
        interp=interp,
        gaussian_sigma_vox=gaussian_sigma_vox,
        threads=threads,
    )


def _gaussian_gather(
    moving: NDArray[np.float32], vm: VoxelMap, out_shape: tuple[int, int, int], sigma: float, threads: int
) -> NDArray[np.float32]:
    """3-D Gaussian interpolation by 27 gathers (the same values as ``interpolation_matrix``)."""
    padded = np.pad(moving, 2)  # zeros around the grid: the taps of any point near it read 0
    flat = padded.ravel()
    n_in = np.array(moving.shape, dtype=np.int64)
    st = (int(padded.shape[1] * padded.shape[2]), int(padded.shape[2]), 1)
    out = np.empty(out_shape, dtype=np.float32)
    ny, nz = out_shape[1], out_shape[2]
    jj, kk = np.meshgrid(np.arange(ny, dtype=np.float64), np.arange(nz, dtype=np.float64), indexing="ij")
    planes_per_chunk = max(1, (1 << 17) // max(ny * nz, 1))

    def work(s: slice) -> None:
        for i0 in range(s.start, s.stop, planes_per_chunk):
            i1 = min(i0 + planes_per_chunk, s.stop)
            ii = np.repeat(np.arange(i0, i1, dtype=np.float64), ny * nz)
            ijk = np.column_stack([ii, np.tile(jj.ravel(), i1 - i0), np.tile(kk.ravel(), i1 - i0)])
            y = ijk @ vm.matrix.T + vm.offset
            base = np.rint(y)
            d = y - base
            # 1-D weights for taps -1, 0, +1 on each axis, normalised (n, 3 axes, 3 taps).
            w = np.exp(-((d[:, :, None] - np.array([-1.0, 0.0, 1.0])) ** 2) / (2.0 * sigma * sigma))
            w /= w.sum(axis=2, keepdims=True)
            b = base.astype(np.int64)
            far = np.any((b < -1) | (b > n_in), axis=1)  # every tap outside the grid
            b[far] = 0
            w[far] = 0.0
            w32 = np.ascontiguousarray(w.transpose(1, 2, 0), dtype=np.float32)  # (axis, tap, n)
            lin0 = (b[:, 0] + 2) * st[0] + (b[:, 1] + 2) * st[1] + (b[:, 2] + 2)
            acc = np.zeros(len(y), dtype=np.float32)
            for o1 in range(3):
                l1 = lin0 + (o1 - 1) * st[0]
                w1 = w32[0, o1]
                for o2 in range(3):
                    l12 = l1 + (o2 - 1) * st[1]
                    w12 = w1 * w32[1, o2]
                    for o3 in range(3):
                        acc += w12 * w32[2, o3] * flat[l12 + (o3 - 1)]
            out[i0:i1] = acc.reshape(i1 - i0, ny, nz)

    thread_map(work, list(slabs(out_shape[0], threads)), threads=threads)
    return out


def _axis_weights_linear(y: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    base = np.floor(y)
    f = y - base
    idx = base.astype(np.int64)[..., None] + np.array([0, 1])
    w = np.stack([1.0 - f, f], axis=-1)
    return idx, w


def _axis_weights_gaussian(y: NDArray[np.float64], sigma: float) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    base = np.rint(y)
    idx = base.astype(np.int64)[..., None] + np.array([-1, 0, 1])
    d = y[..., None] - idx
    w = np.exp(-(d * d) / (2.0 * sigma * sigma))
    w /= w.sum(axis=-1, keepdims=True)
    return idx, w


def interpolation_matrix(
    *,
    input_shape: tuple[int, int, int],
    output_shape: tuple[int, int, int],
    vmap: VoxelMap,
    interp: str = "gaussian",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    chunk: int = 1 << 18,
) -> sp.csr_matrix:
    """Sparse ``(n_out, n_in)`` float32 matrix ``W`` with ``W @ x.ravel()`` = ``x`` sampled at ``vmap``.

    ``interp`` is ``linear`` (8 taps, identical to ``resample(..., 'linear')``: a sample
    outside ``[0, n − 1]`` on any axis is 0) or ``gaussian`` (27 taps, normalised; see the
    module docstring; taps outside the grid count as zeros).
    ``W.T`` is the exact adjoint, used by motion-modelled back projection.
    """
    if interp not in ("linear", "gaussian"):
        raise ValueError("interpolation_matrix supports 'linear' and 'gaussian'")
    nin = np.asarray(input_shape, dtype=np.int64)
    n_out = int(np.prod(output_shape))
    taps = 8 if interp == "linear" else 27
    k = 2 if interp == "linear" else 3
    rows_all: list[NDArray[np.int32]] = []
    cols_all: list[NDArray[np.int32]] = []
    vals_all: list[NDArray[np.float32]] = []
    strides_in = np.array([nin[1] * nin[2], nin[2], 1], dtype=np.int64)
    for start in range(0, n_out, chunk):
        stop = min(n_out, start + chunk)
        flat = np.arange(start, stop, dtype=np.int64)
        ijk = np.stack(np.unravel_index(flat, output_shape), axis=-1).astype(np.float64)
        y = ijk @ vmap.matrix.T + vmap.offset
        if interp == "linear":
            idx, w = _axis_weights_linear(y)
        else:
            idx, w = _axis_weights_gaussian(y, gaussian_sigma_vox)
        # idx, w: (n, 3 axes, k taps). Tensor product over the three axes.
        ii = idx[:, 0, :, None, None]
        jj = idx[:, 1, None, :, None]
        kk = idx[:, 2, None, None, :]
        ww = w[:, 0, :, None, None] * w[:, 1, None, :, None] * w[:, 2, None, None, :]
        inside = (ii >= 0) & (ii < nin[0]) & (jj >= 0) & (jj < nin[1]) & (kk >= 0) & (kk < nin[2])
        if interp == "linear":  # scipy's 'constant' mode: no sample beyond the edge voxels
            valid = np.all((y >= 0) & (y <= nin - 1), axis=1)
            inside = inside & valid[:, None, None, None]
        cols = ii * strides_in[0] + jj * strides_in[1] + kk * strides_in[2]
        shape = (len(flat), k, k, k)
        inside = np.broadcast_to(inside, shape).reshape(len(flat), taps)
        cols = np.broadcast_to(cols, shape).reshape(len(flat), taps)
        ww = ww.reshape(len(flat), taps)
        keep = inside & (ww > 0)
        rows = np.broadcast_to(flat[:, None], keep.shape)[keep]
        rows_all.append(rows.astype(np.int32))
        cols_all.append(cols[keep].astype(np.int32))
        vals_all.append(ww[keep].astype(np.float32))
    rows = np.concatenate(rows_all) if rows_all else np.zeros(0, np.int32)
    cols = np.concatenate(cols_all) if cols_all else np.zeros(0, np.int32)
    vals = np.concatenate(vals_all) if vals_all else np.zeros(0, np.float32)
    # Rows are generated in order, so build CSR directly from row counts.
    indptr = np.zeros(n_out + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_out), out=indptr[1:])
    return sp.csr_matrix((vals, cols, indptr), shape=(n_out, int(np.prod(input_shape))))


#: A moved frame (or motion state) that keeps less than this fraction of its counts inside the
#: grid gets a warning: most of the object left the field of view, which a real patient motion
#: does not do; the motion is most likely wrong (units, direction, the wrong file).
KEPT_COUNTS_WARN = 0.5


def warn_counts_outside(what: str, counts_before: float, counts_after: float, motion: RigidMotion) -> None:
    """Warn (MethodWarning) when moving ``what`` by ``motion`` kept less than
    :data:`KEPT_COUNTS_WARN` of its counts on the grid."""
    if not counts_before > 0:
        return
    kept = counts_after / counts_before
    if kept < KEPT_COUNTS_WARN:
        shift = float(np.linalg.norm(motion.matrix[:3, 3]))
        angle = float(np.degrees(np.arccos(np.clip((np.trace(motion.matrix[:3, :3]) - 1) / 2, -1, 1))))
        warnings.warn(
            f"{what}: its motion ({angle:.3g} deg, {shift:.4g} mm at the world origin) leaves "
            f"{100 * (1 - kept):.0f}% of its counts outside the image grid; a patient does not "
            "leave the field of view, so the motion is probably wrong (units, direction, or the "
            "wrong motion file)",
            MethodWarning,
            stacklevel=3,
        )
