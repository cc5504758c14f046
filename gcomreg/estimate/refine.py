"""Intensity-based refinement of a rigid motion (beyond the paper).

Minimises the RMSD of eq. (3) over the six rigid parameters with Levenberg–Marquardt
and analytic Jacobians, coarse to fine, starting from a GCOM or principal-axes
estimate. The objective is computed between the two images after a fixed Gaussian
presmoothing of ``sigma_vox`` voxels (default 1): with noisy images the RMSD of the
*unsmoothed* pair is biased, because interpolating the moving image smooths its noise
by an amount that depends on the sub-voxel shift, which pulls the minimum towards
shifts that smooth most (measured on a noisy 128³ torso pair: 0.25° / 0.20 mm from
the truth with trilinear interpolation, 0.02° / 0.04 mm after σ = 1 voxel
presmoothing). ``sigma_vox=0`` minimises eq. (3) itself.

Parameterisation: the update ``M ← M ∘ Δ(ω, v)``, with ``Δ(ω, v)·x = R(ω)(x − c) + c + v``
(``ω`` a rotation vector in radians, ``v`` mm, ``c`` the reference centre of mass).
For the warped image ``W(x) = moving(M·x)`` and its gradient ``h(x) = ∇W(x)`` on the
reference grid, the Jacobian of ``W`` in ``(ω, v)`` at zero is ``[(x − c) × h, h]``.

Guarantee: the returned motion never has a higher RMSD (eq. 3, the unsmoothed images, full
grid) than the start. Because the presmoothed objective's minimum and eq. (3)'s minimum
differ slightly (the interpolation bias above), a result whose eq. (3) RMSD came out higher
than the start's is polished by minimising eq. (3) itself from there (``polished``); if even
that does not beat the start, the start is returned (``improved`` false).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcomreg.estimate.common import (
    Progress,
    SmoothingBank,
    nonnegative_weights,
    progress_or_noop,
    weighted_moments,
)
from gcomreg.motion import RigidMotion
from gcomreg.parallel import default_threads, slabs, thread_map
from gcomreg.resample import resample, voxel_map
from gcomreg.volume import Volume, voxel_to_world

__all__ = ["DEFAULT_LEVELS", "RefineResult", "refine_motion"]

#: Downsampling factors of the coarse-to-fine pyramid.
DEFAULT_LEVELS: tuple[int, ...] = (4, 2, 1)

_MAX_ITER = {4: 25, 2: 15, 1: 10}
_ROT_TOL_RAD = 2e-5  # stop when a step rotates by less than this ...
_TRANS_TOL_MM = 2e-3  # ... and translates by less than this


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine_motion`; objectives are RMSDs of the presmoothed pair (image units)."""

    motion: RigidMotion
    start: RigidMotion
    sigma_vox: float
    rmsd_start: float  # eq. (3), unsmoothed images, full grid
    rmsd_end: float  # eq. (3) at ``motion``; never above rmsd_start
    objective_start: float  # RMSD of the sigma_vox-presmoothed pair
    objective_end: float
    improved: bool  # rmsd_end < rmsd_start
    polished: bool  # a final eq. (3) minimisation was needed (see the module docstring)
    iterations: tuple[int, ...]  # per level (and the polish, if any)
    levels: tuple[int, ...]


@dataclass
class _Level:
    factor: int
    ref: NDArray[np.float32]
    ref_affine: NDArray[np.float64]
    mov: NDArray[np.float32]
    mov_affine: NDArray[np.float64]
    arm: NDArray[np.float32]  # (n, 3) world mm of reference voxels minus the centre


def _pyramid_image(
    bank: SmoothingBank | None, raw: NDArray[np.float32], sigma: float, factor: int
) -> NDArray[np.float32]:
    s = max(sigma, 0.5 * factor) if factor > 1 else sigma
    img = raw if s <= 0 or bank is None else bank.smooth(s)
    if factor > 1:
        img = np.ascontiguousarray(img[::factor, ::factor, ::factor])
    return img


def _scale_affine(affine: NDArray[np.float64], factor: int) -> NDArray[np.float64]:
    a = affine.copy()
    a[:3, :3] = a[:3, :3] * factor
    return a


def _objective(level: _Level, motion: RigidMotion, interp: str, threads: int) -> tuple[float, NDArray[np.float32]]:
    vm = voxel_map(reference_affine=level.ref_affine, moving_affine=level.mov_affine, motion=motion)
    w = resample(level.mov, vm, output_shape=level.ref.shape, interp=interp, threads=threads)
    d = w - level.ref
    return float(np.sqrt(np.mean(np.square(d, dtype=np.float32), dtype=np.float64))), w


def _normal_equations(
    level: _Level, warped: NDArray[np.float32], threads: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``H = JᵀJ`` and ``b = Jᵀr`` for the residual ``r = W − ref`` (6 parameters)."""
    grad_to_world = np.linalg.inv(level.ref_affine[:3, :3]).T.astype(np.float32)
    nx = warped.shape[0]
    n_threads = threads

    def part(s: slice) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        lo, hi = max(s.start - 1, 0), min(s.stop + 1, nx)
        block = warped[lo:hi]
        grads: list[NDArray[np.float32]] = list(np.gradient(block))
        g = np.stack(grads, axis=-1)[s.start - lo : s.start - lo + (s.stop - s.start)]
        g = g.reshape(-1, 3)
        # np.gradient on a slab: edges of the slab that are interior to the volume need
        # central differences, which we get by including one neighbour plane on each side.
        h = g @ grad_to_world.T  # world-mm gradient of W
        ny, nz = warped.shape[1:]
        arm = level.arm[s.start * ny * nz : s.stop * ny * nz]
        jac = np.empty((h.shape[0], 6), dtype=np.float32)
        jac[:, :3] = np.cross(arm, h)
        jac[:, 3:] = h
        r = (warped[s] - level.ref[s]).reshape(-1)
        return (jac.T @ jac).astype(np.float64), (jac.T @ r).astype(np.float64)

    parts = thread_map(part, list(slabs(nx, n_threads)), threads=n_threads)
    hess = sum(p[0] for p in parts)
    grad = sum(p[1] for p in parts)
    return hess, grad  # type: ignore[return-value]


def _step(motion: RigidMotion, delta: NDArray[np.float64], center: NDArray[np.float64]) -> RigidMotion:
    return motion @ RigidMotion.from_rotation_vector(delta[:3], translation_mm=delta[3:], center_mm=center)


def _optimise_level(
    level: _Level, start: RigidMotion, center: NDArray[np.float64], *, interp: str, threads: int, max_iter: int
) -> tuple[RigidMotion, float, int]:
    motion = start
    cost, warped = _objective(level, motion, interp, threads)
    lam = 1e-3
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        hess, grad = _normal_equations(level, warped, threads)
        accepted = False
        for _ in range(8):
            a = hess + lam * np.diag(np.diag(hess) + 1e-12 * np.trace(hess))
            try:
                delta = np.asarray(-np.linalg.solve(a, grad), dtype=np.float64)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            trial = _step(motion, delta, center)
            tcost, twarped = _objective(level, trial, interp, threads)
            if tcost < cost:
                accepted = True
                lam = max(lam / 3, 1e-7)
                motion, cost, warped = trial, tcost, twarped
                break
            lam *= 4
        if not accepted:
            break
        if np.linalg.norm(delta[:3]) < _ROT_TOL_RAD and np.linalg.norm(delta[3:]) < _TRANS_TOL_MM:
            break
    return motion, cost, it


def refine_motion(
    reference: Volume,
    moving: Volume,
    start: RigidMotion,
    *,
    sigma_vox: float = 1.0,
    levels: tuple[int, ...] = DEFAULT_LEVELS,
    interp: str = "linear",
    center_mm: NDArray[np.float64] | None = None,
    threads: int | None = None,
    progress: Progress | None = None,
) -> RefineResult:
    """Refine ``start`` (reference point → moving point, world mm) by minimising the RMSD.

    ``levels`` are downsampling factors, coarse to fine (each level smooths with at least
    ``factor/2`` voxels before taking every ``factor``-th voxel). ``center_mm`` is the centre
    of the rotation parameters (default: the reference centre of mass); it changes the path
    of the optimiser, not the objective.
    """
    n_threads = default_threads() if threads is None else threads
    prog = progress_or_noop(progress)
    ref_raw = nonnegative_weights(reference.data, name="reference")
    mov_raw = nonnegative_weights(moving.data, name="moving")
    levels = tuple(sorted({int(f) for f in levels}, reverse=True)) or (1,)
    max_sigma = max([sigma_vox, *[0.5 * f for f in levels if f > 1]])
    bank_r = SmoothingBank(ref_raw, max_sigma_vox=max_sigma, workers=n_threads) if max_sigma > 0 else None
    bank_m = SmoothingBank(mov_raw, max_sigma_vox=max_sigma, workers=n_threads) if max_sigma > 0 else None
    if center_mm is None:
        center_mm = voxel_to_world(reference.affine, weighted_moments(ref_raw, threads=n_threads).mean_ijk)
    center = np.asarray(center_mm, dtype=float)

    def build(factor: int) -> _Level:
        ref = _pyramid_image(bank_r, ref_raw, sigma_vox, factor)
        mov = _pyramid_image(bank_m, mov_raw, sigma_vox, factor)
        ra = _scale_affine(reference.affine, factor)
        ijk = np.indices(ref.shape, dtype=np.float32).reshape(3, -1).T
        arm = (voxel_to_world(ra, ijk) - center).astype(np.float32)
        return _Level(factor, ref, ra, mov, _scale_affine(moving.affine, factor), arm)

    full = build(1)
    ra, ma = reference.affine, moving.affine
    plain = _Level(1, np.asarray(reference.data, np.float32), ra, np.asarray(moving.data, np.float32), ma,
                   full.arm)
    rmsd_start, _ = _objective(plain, start, interp, n_threads)
    obj_start, _ = _objective(full, start, interp, n_threads)
    motion = start
    iters = []
    for li, f in enumerate(levels):
        level = full if f == 1 else build(f)
        motion, _, it = _optimise_level(level, motion, center, interp=interp, threads=n_threads,
                                        max_iter=_MAX_ITER.get(f, 15))
        iters.append(it)
        prog("refine", (li + 1) / len(levels))
    rmsd_end, _ = _objective(plain, motion, interp, n_threads)
    polished = False
    if rmsd_end > rmsd_start and sigma_vox > 0:
        motion, rmsd_end, it = _optimise_level(plain, motion, center, interp=interp, threads=n_threads,
                                               max_iter=_MAX_ITER[1])
        iters.append(it)
        polished = True
    improved = rmsd_end < rmsd_start
    if not improved:
        motion, rmsd_end = start, rmsd_start
    obj_end, _ = _objective(full, motion, interp, n_threads)
    return RefineResult(
        motion=motion,
        start=start,
        sigma_vox=sigma_vox,
        rmsd_start=rmsd_start,
        rmsd_end=rmsd_end,
        objective_start=obj_start,
        objective_end=obj_end,
        improved=improved,
        polished=polished,
        iterations=tuple(iters),
        levels=levels,
    )
