"""An independent SPECT forward model: ray-driven (Joseph) projection of a K-times finer image.

This is the simulation's forward model when ``gcomreg simulate project|acquisition`` get
``--grid-oversample K`` with K ≥ 2: the object is evaluated on a grid K times finer than the
reconstruction's and projected here, by a different discretisation and a different code path
from the rotation-based :class:`gcomreg.system.projector.SpectProjector` that ``reconstruct`` uses, so
that simulated data are not made by the reconstruction's own system model (the "inverse crime").
Pure numpy/scipy; no file I/O.

Geometry (docs/conventions.md, "SPECT geometry"; the same as :mod:`gcomreg.system.projector`)
-----------------------------------------------------------------------------------
* The coarse geometry is an :class:`~gcomreg.geometry.AcquisitionGeometry` (``n_u × n_v``
  bins of ``bin_mm``). The fine image grid is ``K·n_u × K·n_u × K·n_v`` cubic voxels of
  ``δ = bin_mm / K`` centred on the rotation axis (:func:`oversampled_affine`): the same field
  of view, fine voxel ``K·i + m`` (``m = 0 … K−1``) lying inside coarse voxel ``i``.
* View ``θ`` (deg): ``d(θ) = (sin θ, cos θ, 0)`` towards the detector, ``u(θ) = (cos θ,
  −sin θ, 0)``, ``v = +z``. A point ``p`` is at depth ``t = p·d(θ)`` and ``radius_mm[view] − t``
  from the collimator face.

Model, for one view
-------------------
1. **Rays.** One ray per fine detector bin, through ``u_m = (m − (K n_u − 1)/2)·δ`` along
   ``d(θ)``, in every fine axial slice (the rays are transaxial, so ``v`` needs no
   interpolation). Joseph's method (Joseph 1982, IEEE TMI 1:192): the ray is sampled where it
   crosses each line of voxel centres of the *dominant* axis (y if ``|cos θ| ≥ |sin θ|``, else
   x), linearly interpolated along the other axis (zero outside the grid); each sample stands
   for a path of ``Δs = δ / max(|cos θ|, |sin θ|)``.
2. **Attenuation**, integrated along the ray from each sample to the detector:
   ``∫μ ≈ Δs·(μ_r/2 + Σ_{r' nearer the detector} μ_r')`` over the μ samples of the same ray
   (μ in **cm⁻¹**, converted to mm⁻¹), zero beyond the grid.
3. **Depth.** Each attenuated sample ``x·e^{−∫μ}·Δs/bin_mm`` is added to the nearest of a
   stack of depth slabs ``t_c = (c − (K n_u − 1)/2)·δ`` (δ apart; the samples of one ray are at
   least δ apart, so each slab holds at most one sample per ray). The depth is then off by at
   most δ/2, the FWHM by at most ``b·δ/2`` (0.03 mm at δ = 1.6 mm); axis-aligned views put
   every voxel centre on a slab.
4. **Collimator response**, per depth: slab ``c`` is blurred in ``u`` and ``v`` by the
   Gaussian of ``FWHM(d_c) = a + b·d_c`` at ``d_c = radius − t_c`` (the collimator of the
   geometry, :class:`~gcomreg.geometry.Collimator`), integrated over each fine bin. It is done
   *incrementally* (Zeng & Gullberg's idea for rotating projectors, applied here to the depth
   slabs): from the farthest slab to the nearest, the running sum is blurred by a 3-tap kernel
   ``[ε, 1 − 2ε, ε]`` of variance ``σ²(d_c) − σ²(d_{c+1})`` (several taps of ``ε ≤ 0.25`` when
   larger) before the next slab is added, and the sum by the nearest slab's bin-integrated
   Gaussian at the end. Variances add exactly under convolution, so every slab receives
   exactly its model variance (that of the bin-integrated Gaussian, ``σ²(d_c) + δ²/12``; the
   shape becomes Gaussian by the central limit theorem, tested to 1 % of the peak); counts
   blurred past the detector edge are lost.
5. **Binning.** The ``K × K`` fine bins of each detector bin are averaged (the sum of the
   fine bins' integrals of the Gaussian is its integral over the detector bin).

Units: the result is the reconstruction projector's unit, the line integral of the image value
in coarse voxels (``∫x ds / bin_mm``); without attenuation and blur losses the counts of a view
sum to ``Σ x_fine / K³``, the sum of the image on the coarse grid.

Known approximations: Joseph's interpolation does not conserve the counts of an *isolated*
fine voxel at oblique angles (−17 % to +26 % over 0–85°, the price of one ray per fine bin);
smooth objects, and anything several fine voxels wide, are not affected (a smooth blob keeps
its counts to 0.2 % at every angle, tested). Scatter and septal penetration are not modelled
(as in the reconstruction).

Example
-------
>>> from gcomreg.geometry import AcquisitionGeometry
>>> g = AcquisitionGeometry(angles_deg=(0.0, 90.0), radius_mm=(200.0,), n_u=16, n_v=8,
...                         bin_mm=4.0)
>>> rp = RayProjector(g, oversample=2)
>>> rp.image_shape
(32, 32, 16)
>>> x = np.ones(rp.image_shape, np.float32)
>>> rp.forward(x).shape
(2, 16, 8)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from gcomreg._helpers import default_threads, single_threaded_blas, thread_map
from gcomreg.errors import InputError
from gcomreg.geometry import AcquisitionGeometry, image_affine
from gcomreg.system.projector import checked_mu_rows, view_indices

__all__ = [
    "MAX_OVERSAMPLE",
    "RayProjector",
    "oversampled_affine",
    "oversampled_shape",
    "replicate",
]

#: Largest oversampling factor accepted (memory grows as K³).
MAX_OVERSAMPLE = 4

#: Largest ε of one incremental 3-tap blur step (variance 2ε fine bins²).
_EPS_MAX = 0.25

#: Samples gathered at once (bounds the memory of one view: about 16 bytes per sample).
_CHUNK_SAMPLES = 1 << 22


def _check_oversample(oversample: int) -> int:
    k = int(oversample)
    if k != oversample or not 1 <= k <= MAX_OVERSAMPLE:
        raise InputError(f"the oversampling factor must be an integer 1 to {MAX_OVERSAMPLE}, got {oversample}")
    return k


def oversampled_shape(geometry: AcquisitionGeometry, oversample: int) -> tuple[int, int, int]:
    """``(K·n_u, K·n_u, K·n_v)``: the fine image grid (i = x, j = y, k = z)."""
    k = _check_oversample(oversample)
    return (k * geometry.n_u, k * geometry.n_u, k * geometry.n_v)


def oversampled_affine(geometry: AcquisitionGeometry, oversample: int) -> NDArray[np.float64]:
    """The fine grid's affine: voxels of ``bin_mm / K`` mm, centred on the rotation axis."""
    k = _check_oversample(oversample)
    return image_affine(oversampled_shape(geometry, k), geometry.bin_mm / k)


def replicate(image: ArrayLike, oversample: int) -> NDArray[np.float32]:
    """A voxel image on the K-times finer grid by replication (nearest neighbour): every voxel
    becomes ``K³`` fine voxels of the same value (a concentration stays a concentration)."""
    k = _check_oversample(oversample)
    a = np.asarray(image, dtype=np.float32)
    if a.ndim != 3:
        raise InputError(f"replicate needs a 3-D image, got shape {a.shape}")
    if k == 1:
        return a.copy()
    return np.repeat(np.repeat(np.repeat(a, k, axis=0), k, axis=1), k, axis=2)


def _snap(x: float) -> float:
    """Cosines/sines within 1e-12 of 0 or ±1 made exact (axis-aligned views stay exact)."""
    for v in (0.0, 1.0, -1.0):
        if abs(x - v) < 1e-12:
            return v
    return x


def _joseph(
    data: NDArray[np.float32],
    flat0: NDArray[np.int64],
    flat1: NDArray[np.int64],
    w0: NDArray[np.float32],
    w1: NDArray[np.float32],
) -> NDArray[np.float32]:
    """Joseph samples ``w0·data[flat0] + w1·data[flat1]`` of the rows of ``data`` (``(N², …)``)
    for index/weight arrays of shape ``(rows, n)`` → ``(rows, n, …)``."""
    tail = (1,) * (data.ndim - 1)
    out = np.take(data, flat0, axis=0)
    out *= w0.reshape(w0.shape + tail)
    other = np.take(data, flat1, axis=0)
    other *= w1.reshape(w1.shape + tail)
    out += other
    return out


def _gaussian_matrix(sigma_bins: float, n: int) -> NDArray[np.float32]:
    """``(n, n)`` symmetric matrix of the Gaussian of ``sigma_bins`` integrated over each bin
    (``Φ((m+½)/σ) − Φ((m−½)/σ)`` at offset ``m``), to 5 σ, not renormalised at the edges."""
    s = max(float(sigma_bins), 1e-6)
    m = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]).astype(np.float64)
    w = ndtr((m + 0.5) / s) - ndtr((m - 0.5) / s)
    w[m == 0] = 1.0 - 2.0 * ndtr(-0.5 / s)
    w[m > max(1.0, math.ceil(5.0 * s))] = 0.0
    return w.astype(np.float32)


def _blur3(a: NDArray[np.float32], variance_bins: float) -> NDArray[np.float32]:
    """``a`` (``(n_u, P, n_v)``) convolved along u (axis 0) and v (axis 2) by 3-tap kernels
    ``[ε, 1−2ε, ε]`` of total variance ``variance_bins`` (fine bins²) each, zero beyond the
    ends (counts blurred off the detector are lost). A new array."""
    steps = max(1, math.ceil(variance_bins / (2.0 * _EPS_MAX)))
    eps = np.float32(variance_bins / (2.0 * steps))
    centre = np.float32(1.0 - 2.0 * eps)
    b = a
    for _ in range(steps):
        side = b * eps
        out = b * centre
        out[1:] += side[:-1]
        out[:-1] += side[1:]
        np.multiply(out, eps, out=side)
        out *= centre
        out[:, :, 1:] += side[:, :, :-1]
        out[:, :, :-1] += side[:, :, 1:]
        b = out
    return b


class RayProjector:
    """Ray-driven forward projector of a K-times finer image onto the geometry's detector.

    Parameters
    ----------
    geometry:
        The acquisition (coarse detector bins, views, radius per view, collimator).
    oversample:
        ``K``: the image is on :func:`oversampled_affine` (``K·n_u × K·n_u × K·n_v`` voxels of
        ``bin_mm / K``). ``K = 1`` projects the reconstruction's own grid (for comparisons).
    mu_map_cm:
        Linear attenuation coefficients in **cm⁻¹** on the fine grid, or ``None``.
    resolution_model:
        Apply the collimator's depth-dependent Gaussian response.
    threads:
        Worker threads over views (default :func:`gcomreg._helpers.default_threads`).

    Memory per thread: one view's attenuated samples, ``4·P·(K n_u)²·K n_v`` bytes for ``P``
    images, plus the Joseph temporaries of at most ``_CHUNK_SAMPLES`` samples (about 70 MB):
    0.13 GB per image for 128³ with K = 2.
    """

    def __init__(
        self,
        geometry: AcquisitionGeometry,
        *,
        oversample: int = 2,
        mu_map_cm: ArrayLike | None = None,
        resolution_model: bool = True,
        threads: int | None = None,
    ) -> None:
        self.geometry = geometry
        self.oversample = _check_oversample(oversample)
        self.resolution_model = bool(resolution_model)
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._mu: NDArray[np.float32] | None = None
        self._set_mu(mu_map_cm)

    # ------------------------------------------------------------------ properties
    @property
    def n_views(self) -> int:
        return self.geometry.n_views

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """The fine grid ``(K·n_u, K·n_u, K·n_v)``."""
        return oversampled_shape(self.geometry, self.oversample)

    @property
    def voxel_mm(self) -> float:
        """Fine voxel size ``δ = bin_mm / K`` (mm)."""
        return self.geometry.bin_mm / self.oversample

    @property
    def projection_shape(self) -> tuple[int, int, int]:
        g = self.geometry
        return (g.n_views, g.n_u, g.n_v)

    def image_affine(self) -> NDArray[np.float64]:
        return oversampled_affine(self.geometry, self.oversample)

    @property
    def attenuation(self) -> bool:
        return self._mu is not None

    def with_mu_map(self, mu_map_cm: ArrayLike | None) -> RayProjector:
        """The same projector with another μ-map (cm⁻¹, fine grid)."""
        return RayProjector(
            self.geometry,
            oversample=self.oversample,
            mu_map_cm=mu_map_cm,
            resolution_model=self.resolution_model,
            threads=self.threads,
        )

    def _set_mu(self, mu_map_cm: ArrayLike | None) -> None:
        grid = f"the oversampled image grid is {self.image_shape} (K·n_u, K·n_u, K·n_v)"
        self._mu = None if mu_map_cm is None else checked_mu_rows(mu_map_cm, image_shape=self.image_shape, grid=grid)

    # ------------------------------------------------------------------ projection
    def _views(self, views: Sequence[int] | NDArray[np.integer] | None) -> NDArray[np.int64]:
        return view_indices(views, self.n_views)

    def forward(
        self, image: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]:
        """Project ``image`` (fine grid) → ``(len(views), n_u, n_v)`` float32 (coarse bins)."""
        return self.forward_many([image], views=views)[0]

    def forward_many(
        self,
        images: Sequence[ArrayLike],
        *,
        views: Sequence[int] | NDArray[np.integer] | None = None,
    ) -> list[NDArray[np.float32]]:
        """Project several images (fine grid) with this μ-map at once: the rays, their
        attenuation and the depth slabs are computed once per view for all of them."""
        if not images:
            raise InputError("give at least one image to project")
        idx = self._views(views)
        shape = self.image_shape
        parts = []
        for x in images:
            a = np.asarray(x, dtype=np.float32)
            if a.shape != shape:
                raise InputError(
                    f"the image has shape {a.shape}, expected the oversampled grid {shape} (K·n_u, K·n_u, K·n_v)"
                )
            parts.append(a.reshape(-1, 1, shape[2]))
        n_parts = len(parts)
        # one gather per sample for all images and the μ-map at once: (N², P [+ 1], Nz)
        mu = [] if self._mu is None else [self._mu.reshape(-1, 1, shape[2])]
        stack = np.ascontiguousarray(np.concatenate(parts + mu, axis=1))
        g = self.geometry
        out = np.empty((n_parts, len(idx), g.n_u, g.n_v), dtype=np.float32)

        def work(positions: list[int]) -> None:
            # one sample buffer per worker, reused view after view (fresh large arrays cost
            # page faults every view)
            buf = np.empty((shape[0] * shape[1] + 1, n_parts, shape[2]), dtype=np.float32)
            for pos in positions:
                out[:, pos] = self._project_view(stack, n_parts, int(idx[pos]), buf)

        groups = [list(range(w, len(idx), self.threads)) for w in range(min(self.threads, len(idx)))]
        with single_threaded_blas():
            thread_map(work, groups, threads=self.threads)
        return [out[p] for p in range(n_parts)]

    # ------------------------------------------------------------------ one view
    def _project_view(
        self, stack: NDArray[np.float32], n_parts: int, view: int, vals: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """``(P, n_u, n_v)`` projections of the ``P`` images in ``stack`` at one view."""
        g = self.geometry
        k = self.oversample
        n = k * g.n_u  # fine transaxial size (= fine detector bins)
        nz = k * g.n_v
        delta = self.voxel_mm
        h = (n - 1) / 2.0
        th = math.radians(g.angles_deg[view])
        s, c = _snap(math.sin(th)), _snap(math.cos(th))
        u = (np.arange(n) - h) * delta  # fine bin centres (mm)
        lines = (np.arange(n) - h) * delta  # positions of the dominant axis' voxel lines (mm)
        if abs(c) >= abs(s):
            # rows of constant y: t = (y + u sin θ)/cos θ, x = u cos θ + t sin θ
            t = (lines[:, None] + u[None, :] * s) / c
            other = u[None, :] * c + t * s
            ds = delta / abs(c)
            order = np.arange(n) if c < 0 else np.arange(n)[::-1]  # nearest the detector first
        else:
            # columns of constant x: t = (x − u cos θ)/sin θ, y = −u sin θ + t cos θ
            t = (lines[:, None] - u[None, :] * c) / s
            other = -u[None, :] * s + t * c
            ds = delta / abs(s)
            order = np.arange(n) if s < 0 else np.arange(n)[::-1]
        t = t[order]
        other = other[order]
        line = order[:, None] * np.ones((1, n), dtype=np.int64)  # index along the dominant axis
        f = other / delta + h
        i0 = np.floor(f).astype(np.int64)
        w1 = (f - i0).astype(np.float32)
        w0 = np.float32(1.0) - w1
        ok0 = (i0 >= 0) & (i0 <= n - 1)
        ok1 = (i0 + 1 >= 0) & (i0 + 1 <= n - 1)
        w0 = np.where(ok0, w0, np.float32(0.0))
        w1 = np.where(ok1, w1, np.float32(0.0))
        a0 = np.clip(i0, 0, n - 1)
        a1 = np.clip(i0 + 1, 0, n - 1)
        if abs(c) >= abs(s):
            flat0, flat1 = a0 * n + line, a1 * n + line  # (i, j) = (other, line)
        else:
            flat0, flat1 = line * n + a0, line * n + a1  # (i, j) = (line, other)

        scale = np.float32(ds / g.bin_mm)
        w0 *= scale
        w1 *= scale
        touched = (w0 > 0) | (w1 > 0)
        if not touched.any():
            return np.zeros((n_parts, g.n_u, g.n_v), dtype=np.float32)
        # attenuated samples x·e^{−∫μ}·Δs/bin_mm of every ray, nearest the detector first; one
        # zero row at the end stands for "no sample"
        vals[-1] = 0.0  # vals: (n² + 1, P, nz), overwritten here
        mu_scale = np.float32(g.bin_mm / 10.0)  # (μ·Δs/bin_mm, cm⁻¹) → optical depth
        with_mu = stack.shape[1] > n_parts
        carry = np.zeros((n, nz), dtype=np.float32)  # optical depth between chunk and detector
        rows = max(1, _CHUNK_SAMPLES // max(1, n * stack.shape[1] * nz))
        for r0 in range(0, n, rows):
            r1 = min(n, r0 + rows)
            sl = slice(r0, r1)
            samp = _joseph(stack, flat0[sl], flat1[sl], w0[sl], w1[sl])  # (rows, n, P [+ 1], nz)
            out = vals[r0 * n : r1 * n].reshape(r1 - r0, n, n_parts, nz)
            if with_mu:
                tau = samp[:, :, n_parts] * mu_scale  # (rows, n, nz)
                half = tau * np.float32(0.5)
                tau[0] += carry
                for r in range(1, r1 - r0):
                    tau[r] += tau[r - 1]
                carry = tau[-1].copy()
                tau -= half  # Δs·(μ_r/2 + Σ_{r' nearer} μ_r')
                np.exp(-tau, out=tau)
                np.multiply(samp[:, :, :n_parts], tau[:, :, None, :], out=out)
            else:
                out[...] = samp[:, :, :n_parts]

        if not self.resolution_model:
            acc = vals[:-1].reshape(n, n, n_parts, nz).sum(axis=0)
        else:
            # depth slabs δ apart at t_c = (c − h)·δ (on the voxel centres of axis-aligned
            # views); each sample belongs to the nearest. The samples of one ray are ≥ δ apart
            # in depth, so a slab holds at most one per ray: slab c of ray m is the sample
            # ``pick[c, m]`` (or the zero row), gathered slab by slab.
            c0 = np.floor(t / delta + h + 0.5).astype(np.int64)
            cmin = int(c0[touched].min())
            n_slab = int(c0[touched].max()) + 1 - cmin
            flat_pick = np.full(n_slab * n, n * n, dtype=np.int64)
            ray = np.broadcast_to(np.arange(n), (n, n))
            flat_pick[(c0[touched] - cmin) * n + ray[touched]] = np.flatnonzero(touched)
            pick = flat_pick.reshape(n_slab, n)
            t_c = (np.arange(cmin, cmin + n_slab) - h) * delta
            sig = g.collimator.sigma_mm(g.radius_mm[view] - t_c) / delta  # fine bins
            var = sig**2
            acc = np.take(vals, pick[0], axis=0)
            # The tails of repeated 3-tap blurs fall below float32's normal range, and
            # arithmetic on denormal numbers is ~100x slower: every few slabs, values below
            # 1e-30 of the largest sample are flushed to zero by adding and subtracting
            # 1e-23·max (absolute change below 1e-30·max).
            big = float(np.abs(vals).max())
            flush = np.float32(1e-23 * big) if big > 0 else np.float32(0.0)
            for ci in range(1, n_slab):  # far → near
                dv = float(var[ci - 1] - var[ci])
                if dv > 0:
                    acc = _blur3(acc, dv)
                    if ci % 4 == 0 and flush > 0:
                        acc += flush
                        acc -= flush
                acc += np.take(vals, pick[ci], axis=0)
            ku = _gaussian_matrix(float(sig[-1]), n)
            kv = ku if nz == n else _gaussian_matrix(float(sig[-1]), nz)
            acc = (ku @ acc.reshape(n, n_parts * nz)).reshape(n, n_parts, nz)  # u blur
            acc = np.matmul(acc, kv)  # v blur (kv is symmetric)
        binned = acc.reshape(g.n_u, k, n_parts, g.n_v, k).sum(axis=(1, 4)) / np.float32(k * k)
        return np.ascontiguousarray(binned.transpose(1, 0, 2), dtype=np.float32)
