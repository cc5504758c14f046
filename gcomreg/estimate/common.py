"""Shared pieces of the estimators: input checks, smoothing, moments, progress protocol.

Everything here is pure numpy/scipy. Arrays are ``(i, j, k)`` voxel order; world
coordinates are mm RAS+ through the volume's affine.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray

from gcomreg._helpers import default_threads, slabs, thread_map
from gcomreg.errors import InputError, MethodWarning
from gcomreg.volume import Volume

__all__ = [
    "GAUSSIAN_TRUNCATE",
    "SmoothingBank",
    "check_pair",
    "gaussian_kernel_1d",
    "nonnegative_weights",
    "weighted_moments",
]

#: Presmoothing kernels are truncated at this many sigmas (as scipy.ndimage's default).
GAUSSIAN_TRUNCATE = 4.0

#: Below this (relative to a maximum of 1), values are 0 in powers n >= 2 (see power_centroids).
SUBNORMAL_GUARD = np.float32(2e-8)


def warn(message: str) -> None:
    warnings.warn(message, MethodWarning, stacklevel=3)


def check_pair(reference: Volume, moving: Volume, *, names: tuple[str, str] = ("reference", "moving")) -> None:
    """Refuse inputs no estimator can use; warn about inputs that weaken the methods.

    * all-zero (or all-negative) image → :class:`InputError`;
    * voxel sizes that differ → :class:`InputError` (presmoothing sigmas are in voxels);
      different shapes, positions and orientations are fine (everything is in world mm and
      the moving image is resampled onto the reference grid).

    An object cut by the edge of a field of view is not refused: the estimators use what both
    fields of view see (:mod:`gcomreg.estimate.overlap`), and :func:`gcomreg.estimate.estimate_motion`
    warns with the size of the bias that removed.
    """
    for vol, name in zip((reference, moving), names, strict=True):
        if not np.any(vol.data > 0):
            raise InputError(f"the {name} image has no positive voxel (all zero or negative)")
    sr, sm = reference.spacing_mm, moving.spacing_mm
    if not np.allclose(sr, sm, rtol=1e-3):
        raise InputError(
            f"the {names[0]} and {names[1]} images have different voxel sizes "
            f"({_fmt(sr)} mm vs {_fmt(sm)} mm); resample one onto the other's voxel size first"
        )


def _fmt(v: NDArray[np.float64]) -> str:
    return " x ".join(f"{x:.4g}" for x in v)


def nonnegative_weights(data: NDArray[np.floating], *, name: str) -> NDArray[np.float32]:
    """Intensities usable as masses: negative voxels are set to zero (with a warning).

    A centre of mass needs non-negative weights and ``I**n`` of a negative value
    changes sign with ``n``. Reconstructions from OSEM are non-negative; FBP or
    scatter-subtracted images may not be. The RMSD criterion (eq. 3) still uses
    the original values.
    """
    d = np.asarray(data, dtype=np.float32)
    neg = d < 0
    if neg.any():
        neg_mass = float(-d[neg].sum())
        pos_mass = float(d[~neg].sum())
        warn(
            f"the {name} image has {int(neg.sum())} negative voxels ({100 * neg_mass / max(pos_mass, 1e-30):.2g}% "
            "of the positive mass); they are treated as zero when computing centre-of-mass points "
            "and moments"
        )
        d = np.where(neg, np.float32(0), d)
    return d


@lru_cache(maxsize=64)
def gaussian_kernel_1d(sigma_vox: float, truncate: float = GAUSSIAN_TRUNCATE) -> NDArray[np.float64]:
    """The sampled, normalised Gaussian kernel scipy.ndimage.gaussian_filter uses."""
    radius = int(truncate * float(sigma_vox) + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_vox) ** 2)
    return k / k.sum()


class SmoothingBank:
    """Gaussian presmoothing of one image at many sigmas, sharing one FFT.

    The image is zero-padded (zero outside the field of view) to a length where
    circular convolution equals linear convolution over the kept voxels, and
    transformed once. Each sigma then costs one separable multiply and one
    inverse FFT. The result equals ``scipy.ndimage.gaussian_filter(image,
    sigma, mode='constant', cval=0, truncate=4)`` up to float32 round-off
    (the transfer function is the DFT of that exact sampled kernel).

    The inverse transform is done one axis at a time and skips work that cannot
    reach the result: z frequencies where the transfer function is below
    ``FREQ_CUTOFF`` and output lines outside the original grid. The forward
    transform likewise skips the all-zero lines of the padding.
    """

    #: Frequencies whose 1-D transfer factor is below this are dropped (relative to 1 at DC).
    FREQ_CUTOFF = 1e-12

    def __init__(self, image: NDArray[np.floating], *, max_sigma_vox: float, threads: int | None = None) -> None:
        self.shape = tuple(int(n) for n in image.shape)
        self.threads = default_threads() if threads is None else threads  # scipy.fft calls them workers
        radius = int(GAUSSIAN_TRUNCATE * max_sigma_vox + 0.5)
        self.padded = tuple(sfft.next_fast_len(n + radius, real=True) for n in self.shape)
        lx, ly, lz = self.padded
        w = self.threads
        # Forward: z (real-to-complex) on the image's own lines, then y on rows with x < nx, then x.
        zline = sfft.rfft(np.asarray(image, dtype=np.float32), n=lz, axis=2, workers=w)  # (nx, ny, lz//2+1)
        yline = sfft.fft(zline, n=ly, axis=1, workers=w)  # (nx, ly, .)
        self._spectrum = sfft.fft(yline, n=lx, axis=0, workers=w).astype(np.complex64)  # (lx, ly, lz//2+1)

    def _transfer(self, sigma: float, axis: int) -> NDArray[np.float32]:
        # The kernel is symmetric about index 0 (circularly), so its DFT is real.
        n = self.padded[axis]
        k = gaussian_kernel_1d(sigma)
        r = (len(k) - 1) // 2
        h = np.zeros(n)
        h[: r + 1] = k[r:]
        if r:
            h[-r:] = k[:r]
        f = np.fft.rfft(h) if axis == 2 else np.fft.fft(h)
        return np.ascontiguousarray(f.real, dtype=np.float32)

    def smooth(self, sigma_vox: float) -> NDArray[np.float32]:
        """The image smoothed with a Gaussian of ``sigma_vox`` voxels (same on every axis)."""
        nx, ny, nz = self.shape
        lz = self.padded[2]
        w = self.threads
        tx, ty, tz = (self._transfer(sigma_vox, ax) for ax in range(3))
        # Highest kept z frequency (rfft half-spectrum): beyond it the transfer is negligible.
        mz = int(np.flatnonzero(np.abs(tz) >= self.FREQ_CUTOFF).max()) + 1
        spec = self._spectrum[:, :, :mz] * np.multiply.outer(tx, ty)[:, :, None]
        spec *= tz[None, None, :mz]
        ax = sfft.ifft(spec, axis=0, workers=w, overwrite_x=True)[:nx]  # outputs x < nx only
        ay = sfft.ifft(ax, axis=1, workers=w, overwrite_x=True)[:, :ny]  # outputs y < ny only
        out = sfft.irfft(ay, n=lz, axis=2, workers=w)[:, :, :nz]
        return np.ascontiguousarray(out, dtype=np.float32)


@dataclass(frozen=True)
class Moments:
    """Zeroth, first and second moments of a non-negative weight image, in voxel indices.

    ``mass = Σ w``, ``mean_ijk = Σ w·(i,j,k) / mass``, ``cov_ijk = Σ w·(p−mean)(p−mean)ᵀ / mass``.
    """

    mass: float
    mean_ijk: NDArray[np.float64]
    cov_ijk: NDArray[np.float64] | None


def weighted_moments(w: NDArray[np.floating], *, second: bool = False, threads: int | None = None) -> Moments:
    """Moments of ``w`` over its voxel grid, without looping over voxels.

    The last axis is reduced by one matrix product against ``[1, k, k²]`` (BLAS),
    the remaining two axes by small dot products. Accumulation is float64 after
    the first reduction (each of those partial sums covers one row of voxels).
    """
    nx, ny, nz = w.shape
    kk = np.arange(nz, dtype=np.float32)
    basis = np.stack([np.ones(nz, np.float32), kk, kk * kk] if second else [np.ones(nz, np.float32), kk], axis=1)
    n_threads = default_threads() if threads is None else threads
    parts = list(slabs(nx, n_threads))

    def reduce(s: slice) -> NDArray[np.float64]:
        return (w[s].reshape(-1, nz) @ basis).astype(np.float64)

    red = np.concatenate(thread_map(reduce, parts, threads=n_threads), axis=0).reshape(nx, ny, -1)
    ii = np.arange(nx, dtype=np.float64)
    jj = np.arange(ny, dtype=np.float64)
    s0 = red[..., 0]  # Σ_k w           (nx, ny)
    sk = red[..., 1]  # Σ_k w k
    mass = float(s0.sum())
    if mass <= 0:
        return Moments(0.0, np.full(3, np.nan), None)
    m_i = float(ii @ s0.sum(axis=1)) / mass
    m_j = float(s0.sum(axis=0) @ jj) / mass
    m_k = float(sk.sum()) / mass
    mean = np.array([m_i, m_j, m_k])
    if not second:
        return Moments(mass, mean, None)
    skk = red[..., 2]
    e_ii = float((ii * ii) @ s0.sum(axis=1)) / mass
    e_jj = float(s0.sum(axis=0) @ (jj * jj)) / mass
    e_kk = float(skk.sum()) / mass
    e_ij = float(ii @ s0 @ jj) / mass
    e_ik = float(ii @ sk.sum(axis=1)) / mass
    e_jk = float(sk.sum(axis=0) @ jj) / mass
    second_m = np.array([[e_ii, e_ij, e_ik], [e_ij, e_jj, e_jk], [e_ik, e_jk, e_kk]])
    cov = second_m - np.outer(mean, mean)
    return Moments(mass, mean, cov)


def power_centroids(
    image: NDArray[np.float32],
    n_powers: int,
    *,
    weights: NDArray[np.float32] | None = None,
    threads: int | None = None,
    chunk_planes: int = 4,
) -> list[Moments]:
    """Mass and centroid (voxel indices) of ``image**n`` for ``n = 1..n_powers`` (of
    ``weights · image**n`` when ``weights`` are given: a support, 0–1 per voxel).

    ``image`` should be non-negative and scaled to a maximum of 1. The volume is walked in
    blocks of a few planes so that the successive powers of a block stay in cache; each
    block is reduced along the last axis by one BLAS product with ``[1, k]``.

    For powers ``n >= 2`` values below ``SUBNORMAL_GUARD`` are treated as 0: their powers
    would be float32 subnormals, which are two orders of magnitude slower to compute with,
    and their total contribution (under ``N · 4e-16`` for a maximum of 1) is negligible
    against the maximum voxel's own contribution of 1.
    """
    nx, ny, nz = image.shape
    kk = np.arange(nz, dtype=np.float32)
    basis = np.stack([np.ones(nz, np.float32), kk], axis=1)
    n_threads = default_threads() if threads is None else threads
    blocks = [slice(a, min(a + chunk_planes, nx)) for a in range(0, nx, chunk_planes)]
    red = np.empty((n_powers, nx, ny, 2), dtype=np.float64)

    def work(group: list[slice]) -> None:
        for s in group:
            b = image[s]
            wb = None if weights is None else weights[s]
            red[0, s] = ((b if wb is None else b * wb).reshape(-1, nz) @ basis).reshape(s.stop - s.start, ny, 2)
            if n_powers == 1:
                continue
            bh = np.where(b < SUBNORMAL_GUARD, np.float32(0), b)
            w = bh.copy()
            for n in range(1, n_powers):
                np.multiply(w, bh, out=w)
                ww = w if wb is None else w * wb
                red[n, s] = (ww.reshape(-1, nz) @ basis).reshape(s.stop - s.start, ny, 2)

    groups = [blocks[i::n_threads] for i in range(n_threads)]
    thread_map(work, groups, threads=n_threads)
    ii = np.arange(nx, dtype=np.float64)
    jj = np.arange(ny, dtype=np.float64)
    out = []
    for n in range(n_powers):
        s0 = red[n, ..., 0]
        mass = float(s0.sum())
        if mass <= 0:
            out.append(Moments(0.0, np.full(3, np.nan), None))
            continue
        mean = np.array([float(ii @ s0.sum(axis=1)), float(s0.sum(axis=0) @ jj), float(red[n, ..., 1].sum())]) / mass
        out.append(Moments(mass, mean, None))
    return out
