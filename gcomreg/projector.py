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
   ``(n_u², n_v)``; its transpose is the exact adjoint. Planes that no image voxel reaches at a
   view are dropped for that view.
2. **Attenuation**: voxel ``(c, a, k)`` is weighted by ``exp(−∫μ)`` from its centre to the
   detector face, ``∫μ ≈ bin_mm·(μ_c/2 + Σ_{c' > c} μ_c')`` (trapezoid rule along the rotated
   μ-map, which is rotated with the same matrix). The μ-map is in **cm⁻¹** on the image grid
   (converted to mm⁻¹ here). The factors are computed once per view and reused by forward
   and back projection.
3. **Collimator response** (``resolution_model=True``): each depth plane is blurred by a
   separable Gaussian in u and v whose FWHM is ``collimator.fwhm_mm(radius − t_c)``
   (``FWHM(d) = a + b·d``). The 1-D kernel is the Gaussian integrated over each detector bin
   (point source at a voxel centre, bin-integrated response), truncated at
   ``kernel_truncate_sigma`` sigmas (default 4, at least 3) and normalised to sum 1; the
   detector edge is a hard edge (counts blurred off the detector are lost). Each plane's
   kernel is a symmetric banded matrix ``K_c``; the v blur is a batched product with ``K_c``
   and the u blur plus the sum over depth is one matrix product with ``[K_0 … K_{n_c−1}]``.
   Both are exactly symmetric, so the backprojector is the exact adjoint.
4. **Sum over depth** onto the ``(n_u, n_v)`` detector.

The backprojector applies the transposes in reverse order. Forward and back run over views
on :mod:`gcomreg.parallel` threads (BLAS and scipy.sparse release the GIL), with OpenBLAS
kept single-threaded meanwhile (:mod:`gcomreg.blas`). Arrays are
float32; the dot-product test ``<H x, y> = <x, Hᵀ y>`` holds to about 1e-6 relative.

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

from gcomreg.blas import single_threaded_blas
from gcomreg.errors import InputError, MethodWarning
from gcomreg.geometry import AcquisitionGeometry, Collimator
from gcomreg.parallel import default_threads, thread_map
from gcomreg.resample import VoxelMap, interpolation_matrix

__all__ = [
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
    warning above a plausible value (Hounsfield units?). Shared with :mod:`gcomreg.raytrace`;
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


@dataclass(frozen=True)
class _View:
    """One view's geometric operators: the rotation (planes ``c0 ≤ c < c1``) and its transpose."""

    c0: int
    c1: int
    rot: sp.csr_matrix  # ((c1 − c0)·n_u, n_u²): image rows (i·n_u + j) → rotated rows (c·n_u + a)
    rot_t: sp.csr_matrix  # its transpose, stored as CSR for a fast product
    radius_mm: float


@dataclass(frozen=True)
class _Blur:
    """Collimator kernels of one radius: ``kv[c]`` (n_v × n_v), ``ku_cat`` = [K_0 … K_{n_c−1}]."""

    kv: NDArray[np.float32]  # (n_c, n_v, n_v), each exactly symmetric
    ku_cat: NDArray[np.float32]  # (n_u, n_c·n_u): ku_cat[a, c·n_u + a'] = K_c[a, a']


def _toeplitz_stack(sigmas_bins: NDArray[np.float64], n: int, truncate: float) -> NDArray[np.float32]:
    """``(len(sigmas), n, n)`` symmetric banded matrices ``K[c, a, a'] = w_c[|a − a'|]``."""
    w = np.zeros((len(sigmas_bins), n), dtype=np.float64)
    for c, s in enumerate(sigmas_bins):
        k = collimator_kernel(float(s), truncate=truncate)
        r = (len(k) - 1) // 2
        m = min(r, n - 1)
        w[c, : m + 1] = k[r : r + m + 1]
    idx = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    return np.ascontiguousarray(w[:, idx], dtype=np.float32)


class _Operators:
    """The μ-independent part of a projector: rotations per view and collimator kernels."""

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
        self.views: list[_View] = thread_map(self._build_view, range(g.n_views), threads=threads)
        self.blur: dict[float, _Blur] = {}
        if resolution_model:
            radii = sorted(set(g.radius_mm))
            for r, b in zip(radii, thread_map(self._build_blur, radii, threads=threads), strict=True):
                self.blur[r] = b

    def _build_view(self, view: int) -> _View:
        g = self.geometry
        n = g.n_u
        th = np.deg2rad(g.angles_deg[view])
        s, co = _snap(float(np.sin(th))), _snap(float(np.cos(th)))
        h = (n - 1) / 2.0
        hc = (self.n_c - 1) / 2.0
        # Rotated sample (c, a) sits at p = u_a·u(θ) + t_c·d(θ); in image voxel indices:
        # i = (a − h)·cos θ + (c − hc)·sin θ + h,  j = −(a − h)·sin θ + (c − hc)·cos θ + h.
        mat = np.array([[s, co, 0.0], [co, -s, 0.0], [0.0, 0.0, 0.0]])
        off = np.array([h - hc * s - h * co, h - hc * co + h * s, 0.0])
        full = interpolation_matrix(
            input_shape=(n, n, 1),
            output_shape=(self.n_c, n, 1),
            vmap=VoxelMap(mat, off),
            interp="linear",
        )
        used = np.flatnonzero(np.diff(full.indptr).reshape(self.n_c, n).any(axis=1))
        c0, c1 = (int(used[0]), int(used[-1]) + 1) if len(used) else (0, 1)
        rot = sp.csr_matrix(full[c0 * n : c1 * n], dtype=np.float32)
        rot.sort_indices()
        rot_t = sp.csr_matrix(rot.T, dtype=np.float32)
        rot_t.sort_indices()
        return _View(c0=c0, c1=c1, rot=rot, rot_t=rot_t, radius_mm=float(g.radius_mm[view]))

    def _build_blur(self, radius_mm: float) -> _Blur:
        g = self.geometry
        sig = g.collimator.sigma_mm(radius_mm - self.depth_mm) / g.bin_mm
        kv = _toeplitz_stack(sig, g.n_v, self.truncate)
        ku = kv if g.n_u == g.n_v else _toeplitz_stack(sig, g.n_u, self.truncate)
        ku_cat = np.ascontiguousarray(ku.transpose(1, 0, 2).reshape(g.n_u, self.n_c * g.n_u))
        return _Blur(kv=kv, ku_cat=ku_cat)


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
        Worker threads over views (default :func:`gcomreg.parallel.default_threads`).

    Memory: the rotations take about ``16·n_c·n_u`` bytes per view, the attenuation factors
    ``4·n_c·n_u·n_v`` bytes per view, the collimator kernels ``8·n_c·n_u²`` bytes per distinct
    radius (``n_c ≈ 1.41·n_u``): about 0.7 GB for the factors at 128³ with 60 views.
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
        self._att: list[NDArray[np.float32] | None] = [None] * geometry.n_views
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

    # ------------------------------------------------------------------ attenuation
    def with_mu_map(self, mu_map_cm: ArrayLike | None) -> SpectProjector:
        """A projector with another μ-map that shares this one's rotations and kernels."""
        new = copy.copy(self)
        new._att = [None] * self.n_views
        new._set_mu(mu_map_cm)
        return new

    def _set_mu(self, mu_map_cm: ArrayLike | None) -> None:
        grid = f"the projections' image grid is {self.image_shape} (n_u, n_u, n_v)"
        self._mu = None if mu_map_cm is None else checked_mu_rows(mu_map_cm, image_shape=self.image_shape, grid=grid)

    def _attenuation(self, view: int) -> NDArray[np.float32] | None:
        """``(c1 − c0, n_u, n_v)`` factors ``exp(−∫μ)`` from each rotated voxel to the detector."""
        if self._mu is None:
            return None
        att = self._att[view]
        if att is None:
            op = self._ops.views[view]
            g = self.geometry
            # μ in cm⁻¹ → mm⁻¹, times the plane spacing: optical depth of each rotated voxel.
            tau = (op.rot @ self._mu).reshape(op.c1 - op.c0, g.n_u, g.n_v)
            tau *= np.float32(g.bin_mm / 10.0)
            tail = np.cumsum(tau[::-1], axis=0, dtype=np.float32)[::-1]  # Σ_{c' ≥ c}
            tail -= np.float32(0.5) * tau
            att = np.ascontiguousarray(np.exp(-tail), dtype=np.float32)
            self._att[view] = att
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

    # per-view pieces: H_θ = S_θ · A_θ · R_θ (S: collimator blur and depth sum, A: attenuation)
    def _rotate(self, x2: NDArray[np.float32], view: int) -> NDArray[np.float32]:
        """``A_θ R_θ x``: the rotated, attenuated image ``(nc·n_u, n_v)`` (a new array)."""
        op = self._ops.views[view]
        p: NDArray[np.float32] = op.rot @ x2
        att = self._attenuation(view)
        if att is not None:
            p *= att.reshape(p.shape)
        return p

    def _rotate_t(self, q: NDArray[np.float32], view: int, weight: float | None) -> NDArray[np.float32]:
        """``R_θᵀ A_θ (w·q)`` for ``q`` of shape ``(nc·n_u, n_v)`` (``q`` is not modified)."""
        op = self._ops.views[view]
        att = self._attenuation(view)
        if att is not None:
            q = q * att.reshape(q.shape)
            if weight is not None:
                q *= np.float32(weight)
        elif weight is not None:
            q = q * np.float32(weight)
        return op.rot_t @ q

    def _spread(self, x: NDArray[np.float32], view: int, *, adjoint: bool = False) -> NDArray[np.float32]:
        """``S_θ p``: collimator blur of each depth plane and sum over depth, ``(nc·n_u, n_v)`` →
        ``(n_u, n_v)``; with ``adjoint``, ``S_θᵀ y`` → ``(nc·n_u, n_v)``, its exact transpose."""
        ops = self._ops
        op = ops.views[view]
        g = ops.geometry
        nc = op.c1 - op.c0
        if not ops.resolution_model:
            if adjoint:
                return np.broadcast_to(x, (nc, g.n_u, g.n_v)).reshape(nc * g.n_u, g.n_v)
            return x.reshape(nc, g.n_u, g.n_v).sum(axis=0)
        b = ops.blur[op.radius_mm]
        ku = b.ku_cat[:, op.c0 * g.n_u : op.c1 * g.n_u]
        if adjoint:
            q = ku.T @ x
            p = np.matmul(q.reshape(nc, g.n_u, g.n_v), b.kv[op.c0 : op.c1])  # K_c is symmetric
            return p.reshape(nc * g.n_u, g.n_v)
        q = np.matmul(x.reshape(nc, g.n_u, g.n_v), b.kv[op.c0 : op.c1])  # v blur per plane
        return ku @ q.reshape(nc * g.n_u, g.n_v)  # u blur and sum over depth


# ---------------------------------------------------------------------- several μ-maps at once
_FwdTerm = tuple[SpectProjector, NDArray[np.float32], NDArray[np.float32] | None]
_BackTerm = tuple[SpectProjector, NDArray[np.float32] | None]


def _groups(n: int, threads: int) -> list[list[int]]:
    t = max(1, min(threads, n))
    return [list(range(w, n, t)) for w in range(t)]


def _forward_terms(terms: list[_FwdTerm], idx: NDArray[np.int64]) -> NDArray[np.float32]:
    """``Σ_s w_s[view] S_θ A_θ(μ_s) R_θ x_s``: one collimator blur per view for all terms."""
    base = terms[0][0]
    g = base.geometry
    out = np.empty((len(idx), g.n_u, g.n_v), dtype=np.float32)

    def work(positions: list[int]) -> None:
        for pos in positions:
            view = int(idx[pos])
            acc: NDArray[np.float32] | None = None
            for proj, x2, w in terms:
                wv = None if w is None else float(w[pos])
                if wv == 0.0:
                    continue
                p = proj._rotate(x2, view)
                if wv is not None and wv != 1.0:
                    p *= np.float32(wv)
                if acc is None:
                    acc = p
                else:
                    acc += p
            if acc is None:
                out[pos] = 0.0
            else:
                out[pos] = base._spread(acc, view)

    with single_threaded_blas():
        thread_map(work, _groups(len(idx), base.threads), threads=base.threads)
    return out


def _back_terms(y: NDArray[np.float32], terms: list[_BackTerm], idx: NDArray[np.int64]) -> list[NDArray[np.float32]]:
    """``[Σ_θ w_s[θ] R_θᵀ A_θ(μ_s) S_θᵀ y_θ for each term s]``, as ``(n_u², n_v)`` arrays."""
    base = terms[0][0]
    g = base.geometry

    def work(positions: list[int]) -> list[NDArray[np.float32]]:
        accs = [np.zeros((g.n_u * g.n_u, g.n_v), dtype=np.float32) for _ in terms]
        for pos in positions:
            view = int(idx[pos])
            ws = [None if w is None else float(w[pos]) for _, w in terms]
            if all(wv == 0.0 for wv in ws):
                continue
            q = base._spread(y[pos], view, adjoint=True)
            for (proj, _), wv, acc in zip(terms, ws, accs, strict=True):
                if wv == 0.0:
                    continue
                acc += proj._rotate_t(q, view, None if wv == 1.0 else wv)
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
