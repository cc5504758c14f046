"""OSEM for SPECT, and OSEM that models known rigid motion (pure numpy/scipy).

OSEM (Hudson & Larkin 1994; MLEM is one subset)
-----------------------------------------------
For the views ``S_m`` of subset ``m``::

    x ← x / s_m · H_mᵀ ( y_m / (H_m x + r_m) ),   s_m = H_mᵀ 1

with ``y`` the measured photopeak counts, ``r`` an additive term (the scatter estimate, or 0),
and ``s_m`` the subset's sensitivity image, computed once before the first iteration. The
update is multiplicative, so a non-negative start stays non-negative. A subset leaves the voxels
it does not see (``s_m`` below 1e-6 of its maximum) unchanged; voxels no subset sees are 0. The
start is a uniform image scaled so that its projections hold as many counts as ``y − r``.

Subsets and their order
-----------------------
Subset ``m`` of ``M`` holds the views ``m, m + M, m + 2M, …`` (acquisition order), so every
subset spans the whole arc. Subsets are visited in a **greedy maximin order**
(:func:`subset_order`): each next subset is the unvisited one farthest in angle from all
subsets visited so far, ties broken by the distance from the previous one. For ``M = 2^k`` this
is the bit-reversal order (``M = 8``: 0 4 2 6 1 5 3 7; ``M = 10``: 0 5 2 7 1 6 3 8 4 9);
successive subsets are always at least ``M // 4`` view steps apart.

Scatter (``scatter='dew' | 'tew'``)
-----------------------------------
The scatter estimate ``r`` is **added** to the forward model (``y ≈ H x + r``), never
subtracted from the data, so the counts keep their Poisson statistics:

* ``dew`` (dual energy window, Jaszczak et al. 1984): ``r = k · C_lower``, the counts of the
  ``scatter_lower`` window times ``k`` (default 0.5, Jaszczak's value);
* ``tew`` (triple energy window, Ogawa et al. 1991):
  ``r = (C_lower / W_lower + C_upper / W_upper) · W_peak / 2``, the ``W`` window widths in keV
  from the acquisition geometry.

Motion-modelled OSEM (Feng et al., paper sec. II.A and their ref. [20])
-----------------------------------------------------------------------
With a :class:`~gcomreg.schedule.MotionSchedule` (states ``M_s``: reference point → state point;
weights ``w_θs``: time fraction of view θ in state s) the system matrix of view θ is::

    forward:  y_θ = Σ_s w_θs H_θ(μ_s) M_s x        back:  Σ_s w_θs M_sᵀ H_θ(μ_s)ᵀ y_θ

``M_s`` moves the image content by the motion: the moved image at ``y`` is the reference image
sampled at ``M_s⁻¹·y`` (:func:`gcomreg.resample.voxel_map` with ``motion = M_s.inverse()``),
as an explicit sparse matrix (3-D Gaussian interpolation, the paper's ref. [20], or
trilinear), whose transpose is the exact adjoint. ``μ_s`` is the μ-map moved by the same
matrix, and each state's attenuation factors are computed once. A state whose weight is 0 at a
view is skipped there, and a state whose motion is the identity (within 1e-9; the reference
state) is not resampled at all (so, with Gaussian interpolation, not smoothed either).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import Progress, progress_or_noop, slabs, thread_map
from gcomreg.errors import InputError, MethodWarning
from gcomreg.fov import FieldOfView, acquisition_fov
from gcomreg.geometry import ProjectionData, fwhm_to_sigma
from gcomreg.motion import RigidMotion
from gcomreg.resample import GAUSSIAN_SIGMA_VOX, interpolation_matrix, move_image, voxel_map, warn_counts_outside
from gcomreg.schedule import MotionSchedule
from gcomreg.system.cache import array_digest, system_cache
from gcomreg.system.projector import DEFAULT_KERNEL_TRUNCATE, SpectProjector, back_mixture, forward_mixture
from gcomreg.system.sparse_products import CsrArrays, add_product
from gcomreg.volume import Volume

__all__ = [
    "DEFAULT_OSEM",
    "DEW_K_DEFAULT",
    "MOTION_INTERPOLATIONS",
    "SCATTER_METHODS",
    "IterationCallback",
    "MotionModelledSystem",
    "OsemResult",
    "OsemSettings",
    "Reconstruction",
    "SystemModel",
    "mu_map_in_pose",
    "osem",
    "postfilter",
    "reconstruct",
    "reconstruct_motion",
    "scatter_estimate",
    "subset_order",
    "subset_views",
]

SCATTER_METHODS = ("none", "dew", "tew")
#: Jaszczak's DEW factor: scatter in the photopeak = k · counts in the lower window.
DEW_K_DEFAULT = 0.5
MOTION_INTERPOLATIONS = ("gaussian", "linear")

#: ``callback(iteration, image)`` after each iteration (1-based; the image is an unfiltered copy).
IterationCallback = Callable[[int, NDArray[np.float32]], None]

_SENSITIVITY_FLOOR = 1e-6
#: A state motion within this of the identity matrix (mm, and radians) is not resampled.
_IDENTITY_ATOL = 1e-9


class SystemModel(Protocol):
    """A linear system ``H`` (image → projections) with its exact adjoint, view by view."""

    @property
    def n_views(self) -> int: ...

    @property
    def image_shape(self) -> tuple[int, int, int]: ...

    def forward(
        self, image: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]: ...

    def back(
        self, projections: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]: ...


# ---------------------------------------------------------------------- subsets
def subset_views(n_views: int, n_subsets: int) -> tuple[NDArray[np.int64], ...]:
    """Interleaved subsets: subset ``m`` holds views ``m, m + M, m + 2M, …`` (``M = n_subsets``)."""
    if not 1 <= n_subsets <= n_views:
        raise InputError(
            f"the number of subsets must be between 1 and the number of views ({n_views}), got {n_subsets}"
        )
    return tuple(np.arange(m, n_views, n_subsets, dtype=np.int64) for m in range(n_subsets))


def subset_order(n_subsets: int) -> tuple[int, ...]:
    """Visiting order of ``n_subsets`` interleaved subsets, spread as widely as possible.

    Subset ``m`` is offset by ``m`` view steps, so the angular distance between subsets ``a``
    and ``b`` is their circular index distance ``min(|a − b|, M − |a − b|)``. Starting from
    subset 0, each next subset is the unvisited one farthest from *all* visited subsets,
    ties broken by the distance from the previous subset, then by the lowest index (a greedy
    maximin order). For ``M = 2^k`` this is the bit-reversal order; successive subsets are
    always at least ``M // 4`` apart.

    >>> subset_order(8)
    (0, 4, 2, 6, 1, 5, 3, 7)
    >>> subset_order(10)
    (0, 5, 2, 7, 1, 6, 3, 8, 4, 9)
    """
    if n_subsets < 1:
        raise InputError("need at least one subset")
    m = n_subsets

    def dist(a: int, b: int) -> int:
        return min((a - b) % m, (b - a) % m)

    order = [0]
    left = list(range(1, m))
    while left:
        best = max(left, key=lambda c: (min(dist(c, v) for v in order), dist(c, order[-1]), -c))
        order.append(best)
        left.remove(best)
    return tuple(order)


# ---------------------------------------------------------------------- OSEM
@dataclass(frozen=True)
class _Sensitivities:
    """Per subset (in visiting order): ``1 / s_m`` where the subset sees a voxel (0 elsewhere) and
    the flat indices it does not see; ``seen``: voxels some subset sees; ``total``: ``Σ_m Σ s_m``."""

    inverse: list[NDArray[np.float32]]
    unseen: list[NDArray[np.intp]]
    seen: NDArray[np.bool_]
    total: float

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self.inverse) + sum(a.nbytes for a in self.unseen) + self.seen.nbytes)


def _subset_sensitivities(
    system: SystemModel,
    groups: tuple[NDArray[np.int64], ...],
    order: tuple[int, ...],
    *,
    bins: tuple[int, int],
    progress: Callable[[str, float], None],
) -> _Sensitivities:
    """The subsets' sensitivity images ``s_m = H_mᵀ 1``, from the system-model cache when the
    system has a ``cache_key`` (a projector or a motion-modelled system: they depend on the
    system and the subsets only, not on the counts)."""
    key = getattr(system, "cache_key", None)
    ckey = None if key is None else ("sensitivity", key, bins, tuple(tuple(int(v) for v in groups[m]) for m in order))
    if ckey is not None:
        hit = system_cache.get(ckey)
        if hit is not None:
            for n in range(len(order)):  # the same progress as when they are computed
                progress("sensitivity", (n + 1) / len(order))
            return hit
    g_shape = system.image_shape
    inv_sens: list[NDArray[np.float32]] = []
    unseen: list[NDArray[np.intp]] = []  # flat indices a subset does not see: left unchanged
    seen = np.zeros(g_shape, dtype=bool)
    total_sens = 0.0
    for n, m in enumerate(order):
        v = groups[m]
        ones = np.ones((len(v), *bins), dtype=np.float32)
        s = system.back(ones, views=v)
        ok = s > _SENSITIVITY_FLOOR * float(s.max()) if s.size and float(s.max()) > 0 else np.zeros(s.shape, bool)
        inv = np.zeros(s.shape, dtype=np.float32)
        np.divide(np.float32(1.0), s, out=inv, where=ok)
        inv_sens.append(inv)
        unseen.append(np.flatnonzero(~ok))
        seen |= ok
        total_sens += float(s.sum(dtype=np.float64))
        progress("sensitivity", (n + 1) / len(order))
    arrays: list[NDArray[np.generic]] = [*inv_sens, *unseen, seen]
    for a in arrays:
        a.setflags(write=False)  # shared through the cache: read only
    out = _Sensitivities(inv_sens, unseen, seen, total_sens)
    if ckey is not None:
        out = system_cache.put(ckey, out, nbytes=out.nbytes)
    return out


@dataclass(frozen=True)
class OsemResult:
    """The OSEM estimate (``(n_u, n_u, n_v)`` float32, unfiltered) and how it was obtained.

    ``subsets`` lists the views of each subset in the order they were visited.
    """

    image: NDArray[np.float32]
    iterations: int
    subsets: tuple[tuple[int, ...], ...]
    seconds_setup: float
    seconds_per_iteration: tuple[float, ...]


def _check_counts(y: NDArray[np.float32], name: str) -> None:
    if not np.all(np.isfinite(y)):
        raise InputError(f"the {name} hold NaN or Inf")
    if y.size and float(y.min()) < 0:
        raise InputError(f"the {name} hold negative values (min {float(y.min()):.4g})")


def osem(
    counts: ArrayLike,
    system: SystemModel,
    *,
    iterations: int,
    subsets: int,
    additive: ArrayLike | None = None,
    initial: ArrayLike | None = None,
    progress: Progress | None = None,
    callback: IterationCallback | None = None,
) -> OsemResult:
    """OSEM of ``counts`` (``(n_views, n_u, n_v)``) for ``system``; MLEM with ``subsets=1``.

    ``additive`` (same shape, ≥ 0) is the term ``r`` in ``y ≈ H x + r`` (scatter). ``initial``
    (non-negative, image shape) replaces the uniform start. ``progress("sensitivity" |
    "osem", fraction)`` is called per subset; ``callback(iteration, image)`` after each iteration.
    """
    report = progress_or_noop(progress)
    y = np.asarray(counts, dtype=np.float32)
    n_views = system.n_views
    if y.ndim != 3 or y.shape[0] != n_views:
        raise InputError(f"the projections have shape {y.shape}, expected ({n_views}, n_u, n_v)")
    _check_counts(y, "projections")
    r = None
    if additive is not None:
        r = np.asarray(additive, dtype=np.float32)
        if r.shape != y.shape:
            raise InputError(f"the additive (scatter) term has shape {r.shape}, expected {y.shape}")
        _check_counts(r, "additive (scatter) term")
    if iterations < 1:
        raise InputError(f"need at least one iteration, got {iterations}")
    groups = subset_views(n_views, subsets)
    order = subset_order(subsets)
    t0 = time.perf_counter()

    sens = _subset_sensitivities(system, groups, order, bins=(int(y.shape[1]), int(y.shape[2])), progress=report)
    inv_sens, unseen, seen, total_sens = sens.inverse, sens.unseen, sens.seen, sens.total

    if initial is None:
        net = float(y.sum(dtype=np.float64)) - (float(r.sum(dtype=np.float64)) if r is not None else 0.0)
        level = net / total_sens if total_sens > 0 and net > 0 else 1.0
        x = np.where(seen, np.float32(level), np.float32(0.0)).astype(np.float32)
    else:
        x = np.array(initial, dtype=np.float32)
        if x.shape != system.image_shape:
            raise InputError(f"the initial image has shape {x.shape}, expected {system.image_shape}")
        _check_counts(x, "initial image")
    setup = time.perf_counter() - t0

    per_iter: list[float] = []
    total_steps = iterations * len(order)
    step = 0
    for it in range(iterations):
        t_it = time.perf_counter()
        for n, m in enumerate(order):
            v = groups[m]
            est = system.forward(x, views=v)
            if r is not None:
                est += r[v]
            ratio = np.zeros_like(est)
            np.divide(y[v], est, out=ratio, where=est > 0)
            update = system.back(ratio, views=v)
            update *= inv_sens[n]
            if unseen[n].size:
                update.flat[unseen[n]] = 1.0
            x *= update
            step += 1
            report("osem", step / total_steps)
        per_iter.append(time.perf_counter() - t_it)
        if callback is not None:
            callback(it + 1, x.copy())
    return OsemResult(
        image=x,
        iterations=iterations,
        subsets=tuple(tuple(int(i) for i in groups[m]) for m in order),
        seconds_setup=setup,
        seconds_per_iteration=tuple(per_iter),
    )


# ---------------------------------------------------------------------- scatter, post-filter
def scatter_estimate(data: ProjectionData, *, method: str, dew_k: float = DEW_K_DEFAULT) -> NDArray[np.float32] | None:
    """Scatter in the photopeak window, ``(n_views, n_u, n_v)`` counts (``None`` for ``none``).

    ``dew``: ``k · C_lower``; ``tew``: ``(C_lower/W_lower + C_upper/W_upper) · W_peak / 2``
    (window widths W in keV). The windows are named ``scatter_lower`` / ``scatter_upper``.
    """
    if method not in SCATTER_METHODS:
        raise InputError(f"unknown scatter correction {method!r}; choose from {', '.join(SCATTER_METHODS)}")
    if method == "none":
        return None
    need = ("scatter_lower",) if method == "dew" else ("scatter_lower", "scatter_upper")
    have = [w.name for w in data.geometry.windows]
    missing = [n for n in need if n not in data.windows]
    if missing:
        raise InputError(
            f"{method.upper()} scatter correction needs the energy window(s) {', '.join(missing)}; "
            f"the projections have {', '.join(have)}"
        )
    lower = data.windows["scatter_lower"].astype(np.float64)
    if method == "dew":
        if not dew_k >= 0:
            raise InputError(f"the DEW factor k must be non-negative, got {dew_k}")
        return (dew_k * lower).astype(np.float32)
    g = data.geometry
    w_pk = g.window("photopeak").width_kev
    w_lo = g.window("scatter_lower").width_kev
    w_up = g.window("scatter_upper").width_kev
    if not (w_lo > 0 and w_up > 0 and w_pk > 0):
        raise InputError("TEW scatter correction needs positive window widths (keV)")
    upper = data.windows["scatter_upper"].astype(np.float64)
    return ((lower / w_lo + upper / w_up) * (w_pk / 2.0)).astype(np.float32)


def postfilter(image: ArrayLike, *, fwhm_mm: float, voxel_mm: float) -> NDArray[np.float32]:
    """3-D Gaussian post-filter of ``fwhm_mm`` (zero outside the grid, kernel to 4 sigmas)."""
    x = np.asarray(image, dtype=np.float32)
    if fwhm_mm < 0:
        raise InputError(f"the post-filter FWHM must be >= 0 mm, got {fwhm_mm}")
    if fwhm_mm == 0:
        return x.copy()
    sigma = float(fwhm_to_sigma(fwhm_mm)) / voxel_mm
    return ndi.gaussian_filter(x, sigma, mode="constant", cval=0.0, truncate=4.0).astype(np.float32)


# ---------------------------------------------------------------------- motion
class _RowBlocks:
    """A CSR matrix whose row blocks are multiplied on worker threads (``out = A @ x``).

    scipy's sparse loops release the GIL, so the blocks run in parallel; each block adds into
    its own slice of the result (:func:`gcomreg.system.sparse_products.add_product`, no temporaries).
    """

    def __init__(self, matrix: CsrArrays, *, parts: int) -> None:
        self.matrix = matrix
        self.shape = matrix.shape
        self.slices = list(slabs(int(matrix.shape[0]), parts))

    def matvec(self, x: NDArray[np.float32], *, threads: int) -> NDArray[np.float32]:
        out = np.zeros(self.shape[0], dtype=np.float32)

        def work(k: int) -> None:
            s = self.slices[k]
            add_product(self.matrix, x, out[s], rows=(s.start, s.stop))

        thread_map(work, range(len(self.slices)), threads=threads)
        return out


@dataclass(frozen=True)
class _StateMatrices:
    """One motion state's interpolation matrix ``W`` (moved image = ``W x``) and ``Wᵀ``, as CSR."""

    move: CsrArrays
    move_t: CsrArrays

    @property
    def nbytes(self) -> int:
        return self.move.nbytes + self.move_t.nbytes


def _state_matrices(
    shape: tuple[int, int, int],
    affine: NDArray[np.float64],
    motion: RigidMotion,
    *,
    interp: str,
    gaussian_sigma_vox: float,
) -> _StateMatrices:
    """``W`` and ``Wᵀ`` of ``motion`` on the grid, from the system-model cache (built on a miss:
    the key is the grid, the affine, the motion's matrix and the kernel, all exact)."""

    def build() -> _StateMatrices:
        # Moving content by M: the moved image at y is the reference image at M⁻¹·y.
        vmap = voxel_map(reference_affine=affine, moving_affine=affine, motion=motion.inverse())
        w = interpolation_matrix(
            input_shape=shape,
            output_shape=shape,
            vmap=vmap,
            interp=interp,
            gaussian_sigma_vox=gaussian_sigma_vox,
        )
        return _StateMatrices(CsrArrays(w), CsrArrays(sp.csr_matrix(w.T)))

    key = (
        "motion",
        tuple(int(n) for n in shape),
        tuple(float(v) for v in np.asarray(affine, dtype=np.float64).ravel()),
        tuple(float(v) for v in np.asarray(motion.matrix, dtype=np.float64).ravel()),
        interp,
        float(gaussian_sigma_vox) if interp == "gaussian" else None,
    )
    return system_cache.get_or_build(key, build, nbytes=lambda m: m.nbytes)


class MotionModelledSystem:
    """``y_θ = Σ_s w_θs H_θ(μ_s) M_s x`` and its exact adjoint ``Σ_s w_θs M_sᵀ H_θ(μ_s)ᵀ``.

    ``projector`` supplies the geometry, the collimator model and the reference μ-map (cm⁻¹,
    or none); ``schedule`` the states (reference → state, world mm) and per-view weights.
    ``interp`` is ``gaussian`` (3-D Gaussian interpolation, σ = ``gaussian_sigma_vox``) or
    ``linear`` (trilinear). A state whose motion is the identity is not resampled.
    """

    def __init__(
        self,
        projector: SpectProjector,
        schedule: MotionSchedule,
        *,
        interp: str = "gaussian",
        gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    ) -> None:
        if interp not in MOTION_INTERPOLATIONS:
            raise InputError(f"unknown interpolation {interp!r}; choose from {', '.join(MOTION_INTERPOLATIONS)}")
        if schedule.n_views != projector.n_views:
            raise InputError(
                f"the motion schedule has {schedule.n_views} views but the projections have {projector.n_views}"
            )
        self.projector = projector
        self.schedule = schedule
        self.interp = interp
        self._sigma = float(gaussian_sigma_vox)
        shape = projector.image_shape
        affine = projector.image_affine()
        self._weights = np.asarray(schedule.weights, dtype=np.float32)
        threads = projector.threads
        self._moves: list[_RowBlocks | None] = []
        self._moves_t: list[_RowBlocks | None] = []
        self._projectors: list[SpectProjector] = []
        mu = projector.mu_map_cm
        for s, motion in enumerate(schedule.states):
            used = np.flatnonzero(self._weights[:, s] > 0)
            if np.allclose(motion.matrix, np.eye(4), rtol=0.0, atol=_IDENTITY_ATOL):
                self._moves.append(None)
                self._moves_t.append(None)
                self._projectors.append(projector)
                projector.precompute(views=used)
                continue
            mats = _state_matrices(shape, affine, motion, interp=interp, gaussian_sigma_vox=gaussian_sigma_vox)
            self._moves.append(_RowBlocks(mats.move, parts=threads))
            self._moves_t.append(_RowBlocks(mats.move_t, parts=threads))
            if mu is None:
                self._projectors.append(projector)
            else:
                mu_s = self._moves[-1].matvec(np.ravel(mu), threads=threads).reshape(shape)  # type: ignore[union-attr]
                p_s = projector.with_mu_map(mu_s)
                p_s.precompute(views=used)
                self._projectors.append(p_s)

    @property
    def n_views(self) -> int:
        return self.projector.n_views

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return self.projector.image_shape

    @property
    def n_states(self) -> int:
        return self.schedule.n_states

    @property
    def cache_key(self) -> tuple[object, ...]:
        """What the system depends on (the projector's key, the states' motions, the weights and
        the kernel): the key of its sensitivity images in the system-model cache."""
        return (
            "motion-system",
            self.projector.cache_key,
            tuple(tuple(float(v) for v in np.ravel(m.matrix)) for m in self.schedule.states),
            array_digest(self._weights),
            self.interp,
            self._sigma if self.interp == "gaussian" else None,
        )

    def move(self, image: ArrayLike, *, state: int) -> NDArray[np.float32]:
        """``M_s x``: the image content moved into state ``s`` (same grid)."""
        return self._apply(self._moves[state], image)

    def move_adjoint(self, image: ArrayLike, *, state: int) -> NDArray[np.float32]:
        """``M_sᵀ b``: the exact transpose of :meth:`move`."""
        return self._apply(self._moves_t[state], image)

    def _apply(self, matrix: _RowBlocks | None, image: ArrayLike) -> NDArray[np.float32]:
        """``matrix`` (one of the state matrices; ``None``: the identity) times the image."""
        x = np.asarray(image, dtype=np.float32)
        if matrix is None:
            return x.copy()
        return matrix.matvec(np.ascontiguousarray(x).ravel(), threads=self.projector.threads).reshape(x.shape)

    def _index(self, views: Sequence[int] | NDArray[np.integer] | None) -> NDArray[np.int64]:
        if views is None:
            return np.arange(self.n_views, dtype=np.int64)
        return np.asarray(views, dtype=np.int64).reshape(-1)

    def _present(self, idx: NDArray[np.int64]) -> tuple[list[int], NDArray[np.float32]]:
        w = self._weights[idx]
        present = [s for s in range(self.n_states) if bool(np.any(w[:, s] > 0))]
        return present, np.ascontiguousarray(w[:, present])

    def forward(
        self, image: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]:
        """``Σ_s w_θs H_θ(μ_s) M_s x`` for the selected views → ``(len(views), n_u, n_v)``."""
        x = np.asarray(image, dtype=np.float32)
        if x.shape != self.image_shape:
            raise InputError(f"the image has shape {x.shape}, expected {self.image_shape}")
        idx = self._index(views)
        present, w = self._present(idx)
        if not present:
            g = self.projector.geometry
            return np.zeros((len(idx), g.n_u, g.n_v), dtype=np.float32)
        images = [x if self._moves[s] is None else self.move(x, state=s) for s in present]
        return forward_mixture([self._projectors[s] for s in present], images, weights=w, views=idx)

    def back(
        self, projections: ArrayLike, *, views: Sequence[int] | NDArray[np.integer] | None = None
    ) -> NDArray[np.float32]:
        """``Σ_s M_sᵀ Σ_θ w_θs H_θ(μ_s)ᵀ y_θ``: the exact adjoint of :meth:`forward`."""
        idx = self._index(views)
        g = self.projector.geometry
        y = np.asarray(projections, dtype=np.float32)
        if y.shape != (len(idx), g.n_u, g.n_v):
            raise InputError(f"the projections have shape {y.shape}, expected {(len(idx), g.n_u, g.n_v)}")
        present, w = self._present(idx)
        acc = np.zeros(self.image_shape, dtype=np.float32)
        if not present:
            return acc
        parts = back_mixture([self._projectors[s] for s in present], y, weights=w, views=idx)
        for s, b in zip(present, parts, strict=True):
            acc += b if self._moves[s] is None else self.move_adjoint(b, state=s)
        return acc


# ---------------------------------------------------------------------- high level
@dataclass(frozen=True)
class Reconstruction:
    """A reconstructed image on the acquisition's image grid and how it was made.

    ``image``: ``(n_u, n_u, n_v)`` float32, post-filtered if asked; ``affine``:
    ``geometry.image_affine()`` (voxel → world mm RAS+). ``subsets``: views per subset in
    visiting order. ``motion_states``: number of motion states modelled (0 for plain OSEM).
    ``fov``: where the image was measured (:func:`gcomreg.fov.acquisition_fov`: the cylinder
    every view sees, within the detector's axial extent).
    """

    image: NDArray[np.float32]
    affine: NDArray[np.float64]
    iterations: int
    subsets: tuple[tuple[int, ...], ...]
    attenuation_correction: bool
    resolution_model: bool
    scatter: str
    postfilter_fwhm_mm: float
    motion_states: int
    interp: str | None
    seconds_setup: float
    seconds_per_iteration: tuple[float, ...]
    fov: FieldOfView | None = None

    @property
    def seconds(self) -> float:
        return self.seconds_setup + sum(self.seconds_per_iteration)

    @property
    def volume(self) -> Volume:
        """The image as a :class:`~gcomreg.volume.Volume` with its affine and field of view."""
        return Volume(self.image, self.affine, self.fov)


@dataclass(frozen=True)
class OsemSettings:
    """The settings of one OSEM reconstruction, with their defaults (the one place they are set).

    :func:`reconstruct`, :func:`reconstruct_motion` and :func:`gcomreg.estimate.realign.realign` take one
    as ``osem=``; the CLI's reconstruction options (``--iterations``, ``--subsets``,
    ``--no-resolution-model``, ``--scatter``, ``--dew-k``, ``--postfilter``) build one.

    Parameters
    ----------
    iterations : int
        OSEM iterations (≥ 1; each visits every subset once).
    subsets : int
        Ordered subsets (≥ 1; 1 is MLEM), at most the number of views; subset ``m`` holds the
        views ``m, m + M, …`` (:func:`subset_views`).
    resolution_model : bool
        Put the collimator's depth-dependent response (Gaussian, FWHM in mm from the
        collimator) in the forward model (resolution modelling); ``False``: ideal parallel holes.
    scatter : str
        Scatter estimate added to the forward model, never subtracted from the data: ``"none"``,
        ``"dew"`` (dual energy window, ``dew_k`` · lower-window counts) or ``"tew"`` (triple
        energy window); :func:`scatter_estimate`.
    dew_k : float
        DEW factor ``k`` (dimensionless, ≥ 0): scatter in the photopeak = k · lower-window counts.
    postfilter_fwhm_mm : float
        FWHM (mm, ≥ 0) of the 3-D Gaussian post-filter applied to the final image; 0: none.
    kernel_truncate_sigma : float
        Extent of the collimator kernels, in standard deviations (> 0).
    """

    iterations: int = 6
    subsets: int = 10
    resolution_model: bool = True
    scatter: str = "none"
    dew_k: float = DEW_K_DEFAULT
    postfilter_fwhm_mm: float = 0.0
    kernel_truncate_sigma: float = DEFAULT_KERNEL_TRUNCATE

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise InputError(f"need at least one iteration, got {self.iterations}")
        if self.subsets < 1:
            raise InputError(f"need at least one subset, got {self.subsets}")
        if self.scatter not in SCATTER_METHODS:
            raise InputError(f"unknown scatter correction {self.scatter!r}; choose from {', '.join(SCATTER_METHODS)}")
        if not self.dew_k >= 0:
            raise InputError(f"the DEW factor k must be >= 0, got {self.dew_k}")
        if not self.postfilter_fwhm_mm >= 0:
            raise InputError(f"the post-filter FWHM must be >= 0 mm, got {self.postfilter_fwhm_mm}")
        if not self.kernel_truncate_sigma > 0:
            raise InputError(f"the kernel truncation must be > 0 standard deviations, got {self.kernel_truncate_sigma}")


#: :class:`OsemSettings` with every default.
DEFAULT_OSEM = OsemSettings()


def _prepare(
    data: ProjectionData, *, mu_map_cm: ArrayLike | None, settings: OsemSettings, threads: int | None
) -> tuple[SpectProjector, NDArray[np.float32] | None]:
    s = settings
    y = data.photopeak
    _check_counts(np.asarray(y), "projections")
    for name, arr in data.windows.items():
        if name != "photopeak":
            _check_counts(np.asarray(arr), f"{name} projections")
    r = scatter_estimate(data, method=s.scatter, dew_k=s.dew_k)
    if r is not None and float(r.sum()) > float(np.asarray(y).sum()):
        warnings.warn(
            f"the {s.scatter.upper()} scatter estimate holds more counts than the photopeak window "
            "itself; check the energy windows",
            MethodWarning,
            stacklevel=3,
        )
    proj = SpectProjector(
        data.geometry,
        mu_map_cm=mu_map_cm,
        resolution_model=s.resolution_model,
        kernel_truncate_sigma=s.kernel_truncate_sigma,
        threads=threads,
    )
    return proj, r


def _filtered_callback(
    callback: IterationCallback | None, *, fwhm_mm: float, voxel_mm: float
) -> IterationCallback | None:
    if callback is None:
        return None

    def cb(iteration: int, image: NDArray[np.float32]) -> None:
        callback(iteration, postfilter(image, fwhm_mm=fwhm_mm, voxel_mm=voxel_mm))

    return cb


def mu_map_in_pose(
    mu_map_cm: ArrayLike, *, affine: ArrayLike, motion: RigidMotion | None, threads: int | None = None
) -> NDArray[np.float32]:
    """The μ-map (cm⁻¹, given in the reference pose) moved into the pose ``motion`` leads to.

    ``motion`` maps reference points to moving points (world mm, RAS+; ``affine``: voxel →
    world mm of the μ-map's grid), so the moved μ-map at ``y`` is ``μ(M⁻¹·y)``, resampled
    trilinearly (:func:`gcomreg.resample.move_image`: uniform regions keep their value, only
    edge voxels mix; no negative values). ``None`` or the identity returns the μ-map unchanged.
    """
    mu = np.asarray(mu_map_cm, dtype=np.float32)
    if motion is None or np.allclose(motion.matrix, np.eye(4), rtol=0.0, atol=_IDENTITY_ATOL):
        return mu
    return move_image(mu, affine=affine, motion=motion, interp="linear", threads=threads)


def reconstruct(
    data: ProjectionData,
    *,
    mu_map_cm: ArrayLike | None = None,
    mu_motion: RigidMotion | None = None,
    osem: OsemSettings = DEFAULT_OSEM,
    threads: int | None = None,
    progress: Progress | None = None,
    callback: IterationCallback | None = None,
) -> Reconstruction:
    """OSEM of the photopeak window of ``data``.

    Parameters
    ----------
    data : ProjectionData
        The projections (counts, ``(n_views, n_u, n_v)`` per energy window) and their
        acquisition geometry; the image grid is ``data.geometry.image_affine()`` (voxel → world
        mm, RAS+), cubic voxels of the bin size (mm).
    mu_map_cm : array_like or None
        μ-map (cm⁻¹ at the photopeak energy) on the image grid, for attenuation correction;
        ``None``: no attenuation correction.
    mu_motion : RigidMotion or None
        The μ-map is in a reference pose and this motion (reference point → this
        acquisition's point, world mm) moves it into the acquisition's pose first
        (:func:`mu_map_in_pose`, trilinear); ``None``: the μ-map is in the acquisition's pose.
    osem : OsemSettings
        Iterations, subsets, resolution model, scatter correction, post-filter (FWHM, mm) and
        kernel extent (:class:`OsemSettings`; its defaults: 6 iterations x 10 subsets,
        resolution model on, no scatter correction, no post-filter).
    threads : int or None
        Projector threads (``None``: every CPU). The result does not depend on it.
    progress : callable or None
        ``progress(stage, fraction)`` with ``stage`` ``"setup"``, ``"sensitivity"`` or
        ``"osem"`` and ``fraction`` in [0, 1].
    callback : callable or None
        ``callback(iteration, image)`` after each iteration (1-based), with a post-filtered copy
        of the image.

    Returns
    -------
    Reconstruction
        The image (float32, counts per voxel on the image grid, post-filtered), its affine
        (voxel → world mm), field of view, the settings used and the timings (s).
    """
    report = progress_or_noop(progress)
    t0 = time.perf_counter()
    report("setup", 0.0)
    if mu_map_cm is not None and mu_motion is not None:
        affine = data.geometry.image_affine()
        mu_map_cm = mu_map_in_pose(mu_map_cm, affine=affine, motion=mu_motion, threads=threads)
    proj, r = _prepare(data, mu_map_cm=mu_map_cm, settings=osem, threads=threads)
    proj.precompute()
    report("setup", 1.0)
    setup_s = time.perf_counter() - t0
    return _run(data, proj, proj, r, osem, setup_s=setup_s, interp=None, progress=progress, callback=callback)


def _run(
    data: ProjectionData,
    system: SpectProjector | MotionModelledSystem,
    proj: SpectProjector,
    additive: NDArray[np.float32] | None,
    settings: OsemSettings,
    *,
    setup_s: float,
    interp: str | None,
    progress: Progress | None,
    callback: IterationCallback | None,
) -> Reconstruction:
    """OSEM on ``system`` and the :class:`Reconstruction` record (shared by both front doors);
    ``interp`` is the motion interpolation (``None``: plain OSEM, no motion states)."""
    g = data.geometry
    fwhm = settings.postfilter_fwhm_mm
    res = osem(
        data.photopeak,
        system,
        iterations=settings.iterations,
        subsets=settings.subsets,
        additive=additive,
        progress=progress,
        callback=_filtered_callback(callback, fwhm_mm=fwhm, voxel_mm=g.bin_mm),
    )
    return Reconstruction(
        image=postfilter(res.image, fwhm_mm=fwhm, voxel_mm=g.bin_mm),
        affine=g.image_affine(),
        iterations=res.iterations,
        subsets=res.subsets,
        attenuation_correction=proj.attenuation,
        resolution_model=settings.resolution_model,
        scatter=settings.scatter,
        postfilter_fwhm_mm=float(fwhm),
        motion_states=system.schedule.n_states if isinstance(system, MotionModelledSystem) else 0,
        interp=interp,
        seconds_setup=setup_s + res.seconds_setup,
        seconds_per_iteration=res.seconds_per_iteration,
        fov=acquisition_fov(g),
    )


def reconstruct_motion(
    data: ProjectionData,
    schedule: MotionSchedule,
    *,
    mu_map_cm: ArrayLike | None = None,
    interp: str = "gaussian",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    osem: OsemSettings = DEFAULT_OSEM,
    threads: int | None = None,
    progress: Progress | None = None,
    callback: IterationCallback | None = None,
) -> Reconstruction:
    """Motion-modelled OSEM: the image in the reference pose from data acquired in motion.

    Parameters
    ----------
    data : ProjectionData
        The projections (counts) and their acquisition geometry, as in :func:`reconstruct`.
    schedule : MotionSchedule
        The motion states (reference point → state point, world mm, RAS+) and the per-view
        time fractions (dimensionless, each view's summing to at most 1).
    mu_map_cm : array_like or None
        μ-map (cm⁻¹) in the reference pose on the image grid; ``None``: no attenuation correction.
    interp : str
        How the states move the image: ``"gaussian"`` (3-D Gaussian kernel, the paper's ref.
        [20]) or ``"linear"`` (trilinear).
    gaussian_sigma_vox : float
        σ of the Gaussian kernel, voxels (default: FWHM = 1 voxel).
    osem : OsemSettings
        The OSEM settings, as in :func:`reconstruct`.
    threads : int or None
        Projector threads (``None``: every CPU).
    progress, callback : callable or None
        As in :func:`reconstruct`.

    Returns
    -------
    Reconstruction
        The image in the reference pose (counts per voxel), with ``motion_states`` and
        ``interp`` recorded.
    """
    report = progress_or_noop(progress)
    t0 = time.perf_counter()
    if schedule.n_views != data.geometry.n_views:
        raise InputError(
            f"the motion schedule has {schedule.n_views} views but the projections have {data.geometry.n_views}"
        )
    report("setup", 0.0)
    proj, r = _prepare(data, mu_map_cm=mu_map_cm, settings=osem, threads=threads)
    system = MotionModelledSystem(proj, schedule, interp=interp, gaussian_sigma_vox=gaussian_sigma_vox)
    report("setup", 1.0)
    setup_s = time.perf_counter() - t0
    rec = _run(data, system, proj, r, osem, setup_s=setup_s, interp=interp, progress=progress, callback=callback)
    _warn_states_outside(system, rec.image)
    return rec


def _warn_states_outside(system: MotionModelledSystem, image: NDArray[np.float32]) -> None:
    """Warn for every used motion state that moves most of the reconstructed image's counts
    off the grid (those views then cannot be modelled: a wrong motion, most likely)."""
    total = float(np.sum(image, dtype=np.float64))
    used = np.flatnonzero(np.any(np.asarray(system.schedule.weights) > 0, axis=0))
    for s in used:
        kept = float(np.sum(system.move(image, state=int(s)), dtype=np.float64))
        name = system.schedule.names[s] if s < len(system.schedule.names) else f"{s}"
        warn_counts_outside(f"motion state {int(s) + 1} ({name})", total, kept, system.schedule.states[s])
