"""Parallel-hole SPECT projector and its exact adjoint (pure numpy/scipy).

The image lives on the acquisition's image grid (:meth:`AcquisitionGeometry.image_affine`):
``n_u × n_u × n_v`` cubic voxels of ``bin_mm``, axis-aligned, centred on the rotation axis;
``image[i, j, k]`` with i = world x (R), j = world y (A), k = world z (S). The rotation axis is
the world z axis, which is the image k axis, so the axial detector coordinate ``v`` and the
image ``k`` index coincide bin for bin.

Conventions (docs/conventions.md, "SPECT geometry"; :mod:`gcomreg.geometry`)
--------------------------------------------------------------------------
* View angle ``θ`` (deg): ``d(θ) = (sin θ, cos θ, 0)`` points from the axis to the detector
  face, ``u(θ) = (cos θ, −sin θ, 0)`` is the transaxial detector axis, ``v = +z``.
* Projections are ``(n_views, n_u, n_v)``; bin ``(a, b)`` is centred at
  ``u = (a − (n_u − 1)/2)·bin_mm``, ``v = (b − (n_v − 1)/2)·bin_mm``. A point at world
  ``p`` projects to ``u = p·u(θ)``, ``v = p_z``, at depth ``t = p·d(θ)``; its distance to the
  collimator face is ``radius_mm[view] − t``.

Model, for one view
-------------------
1. **Rotation** into the detector frame: the image is resampled (bilinear, in the transaxial
   plane only) on a grid of ``n_c`` depth planes × ``n_u`` bins, plane ``c`` at depth
   ``t_c = (c − (n_c − 1)/2)·bin_mm`` along ``d(θ)``. ``n_c ≈ √2·n_u`` covers the whole
   square image at every angle. Because the rotation is the same for every axial slice, it is
   one sparse ``(n_c·n_u, n_u²)`` matrix per view applied to the image reshaped as
   ``(n_u², n_v)``; its transpose, read from the same CSR arrays as a CSC matrix, is the exact
   adjoint. Planes that no image voxel reaches at a view are dropped for that view.
2. **Attenuation**: voxel ``(c, a, k)`` is weighted by ``exp(−∫μ)`` from its centre to the
   detector face, ``∫μ ≈ bin_mm·(μ_c/2 + Σ_{c' > c} μ_c')`` (trapezoid rule along the rotated
   μ-map, which is rotated with the same matrix). The μ-map is in **cm⁻¹** on the image grid
   (converted to mm⁻¹ here). The factors are computed once per view and reused by forward
   and back projection; planes in front of the μ-map (factor exactly 1) are left out.
3. **Collimator response** (``resolution_model=True``): each depth plane is blurred by a
   separable Gaussian in u and v whose FWHM is ``collimator.fwhm_mm(radius − t_c)``
   (``FWHM(d) = a + b·d``). The 1-D kernel is the Gaussian integrated over each detector bin
   (point source at a voxel centre, bin-integrated response), truncated at
   ``kernel_truncate_sigma`` sigmas (default 4, at least 3) and normalised to sum 1; the
   detector edge is a hard edge (counts blurred off the detector are lost). Each plane's
   kernel is a symmetric banded Toeplitz matrix ``K_c``, and the blur with the sum over depth is
   ``Σ_c K_c Q_c K_c``. It is computed in blocks of :data:`BLUR_BLOCK_BINS` bins: a block of
   output bins needs only the input bins within the kernel's radius, so each block is one BLAS
   product with a slice of a stored band (``(block + 2r) × block``), batched over planes. Every
   ``K_c`` is exactly symmetric, so the backprojector (the same blocks, transposed) is the
   exact adjoint.
4. **Sum over depth** onto the ``(n_u, n_v)`` detector.

Per view the planes are processed in chunks of about :data:`CHUNK_FLOATS` floats, from the
rotation to the sum, so the intermediate planes stay in the CPU cache. The backprojector
applies the transposes in reverse order, adding into the image. Forward and back run over views
on :mod:`gcomreg._helpers` threads (BLAS and scipy.sparse release the GIL), each with its own
buffers, with OpenBLAS kept single-threaded meanwhile (:mod:`gcomreg._helpers`). Arrays are
float32; the dot-product test ``<H x, y> = <x, Hᵀ y>`` holds to about 1e-6 relative.

Rotations, kernels and attenuation factors come from the process's system-model cache
(:mod:`gcomreg.system.cache`): a second projector of the same geometry, or of the same μ-map,
reuses them (bit-identical results).

Example
-------
>>> from gcomreg.geometry import AcquisitionGeometry, orbit
>>> angles, heads = orbit(n_views=4, arc_deg=180)
>>> g = AcquisitionGeometry(angles_deg=angles, radius_mm=(200.0,), head=heads,
...                         n_u=16, n_v=8, bin_mm=4.0)
>>> p = SpectProjector(g)
>>> x = np.zeros(g.image_shape, np.float32); x[8, 8, 4] = 1.0
>>> p.forward(x).shape
(4, 16, 8)
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from gcomreg._helpers import default_threads, single_threaded_blas, thread_map
from gcomreg.errors import GeometryError, InputError, MethodWarning
from gcomreg.geometry import AcquisitionGeometry, Collimator
from gcomreg.resample import VoxelMap, interpolation_matrix
from gcomreg.system.cache import array_digest, system_cache
from gcomreg.system.sparse_products import CsrArrays, add_product, add_transposed_product

__all__ = [
    "BLUR_BLOCK_BINS",
    "CHUNK_FLOATS",
    "DEFAULT_KERNEL_TRUNCATE",
    "MIN_KERNEL_TRUNCATE",
    "SpectProjector",
    "back_mixture",
    "collimator_kernel",
    "depth_planes_mm",
    "forward_mixture",
]

#: Collimator kernels are truncated at this many sigmas by default.
DEFAULT_KERNEL_TRUNCATE = 4.0
#: Smallest truncation accepted (the kernel must reach at least 3 sigmas).
MIN_KERNEL_TRUNCATE = 3.0

#: μ above this (cm⁻¹) is not a plausible linear attenuation coefficient at SPECT energies.
_MU_PLAUSIBLE_MAX_CM = 2.0


def checked_mu_rows(mu_map_cm: ArrayLike, *, image_shape: tuple[int, int, int], grid: str) -> NDArray[np.float32]:
    """A projector's μ-map (cm⁻¹) as contiguous float32 rows ``(n_x·n_y, n_z)``, checked: of shape
    ``image_shape`` (``grid`` describes that grid in the error), finite and non-negative; a
    warning above a plausible value (Hounsfield units?). Shared with :mod:`gcomreg.simulate.raytrace`;
    the warning points at the caller of the projector method that called this one."""
    mu = np.asarray(mu_map_cm, dtype=np.float32)
    if mu.shape != image_shape:
        raise InputError(f"the μ-map has shape {mu.shape}, but {grid}")
    if not np.all(np.isfinite(mu)):
        raise InputError("the μ-map holds NaN or Inf")
    if float(mu.min()) < 0:
        raise InputError(f"the μ-map has negative attenuation coefficients (min {float(mu.min()):.3g} cm⁻¹)")
    if float(mu.max()) > _MU_PLAUSIBLE_MAX_CM:
        warnings.warn(
            f"the μ-map reaches {float(mu.max()):.3g} cm⁻¹; attenuation coefficients at SPECT "
            "energies are below about 0.3 cm⁻¹ (is it in cm⁻¹, not Hounsfield units?)",
            MethodWarning,
            stacklevel=4,
        )
    return np.ascontiguousarray(mu.reshape(-1, mu.shape[2]))


def view_indices(views: Sequence[int] | NDArray[np.integer] | None, n_views: int) -> NDArray[np.int64]:
    """``views`` (``None``: all ``n_views``) as int64 indices, each checked to lie in ``0..n_views-1``."""
    if views is None:
        return np.arange(n_views, dtype=np.int64)
    idx = np.asarray(views, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= n_views):
        raise InputError(f"view indices must lie in 0..{n_views - 1}")
    return idx


def collimator_kernel(sigma_bins: float, *, truncate: float = DEFAULT_KERNEL_TRUNCATE) -> NDArray[np.float64]:
    """Bin-integrated Gaussian: weights for offsets ``−r … r`` bins (``r = max(1, ⌈truncate·σ⌉)``).

    ``w[m] = Φ((m + ½)/σ) − Φ((m − ½)/σ)`` (Φ the standard normal CDF, ``σ`` in bins),
    normalised to sum 1, exactly symmetric (``w[−m] == w[m]``).
    """
    s = float(sigma_bins)
    if not s > 0:
        raise InputError(f"collimator sigma must be positive (got {s} bins)")
    r = max(1, int(np.ceil(truncate * s)))
    m = np.arange(0, r + 1, dtype=np.float64)
    # Tail-safe form: Φ(−(m−½)/σ) − Φ(−(m+½)/σ) avoids cancellation near 1.
    half = ndtr(-(m - 0.5) / s) - ndtr(-(m + 0.5) / s)
    half[0] = 1.0 - 2.0 * ndtr(-0.5 / s)
    w = np.concatenate([half[:0:-1], half])
    return w / w.sum()


def depth_planes_mm(n_u: int, bin_mm: float) -> NDArray[np.float64]:
    """Depths ``t_c`` (mm, along ``d(θ)``, 0 on the axis) of the rotated grid's planes.

    ``n_c`` is the smallest count with the parity of ``n_u`` whose planes reach the image
    corners (``(n_c − 1)/2 ≥ √2·(n_u − 1)/2``), so the rotated grid stays centred.
    """
    need = (n_u - 1) * np.sqrt(2.0) + 1.0
    n_c = int(np.ceil(need - 1e-9))
    if n_c % 2 != n_u % 2:
        n_c += 1
    return (np.arange(n_c, dtype=np.float64) - (n_c - 1) / 2.0) * bin_mm


def _snap(x: float) -> float:
    """Cosines/sines within 1e-12 of 0 or ±1 made exact (axis-aligned views stay exact)."""
    for v in (0.0, 1.0, -1.0):
        if abs(x - v) < 1e-12:
            return v
    return x


#: Detector bins per block of the banded collimator products (chosen by alternating timings of 16,
#: 24, 32 and 48 at 64³ and 128³; docs/reconstruction.md, "The projector").
BLUR_BLOCK_BINS = 24
#: Floats of one chunk of depth planes, processed together while they stay in the CPU cache (8
#: planes at 128³; chosen like the block size, from 2^15 to 2^22).
CHUNK_FLOATS = 1 << 17


@dataclass(frozen=True)
class _Rotation:
    """One view's rotation into the detector frame (planes ``c0 ≤ c < c1``, those any voxel reaches).

    ``matrix``: CSR ``((c1 − c0)·n_u, n_u²)``, image rows ``i·n_u + j`` → rotated rows
    ``(c − c0)·n_u + a``. Its transpose is read from the same arrays (no copy).
    """

    c0: int
    c1: int
    matrix: CsrArrays


def _build_rotation(n_u: int, angle_deg: float) -> _Rotation:
    n = n_u
    n_c = len(depth_planes_mm(n, 1.0))
    th = np.deg2rad(angle_deg)
    s, co = _snap(float(np.sin(th))), _snap(float(np.cos(th)))
    h = (n - 1) / 2.0
    hc = (n_c - 1) / 2.0
    # Rotated sample (c, a) sits at p = u_a·u(θ) + t_c·d(θ); in image voxel indices:
    # i = (a − h)·cos θ + (c − hc)·sin θ + h,  j = −(a − h)·sin θ + (c − hc)·cos θ + h.
    mat = np.array([[s, co, 0.0], [co, -s, 0.0], [0.0, 0.0, 0.0]])
    off = np.array([h - hc * s - h * co, h - hc * co + h * s, 0.0])
    full = interpolation_matrix(
        input_shape=(n, n, 1),
        output_shape=(n_c, n, 1),
        vmap=VoxelMap(mat, off),
        interp="linear",
    )
    used = np.flatnonzero(np.diff(full.indptr).reshape(n_c, n).any(axis=1))
    c0, c1 = (int(used[0]), int(used[-1]) + 1) if len(used) else (0, 1)
    rot = sp.csr_matrix(full[c0 * n : c1 * n], dtype=np.float32)
    rot.sort_indices()
    return _Rotation(c0=c0, c1=c1, matrix=CsrArrays(rot))


@dataclass(frozen=True)
class _Blur:
    """Collimator kernels of one radius, as banded blocks.

    ``t[c, i, j] = w_c[i − reach − j]`` (``(n_c, block + 2·reach, block)``): rows ``lo … hi`` of
    it are the columns ``j0 … j0 + block`` of plane ``c``'s symmetric Toeplitz matrix ``K_c``
    restricted to the rows within ``reach`` of the block (every other entry of those columns is
    0). ``r[c]``: plane ``c``'s kernel radius in bins (at most ``reach``).
    """

    t: NDArray[np.float32]
    r: NDArray[np.int64]
    reach: int
    block: int

    @property
    def nbytes(self) -> int:
        return int(self.t.nbytes + self.r.nbytes)


def _build_blur(
    n_u: int, n_v: int, bin_mm: float, radius_mm: float, collimator: Collimator, truncate: float, *, block: int
) -> _Blur:
    depth = depth_planes_mm(n_u, bin_mm)
    sig = collimator.sigma_mm(radius_mm - depth) / bin_mm
    kernels = [collimator_kernel(float(s), truncate=truncate) for s in sig]
    n_max = max(n_u, n_v)
    radii = np.array([min((len(k) - 1) // 2, n_max - 1) for k in kernels], dtype=np.int64)
    reach = int(radii.max())
    offset = np.arange(block + 2 * reach)[:, None] - reach - np.arange(block)[None, :]  # i − reach − j
    t = np.zeros((len(kernels), block + 2 * reach, block), dtype=np.float64)
    for c, k in enumerate(kernels):
        rk, m = (len(k) - 1) // 2, int(radii[c])
        inside = np.abs(offset) <= m
        t[c][inside] = k[rk + offset[inside]]
    return _Blur(t=np.ascontiguousarray(t, dtype=np.float32), r=radii, reach=reach, block=block)


def _blocks(n: int, block: int) -> list[tuple[int, int]]:
    return [(a, min(n, a + block)) for a in range(0, n, block)]


class _Operators:
    """The μ-independent part of a projector: the views' rotations, the collimator kernels and
    the chunks of depth planes each view is processed in. Rotations and kernels come from
    :data:`gcomreg.system.cache.system_cache` (built on a miss)."""

    def __init__(
        self,
        geometry: AcquisitionGeometry,
        *,
        resolution_model: bool,
        kernel_truncate_sigma: float,
        threads: int,
    ) -> None:
        g = geometry
        self.geometry = g
        self.resolution_model = resolution_model
        self.truncate = kernel_truncate_sigma
        self.depth_mm = depth_planes_mm(g.n_u, g.bin_mm)
        self.n_c = len(self.depth_mm)
        self.plane = g.n_u * g.n_v
        self.chunk_planes = max(1, CHUNK_FLOATS // self.plane)
        self.block = min(BLUR_BLOCK_BINS, max(g.n_u, g.n_v))
        self.views: list[_Rotation] = thread_map(self._rotation, list(g.angles_deg), threads=threads)
        if not any(op.matrix.data.size for op in self.views):
            # e.g. two bins: at angles off the axes the rotated samples miss the 2 × 2 grid
            raise GeometryError(
                f"no view samples the image grid ({g.n_u} × {g.n_u} × {g.n_v} voxels of {g.bin_mm:g} mm): "
                "the detector has too few bins for a reconstruction"
            )
        self.blur: dict[float, _Blur] = {}
        if resolution_model:
            radii = sorted(set(g.radius_mm))
            for r, b in zip(radii, thread_map(self._kernels, radii, threads=threads), strict=True):
                self.blur[r] = b
        self.u_blocks = _blocks(g.n_u, self.block)
        self.v_blocks = _blocks(g.n_v, self.block)
        # per view: (p0, p1, reach) for each chunk of planes p0 ≤ c < p1
        self.chunks: list[list[tuple[int, int, int]]] = []
        for view, op in enumerate(self.views):
            radii_c = self.blur[g.radius_mm[view]].r if resolution_model else None
            parts = []
            for p0 in range(op.c0, op.c1, self.chunk_planes):
                p1 = min(op.c1, p0 + self.chunk_planes)
                parts.append((p0, p1, int(radii_c[p0:p1].max()) if radii_c is not None else 0))
            self.chunks.append(parts)

    def _rotation(self, angle_deg: float) -> _Rotation:
        n_u = self.geometry.n_u
        return system_cache.get_or_build(
            ("rotation", n_u, float(angle_deg)),
            lambda: _build_rotation(n_u, angle_deg),
            nbytes=lambda r: r.matrix.nbytes,
        )

    def _kernels(self, radius_mm: float) -> _Blur:
        g = self.geometry
        c = g.collimator
        key = (
            "blur",
            g.n_u,
            g.n_v,
            g.bin_mm,
            float(radius_mm),
            c.fwhm_at_face_mm,
            c.fwhm_slope,
            self.truncate,
            self.block,
        )
        return system_cache.get_or_build(
            key,
            lambda: _build_blur(g.n_u, g.n_v, g.bin_mm, radius_mm, c, self.truncate, block=self.block),
            nbytes=lambda b: b.nbytes,
        )

    def buffers(self) -> _Buffers:
        return _Buffers(self.chunk_planes * self.plane, self.chunk_planes * self.block * self.geometry.n_v)

    # ------------------------------------------------------------------ collimator, one chunk
    def blur_chunk(
        self, q: NDArray[np.float32], view: int, chunk: tuple[int, int, int], out: NDArray[np.float32], work: _Buffers
    ) -> None:
        """``out += Σ_c K_c q_c K_c`` over the chunk's planes (``q``: ``(p1 − p0, n_u, n_v)``): the
        blur in v and u of each depth plane and the sum over depth (``out`` ``(n_u, n_v)``)."""
        g = self.geometry
        p0, p1, r = chunk
        if not self.resolution_model:
            out += q.sum(axis=0)
            return
        b = self.blur[g.radius_mm[view]]
        t = b.t[p0:p1]
        big = b.reach
        v = work.v[: q.size].reshape(q.shape)
        for j0, j1 in self.v_blocks:  # v blur: v[c, :, J] = q[c, :, band] K_c[band, J]
            lo, hi = max(0, j0 - r), min(g.n_v, j1 + r)
            np.matmul(q[:, :, lo:hi], t[:, lo - j0 + big : hi - j0 + big, : j1 - j0], out=v[:, :, j0:j1])
        for a0, a1 in self.u_blocks:  # u blur and depth sum: out[A] += Σ_c K_c[A, band] v[c, band, :]
            lo, hi = max(0, a0 - r), min(g.n_u, a1 + r)
            z = work.z[: (p1 - p0) * (a1 - a0) * g.n_v].reshape(p1 - p0, a1 - a0, g.n_v)
            np.matmul(t[:, lo - a0 + big : hi - a0 + big, : a1 - a0].transpose(0, 2, 1), v[:, lo:hi, :], out=z)
            out[a0:a1] += z.sum(axis=0)

    def blur_chunk_adjoint(
        self, y: NDArray[np.float32], view: int, chunk: tuple[int, int, int], out: NDArray[np.float32], work: _Buffers
    ) -> None:
        """``out[c] = K_c y K_c`` for the chunk's planes (``out`` ``(p1 − p0, n_u, n_v)``): the exact
        transpose of :meth:`blur_chunk` (every ``K_c`` is symmetric)."""
        g = self.geometry
        p0, p1, r = chunk
        if not self.resolution_model:
            out[...] = y
            return
        b = self.blur[g.radius_mm[view]]
        t = b.t[p0:p1]
        big = b.reach
        v = work.v[: out.size].reshape(out.shape)
        for a0, a1 in self.u_blocks:  # u: v[c, A, :] = K_c[A, band] y[band, :]
            lo, hi = max(0, a0 - r), min(g.n_u, a1 + r)
            np.matmul(
                t[:, lo - a0 + big : hi - a0 + big, : a1 - a0].transpose(0, 2, 1), y[lo:hi, :], out=v[:, a0:a1, :]
            )
        for j0, j1 in self.v_blocks:  # v: out[c, :, J] = v[c, :, band] K_c[band, J]
            lo, hi = max(0, j0 - r), min(g.n_v, j1 + r)
            np.matmul(v[:, :, lo:hi], t[:, lo - j0 + big : hi - j0 + big, : j1 - j0], out=out[:, :, j0:j1])


class _Buffers:
    """One worker thread's scratch arrays for the chunks of a view (reused view after view)."""

    def __init__(self, chunk_floats: int, z_floats: int) -> None:
        self.q = np.empty(chunk_floats, dtype=np.float32)
        self.tmp = np.empty(chunk_floats, dtype=np.float32)
        self.v = np.empty(chunk_floats, dtype=np.float32)
        self.z = np.empty(z_floats, dtype=np.float32)


def _attenuation_factors(
    rot: _Rotation, mu_rows: NDArray[np.float32], *, n_u: int, n_v: int, bin_mm: float
) -> NDArray[np.float32]:
    """``(k·n_u, n_v)`` factors ``exp(−∫μ)`` from each rotated voxel to the detector, for the
    view's first ``k`` planes ``c0 … c0 + k − 1``: those up to the last one the μ-map reaches. The
    factor of every plane nearer the detector is exactly 1 (nothing attenuates in front of it), so
    it is neither stored nor applied.

    The optical depth of plane ``c`` is ``bin_mm·(μ_c/2 + Σ_{c' > c} μ_c')`` (μ in cm⁻¹ → mm⁻¹),
    summed plane by plane from the detector side in float32: the same additions, in the same
    order, as a cumulative sum over the reversed planes (adding the zeros in front changes
    nothing), without its strided passes.
    """
    nc = rot.c1 - rot.c0
    tau = np.zeros((nc * n_u, n_v), dtype=np.float32)
    add_product(rot.matrix, mu_rows, tau, rows=(0, nc * n_u))
    tau3 = tau.reshape(nc, n_u, n_v)
    reached = np.flatnonzero(tau3.reshape(nc, -1).any(axis=1))
    k = int(reached[-1]) + 1 if len(reached) else 0
    tau3 = tau3[:k]
    tau3 *= np.float32(bin_mm / 10.0)
    att = np.empty_like(tau3)
    run = np.zeros((n_u, n_v), dtype=np.float32)
    half = np.empty((n_u, n_v), dtype=np.float32)
    for c in range(k - 1, -1, -1):
        if c == k - 1:
            run[...] = tau3[c]
        else:
            run += tau3[c]  # Σ_{c' ≥ c}
        np.multiply(np.float32(0.5), tau3[c], out=half)
        np.subtract(run, half, out=att[c])
        np.negative(att[c], out=att[c])
        np.exp(att[c], out=att[c])
    return np.ascontiguousarray(att.reshape(k * n_u, n_v))


class SpectProjector:
    """Forward projector ``H`` (image → projections) and its exact adjoint ``Hᵀ``.

    Parameters
    ----------
    geometry:
        Views (angles deg, radius mm per view, heads), detector (``n_u``, ``n_v``, ``bin_mm``)
        and collimator. The image grid is ``geometry.image_shape`` / ``image_affine()``.
    mu_map_cm:
        Linear attenuation coefficients in **cm⁻¹** on the image grid (``(n_u, n_u, n_v)``),
        or ``None`` for no attenuation.
    resolution_model:
        Model the distance-dependent collimator response (Gaussian, ``FWHM = a + b·d``).
    kernel_truncate_sigma:
        Collimator kernels reach this many sigmas (at least 3; default 4).
    threads:
        Worker threads over views (default :func:`gcomreg._helpers.default_threads`).

    Set-up is shared: the rotations, kernels and attenuation factors come from the process's
    system-model cache (:mod:`gcomreg.system.cache`), so a second projector of the same geometry
    (and μ-map) is made in milliseconds.

    Memory: the rotations take about ``8·n_c·n_u`` bytes per view, the attenuation factors
    ``4·n_c·n_u·n_v`` bytes per view (``n_c ≈ 1.41·n_u``): about 0.7 GB for the factors at 128³
    with 60 views; the kernels ``4·n_c·(b + 2r)·b`` bytes per distinct radius (blocks of
    ``b =`` :data:`BLUR_BLOCK_BINS` bins, ``r`` the widest kernel's radius in bins).
    """

    def __init__(
        self,
        geometry: AcquisitionGeometry,
        *,
        mu_map_cm: ArrayLike | None = None,
        resolution_model: bool = True,
        kernel_truncate_sigma: float = DEFAULT_KERNEL_TRUNCATE,
        threads: int | None = None,
    ) -> None:
        if not kernel_truncate_sigma >= MIN_KERNEL_TRUNCATE:
            raise InputError(
                f"kernel_truncate_sigma must be at least {MIN_KERNEL_TRUNCATE} sigmas (got {kernel_truncate_sigma})"
            )
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._ops = _Operators(
            geometry,
            resolution_model=resolution_model,
            kernel_truncate_sigma=float(kernel_truncate_sigma),
            threads=self.threads,
        )
        self._mu: NDArray[np.float32] | None = None
        self._att: dict[float, NDArray[np.float32]] = {}
        self._att_key: tuple[object, ...] | None = None
        self._set_mu(mu_map_cm)

    # ------------------------------------------------------------------ properties
    @property
    def geometry(self) -> AcquisitionGeometry:
        return self._ops.geometry

    @property
    def collimator(self) -> Collimator:
        return self._ops.geometry.collimator

    @property
    def n_views(self) -> int:
        return self._ops.geometry.n_views

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(n_u, n_u, n_v)``: i = world x, j = world y, k = world z (= detector v)."""
        return self._ops.geometry.image_shape

    @property
    def projection_shape(self) -> tuple[int, int, int]:
        g = self._ops.geometry
        return (g.n_views, g.n_u, g.n_v)

    def image_affine(self) -> NDArray[np.float64]:
        return self._ops.geometry.image_affine()

    @property
    def attenuation(self) -> bool:
        """Whether this projector models attenuation (a μ-map was given)."""
        return self._mu is not None

    @property
    def resolution_model(self) -> bool:
        return self._ops.resolution_model

    @property
    def kernel_truncate_sigma(self) -> float:
        return self._ops.truncate

    @property
    def mu_map_cm(self) -> NDArray[np.float32] | None:
        """The μ-map (cm⁻¹, image grid) or ``None``; a read-only view."""
        if self._mu is None:
            return None
        v = self._mu.reshape(self.image_shape).view()
        v.setflags(write=False)
        return v

    @property
    def cache_key(self) -> tuple[object, ...]:
        """What this projector's system matrix depends on (geometry, collimator model, μ-map by
        content), and its thread count (a back projection adds the threads' parts, so its last bits
        depend on it): the key of things derived from it, such as OSEM's sensitivity images."""
        return (
            "projector",
            self.geometry,
            self.resolution_model,
            self.kernel_truncate_sigma,
            self._att_key,
            self.threads,
        )

    # ------------------------------------------------------------------ attenuation
    def with_mu_map(self, mu_map_cm: ArrayLike | None) -> SpectProjector:
        """A projector with another μ-map that shares this one's rotations and kernels."""
        new = copy.copy(self)
        new._set_mu(mu_map_cm)
        return new

    def _set_mu(self, mu_map_cm: ArrayLike | None) -> None:
        grid = f"the projections' image grid is {self.image_shape} (n_u, n_u, n_v)"
        self._mu = None if mu_map_cm is None else checked_mu_rows(mu_map_cm, image_shape=self.image_shape, grid=grid)
        self._att = {}
        self._att_key = None
        if self._mu is not None:
            # The factors of each view angle, shared by every projector of this grid and μ-map.
            g = self.geometry
            key = ("attenuation", g.n_u, g.n_v, g.bin_mm, array_digest(self._mu))
            self._att_key = key
            self._att = system_cache.put(key, self._att, nbytes=0)

    def _attenuation(self, view: int) -> NDArray[np.float32] | None:
        """``(k·n_u, n_v)`` factors ``exp(−∫μ)`` from each rotated voxel of the view's first ``k``
        planes to the detector (those the μ-map reaches; the factor beyond is 1)."""
        if self._mu is None:
            return None
        g = self.geometry
        angle = g.angles_deg[view]
        att = self._att.get(angle)
        if att is None:
            att = _attenuation_factors(self._ops.views[view], self._mu, n_u=g.n_u, n_v=g.n_v, bin_mm=g.bin_mm)
            if self._att.setdefault(angle, att) is att and self._att_key is not None:
                system_cache.grow(self._att_key, att.nbytes)
            att = self._att[angle]
        return att

    def precompute(self, *, views: Sequence[int] | NDArray[np.integer] | None = None) -> None:
        """Compute the attenuation factors of ``views`` now (otherwise at first use)."""
        idx = self._views(views)
        thread_map(self._attenuation, [int(v) for v in idx], threads=self.threads)

    # ------------------------------------------------------------------ projection
    def _views(self, views: Sequence[int] | NDArray[np.integer] | None) -> NDArray[np.int64]:
        return view_indices(views, self.n_views)

    def _image2d(self, image: ArrayLike) -> NDArray[np.float32]:
        x = np.asarray(image, dtype=np.float32)
        if x.shape != self.image_shape:
            raise InputError(f"the image has shape {x.shape}, expected {self.image_shape} (n_u, n_u, n_v)")
        return np.ascontiguousarray(x).reshape(-1, x.shape[2])

    def _check_projections(self, projections: ArrayLike, n: int) -> NDArray[np.float32]:
        g = self.geometry
        y = np.asarray(projections, dtype=np.float32)
        if y.shape != (n, g.n_u, g.n_v):
            raise InputError(f"the projections have shape {y.shape}, expected {(n, g.n_u, g.n_v)} (views, u, v)")
        return y

    def forward(
        self, image: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]:
        """Project ``image`` (``(n_u, n_u, n_v)``) → ``(len(views), n_u, n_v)`` float32.

        ``views`` selects and orders the views (default: all, in acquisition order).
        """
        idx = self._views(views)
        return _forward_terms([(self, self._image2d(image), None)], idx)

    def back(
        self, projections: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]:
        """Backproject ``(len(views), n_u, n_v)`` projections → image ``(n_u, n_u, n_v)`` float32.

        The exact adjoint of :meth:`forward` with the same ``views``.
        """
        idx = self._views(views)
        y = self._check_projections(projections, len(idx))
        return _back_terms(y, [(self, None)], idx)[0].reshape(self.image_shape)


# ---------------------------------------------------------------------- several μ-maps at once
# per view: H_θ = S_θ · A_θ · R_θ (R: rotation, A: attenuation, S: collimator blur and depth sum),
# applied chunk of depth planes by chunk so that the intermediate planes stay in the CPU cache.
_FwdTerm = tuple[SpectProjector, NDArray[np.float32], NDArray[np.float32] | None]
_BackTerm = tuple[SpectProjector, NDArray[np.float32] | None]


def _groups(n: int, threads: int) -> list[list[int]]:
    t = max(1, min(threads, n))
    return [list(range(w, n, t)) for w in range(t)]


def _forward_view(
    ops: _Operators,
    view: int,
    terms: list[tuple[NDArray[np.float32] | None, NDArray[np.float32], float | None]],
    out: NDArray[np.float32],
    work: _Buffers,
) -> None:
    """``out = S_θ Σ_s w_s A_θ(μ_s) R_θ x_s`` for one view (``terms``: (factors, image rows, w))."""
    g = ops.geometry
    rot = ops.views[view]
    out[...] = 0.0
    for chunk in ops.chunks[view]:
        p0, p1, _ = chunk
        rows = ((p0 - rot.c0) * g.n_u, (p1 - rot.c0) * g.n_u)
        size = (rows[1] - rows[0]) * g.n_v
        q = work.q[:size].reshape(rows[1] - rows[0], g.n_v)
        for s, (att, x2, w) in enumerate(terms):
            p = q if s == 0 else work.tmp[:size].reshape(q.shape)
            p.fill(0.0)
            add_product(rot.matrix, x2, p, rows=rows)
            if att is not None:  # the rows past the factors' end have the factor 1
                k = min(rows[1], att.shape[0]) - rows[0]
                if k > 0:
                    p[:k] *= att[rows[0] : rows[0] + k]
            if w is not None and w != 1.0:
                p *= np.float32(w)
            if s > 0:
                q += p
        ops.blur_chunk(q.reshape(p1 - p0, g.n_u, g.n_v), view, chunk, out, work)


def _forward_terms(terms: list[_FwdTerm], idx: NDArray[np.int64]) -> NDArray[np.float32]:
    """``Σ_s w_s[view] S_θ A_θ(μ_s) R_θ x_s``: one collimator blur per view for all terms."""
    base = terms[0][0]
    ops = base._ops
    g = ops.geometry
    out = np.empty((len(idx), g.n_u, g.n_v), dtype=np.float32)

    def work(positions: list[int]) -> None:
        buffers = ops.buffers()
        for pos in positions:
            view = int(idx[pos])
            active = []
            for proj, x2, w in terms:
                wv = None if w is None else float(w[pos])
                if wv == 0.0:
                    continue
                active.append((proj._attenuation(view), x2, wv))
            if not active:
                out[pos] = 0.0
            else:
                _forward_view(ops, view, active, out[pos], buffers)

    with single_threaded_blas():
        thread_map(work, _groups(len(idx), base.threads), threads=base.threads)
    return out


def _back_terms(y: NDArray[np.float32], terms: list[_BackTerm], idx: NDArray[np.int64]) -> list[NDArray[np.float32]]:
    """``[Σ_θ w_s[θ] R_θᵀ A_θ(μ_s) S_θᵀ y_θ for each term s]``, as ``(n_u², n_v)`` arrays."""
    base = terms[0][0]
    ops = base._ops
    g = ops.geometry

    def work(positions: list[int]) -> list[NDArray[np.float32]]:
        accs = [np.zeros((g.n_u * g.n_u, g.n_v), dtype=np.float32) for _ in terms]
        buffers = ops.buffers()
        for pos in positions:
            view = int(idx[pos])
            ws = [None if w is None else float(w[pos]) for _, w in terms]
            if all(wv == 0.0 for wv in ws):
                continue
            atts = [None if wv == 0.0 else proj._attenuation(view) for (proj, _), wv in zip(terms, ws, strict=True)]
            yv = np.ascontiguousarray(y[pos])
            rot = ops.views[view]
            for chunk in ops.chunks[view]:
                p0, p1, _ = chunk
                rows = ((p0 - rot.c0) * g.n_u, (p1 - rot.c0) * g.n_u)
                size = (rows[1] - rows[0]) * g.n_v
                q3 = buffers.q[:size].reshape(p1 - p0, g.n_u, g.n_v)
                ops.blur_chunk_adjoint(yv, view, chunk, q3, buffers)
                q2: NDArray[np.float32] = q3.reshape(rows[1] - rows[0], g.n_v)
                tmp: NDArray[np.float32] = buffers.tmp[:size].reshape(q2.shape)
                for wv, att, acc in zip(ws, atts, accs, strict=True):
                    if wv == 0.0:
                        continue
                    p: NDArray[np.float32] = q2
                    k = 0 if att is None else min(rows[1], att.shape[0]) - rows[0]
                    if att is not None and k > 0:  # the rows past the factors' end have the factor 1
                        p = tmp
                        np.multiply(q2[:k], att[rows[0] : rows[0] + k], out=p[:k])
                        p[k:] = q2[k:]
                        if wv is not None and wv != 1.0:
                            p *= np.float32(wv)
                    elif wv is not None and wv != 1.0:
                        p = tmp
                        np.multiply(q2, np.float32(wv), out=p)
                    add_transposed_product(rot.matrix, p, acc, rows=rows)
        return accs

    with single_threaded_blas():
        parts = thread_map(work, _groups(len(idx), base.threads), threads=base.threads)
    totals = parts[0]
    for part in parts[1:]:
        for tot, p in zip(totals, part, strict=True):
            tot += p
    return totals


def _check_siblings(base: SpectProjector, projectors: Sequence[SpectProjector]) -> None:
    for p in projectors:
        if p._ops is not base._ops:
            raise InputError("the projectors of a mixture must be made from one another with with_mu_map()")


def forward_mixture(
    projectors: Sequence[SpectProjector],
    images: Sequence[ArrayLike],
    *,
    weights: ArrayLike,
    views: Sequence[int] | NDArray[np.integer] | None = None,
) -> NDArray[np.float32]:
    """``y_θ = Σ_s weights[θ, s] · H_θ(μ_s) x_s`` for the selected views.

    ``projectors[s]`` carries μ-map ``μ_s`` and must come from ``projectors[0]`` through
    :meth:`SpectProjector.with_mu_map` (same rotations and collimator); ``images[s]`` is on the
    image grid; ``weights`` is ``(len(views), n_terms)``. Because the collimator blur is linear
    and the same for every term, it is applied once per view to the weighted sum of the
    rotated, attenuated terms. Terms with weight 0 at a view are skipped there.
    """
    if not projectors or len(projectors) != len(images):
        raise InputError("give one image per projector (at least one)")
    base = projectors[0]
    _check_siblings(base, projectors)
    idx = base._views(views)
    w = np.asarray(weights, dtype=np.float32)
    if w.shape != (len(idx), len(projectors)):
        raise InputError(f"weights must be (views, terms) = {(len(idx), len(projectors))}, got {w.shape}")
    terms: list[_FwdTerm] = [
        (p, p._image2d(x), np.ascontiguousarray(w[:, s]))
        for s, (p, x) in enumerate(zip(projectors, images, strict=True))
    ]
    return _forward_terms(terms, idx)


def back_mixture(
    projectors: Sequence[SpectProjector],
    projections: ArrayLike,
    *,
    weights: ArrayLike,
    views: Sequence[int] | NDArray[np.integer] | None = None,
) -> list[NDArray[np.float32]]:
    """The adjoint of :func:`forward_mixture`: ``[Σ_θ weights[θ, s] H_θ(μ_s)ᵀ y_θ for each s]``.

    Returns one image per term (``(n_u, n_u, n_v)`` float32); the collimator blur's transpose
    is applied once per view.
    """
    if not projectors:
        raise InputError("give at least one projector")
    base = projectors[0]
    _check_siblings(base, projectors)
    idx = base._views(views)
    y = base._check_projections(projections, len(idx))
    w = np.asarray(weights, dtype=np.float32)
    if w.shape != (len(idx), len(projectors)):
        raise InputError(f"weights must be (views, terms) = {(len(idx), len(projectors))}, got {w.shape}")
    terms: list[_BackTerm] = [(p, np.ascontiguousarray(w[:, s])) for s, p in enumerate(projectors)]
    return [a.reshape(base.image_shape) for a in _back_terms(y, terms, idx)]
