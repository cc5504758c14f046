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

Field of view (docs/methods.md, "Truncation and the field of view"): only samples that both
fields of view see enter the objective — a reference voxel ``x`` inside the reference's field
of view whose moved position ``M·x`` lies inside the moving image's field of view and grid box,
at least ``σ`` (the presmoothing) from either edge, where the edge has changed the smoothed
values differently in the two images — and the sum of squares is divided by the sum of the
samples' weights, as ITK's and elastix's mean-squares metrics divide by the number of valid
samples. The samples are fixed for a round of iterations (taken with one voxel to spare, and
taken again when the motion has moved them by more than half a voxel): a sample set that followed every
trial motion would make the objective prefer motions that drop the samples whose residuals are
large at the edge. Presmoothing is normalised inside each image's field of view
(:func:`gcomreg.estimate.overlap.smooth_in_fov`): content cut off by the edge of a field of view
is missing, not zero.

Guarantee: the returned motion never has a higher objective than the start — the finest level's
RMSD of the presmoothed pair, over the samples both fields of view see at both motions
(``objective_start``/``objective_end``); if the refinement does not lower it, the start is
returned (``improved`` false). Eq. (3) itself, the RMSD of the *unsmoothed* pair, is reported
(``rmsd_start``/``rmsd_end``, over the overlap) but not used as the criterion: interpolating a
sharper image smooths it by an amount that depends on the sub-voxel shift, so between two
reconstructions that differ in smoothing (one scan, truth the identity) eq. (3) prefers the
shifts that smooth most, and a start chosen by it can be degrees off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcomreg._helpers import Progress, default_threads, progress_or_noop, slabs, thread_map
from gcomreg.estimate.common import nonnegative_weights
from gcomreg.estimate.gcom import RmsdScorer
from gcomreg.estimate.overlap import FovSmoother, overlap_mask, overlap_weights, relative_blur_vox
from gcomreg.estimate.prepared import PreparedReference
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample, voxel_map
from gcomreg.volume import Volume, center_of_mass_mm, voxel_to_world

__all__ = ["DEFAULT_LEVELS", "RefineResult", "default_levels", "refine_motion"]

#: Sub-lattice factors of the coarse-to-fine pyramid, before :func:`default_levels` trims them.
DEFAULT_LEVELS: tuple[int, ...] = (4, 2, 1)
#: A level is used only if its sub-lattice has at least this many voxels ...
MIN_LEVEL_VOXELS = 4096
#: ... and the full grid is skipped when the 2x sub-lattice already has this many: the
#: presmoothed objective is then sampled finely enough (on a noisy 128³ torso pair the full
#: level changed the result by under 0.001 degree and 0.001 mm, for twice the time).
FULL_GRID_SKIP_VOXELS = 262144


def refine_presmoothing(shape: tuple[int, ...], sigma_vox: float) -> set[float]:
    """The presmoothing sigmas (voxels) the default levels of :func:`refine_motion` use."""
    return {max(sigma_vox, 0.5 * f) if f > 1 else sigma_vox for f in default_levels(shape)} - {0.0}


def default_levels(shape: tuple[int, ...]) -> tuple[int, ...]:
    """Pyramid factors for an image of ``shape``: 128³ → (4, 2); 64³ → (4, 2, 1); 40³ → (2, 1)."""
    n = float(np.prod(shape))
    levels = [f for f in DEFAULT_LEVELS if n / f**3 >= MIN_LEVEL_VOXELS or f == 1]
    if 2 in levels and n / 8 >= FULL_GRID_SKIP_VOXELS:
        levels.remove(1)
    return tuple(levels)


#: Samples nearer the edge of a field of view than this many presmoothing sigmas are left out of
#: a level's objective: the edge changes their smoothed values, differently in the two images.
EDGE_MARGIN_SIGMAS = 1.0
#: A level's samples are fixed for a round of iterations, taken this many voxels inside the
#: overlap so that they stay in it while the motion moves them by less; a sample set that moved
#: with every trial motion would make the objective prefer motions that drop samples with large
#: residuals at the edge (a bias of 0.1° / 0.15 mm on a pair cut axially, truth the identity) ...
SAMPLE_SAFETY_VOX = 1.0
#: (Wider margins leave fewer samples, whose trilinear kinks stop the iterations short: on a slab
#: of 14 slices a margin of 2σ + 2 voxels ended 0.35 mm from the minimum, σ + 1 within 0.05 mm.)
#: ... and rounds go on (at most this many) while a round moves the samples by more than half that.
SAMPLE_ROUNDS = 4
#: Smoothness matching at the finest level: a difference below this (σ, voxels) is left alone, one
#: above BLUR_MAX_VOX is matched up to it.
BLUR_MIN_VOX = 0.2
BLUR_MAX_VOX = 3.0
#: Multiples of the spectral estimate whose objective is compared (the best is kept).
BLUR_TUNE = (0.85, 1.0, 1.15)

_MAX_ITER = {4: 25, 2: 15, 1: 10}
_ROT_TOL_RAD = 2e-5  # stop when a step rotates by less than this ...
_TRANS_TOL_MM = 2e-3  # ... and translates by less than this


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine_motion`.

    ``objective_start``/``objective_end``: the finest level's objective (the RMSD of the pair
    presmoothed with ``sigma_vox``, over the samples both fields of view see at both motions,
    image units) at ``start`` and at ``motion`` — the guarantee: never ``end > start``.
    ``rmsd_start``/``rmsd_end``: eq. (3) on the unsmoothed images over the overlap at each motion,
    for the paper's tables. ``level_objectives``: per level, its objective on entry and on exit.
    """

    motion: RigidMotion
    start: RigidMotion
    sigma_vox: float
    rmsd_start: float  # eq. (3), unsmoothed images, over the overlap at ``start``
    rmsd_end: float  # eq. (3), unsmoothed images, over the overlap at ``motion``
    objective_start: float
    objective_end: float  # never above objective_start
    level_objectives: tuple[tuple[float, float], ...]
    improved: bool  # objective_end < objective_start (else ``motion`` is ``start``)
    iterations: tuple[int, ...]  # LM iterations per level
    levels: tuple[int, ...]  # sub-lattice factors, coarse to fine
    overlap_fraction: float = 1.0  # share of the reference grid both fields of view see at ``motion``
    #: extra presmoothing (voxels) of the sharper image at the finest level: > 0 the moving image,
    #: < 0 the reference (0: none; module docstring, "Two reconstructions of different smoothness")
    blur_match_vox: float = 0.0


@dataclass
class _Level:
    """One pyramid level: the reference on a sub-lattice, the moving image at full resolution.

    ``reference``/``moving`` are the input volumes: their grids and fields of view decide which
    samples count and how much (:func:`gcomreg.estimate.overlap.overlap_weights`)."""

    factor: int
    ref: NDArray[np.float32]  # presmoothed reference, every ``factor``-th voxel
    ref_affine: NDArray[np.float64]  # affine of that sub-lattice
    mov: NDArray[np.float32]  # presmoothed moving image, full grid
    mov_affine: NDArray[np.float64]
    arm: tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]  # world x, y, z − centre (mm)
    reference: Volume
    moving: Volume
    margin_vox: float = 1.0  # samples nearer an edge than this (full-grid voxels) weigh 0


def _scale_affine(affine: NDArray[np.float64], factor: int) -> NDArray[np.float64]:
    """Affine of the sub-lattice that keeps every ``factor``-th voxel (same origin)."""
    a = affine.copy()
    a[:3, :3] = a[:3, :3] * factor
    return a


@dataclass(frozen=True)
class _Eval:
    """The objective at one motion for a fixed set of sample weights, and the warped image."""

    cost: float
    warped: NDArray[np.float32]
    weights: NDArray[np.float32]


def _objective(level: _Level, motion: RigidMotion, weights: NDArray[np.float32], interp: str, threads: int) -> _Eval:
    """``sqrt(Σ w (W − ref)² / Σ w)`` for the warped moving image ``W`` at ``motion``."""
    vm = voxel_map(reference_affine=level.ref_affine, moving_affine=level.mov_affine, motion=motion)
    w = resample(level.mov, vm, output_shape=level.ref.shape, interp=interp, threads=threads)
    total = float(weights.sum(dtype=np.float64))
    if not total > 0:
        return _Eval(float("inf"), w, weights)
    d = w - level.ref
    d *= d
    return _Eval(float(np.sqrt(float(np.vdot(weights.ravel(), d.ravel())) / total)), w, weights)


def _sample_weights(level: _Level, motion: RigidMotion, *, extra_vox: float) -> NDArray[np.float32]:
    """The level's sample weights at ``motion``: :func:`overlap_weights` with the level's margin
    plus ``extra_vox`` (full-grid voxels), so that they stay valid while the motion moves the
    samples by less than that."""
    return overlap_weights(
        level.reference,
        level.moving,
        motion,
        shape=level.ref.shape,
        affine=level.ref_affine,
        margin_vox=level.margin_vox + extra_vox,
    )


def _largest_shift_vox(a: RigidMotion, b: RigidMotion, reference: Volume) -> float:
    """How far (in voxels of ``reference``) two motions place the reference grid's corners apart."""
    n = np.array(reference.shape) - 1.0
    corners = np.array([[i, j, k] for i in (0, n[0]) for j in (0, n[1]) for k in (0, n[2])], dtype=float)
    pts = voxel_to_world(reference.affine, corners)
    return float(np.linalg.norm(a.apply(pts) - b.apply(pts), axis=1).max() / float(np.min(reference.spacing_mm)))


def _arm(
    shape: tuple[int, ...], affine: NDArray[np.float64], center: NDArray[np.float64]
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """World coordinates (mm) of every voxel minus ``center``, one ``shape`` array per axis."""
    ii, jj, kk = (np.arange(n, dtype=np.float32) for n in shape)
    out = []
    for row in range(3):
        a = affine[row].astype(np.float32)
        v = (a[0] * ii)[:, None, None] + (a[1] * jj)[None, :, None] + (a[2] * kk)[None, None, :]
        out.append((v + np.float32(a[3] - center[row])).astype(np.float32))
    return out[0], out[1], out[2]


def _normal_equations(level: _Level, ev: _Eval, threads: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``H = JᵀJ`` and ``b = Jᵀr`` over the valid samples, for the residual ``r = W − ref`` (6
    parameters), both divided by the number of valid samples.

    The Jacobian rows are ``[(x − c) × h, h]`` with ``h`` the world-mm gradient of the warped
    image (central differences; one-sided at the grid's faces, as ``np.gradient``).
    """
    warped = ev.warped
    weights = ev.weights
    g = np.linalg.inv(level.ref_affine[:3, :3]).T.astype(np.float32)  # index gradient -> world gradient
    nx = warped.shape[0]
    ax, ay, az = level.arm

    def part(s: slice) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        lo, hi = max(s.start - 1, 0), min(s.stop + 1, nx)
        # The neighbour planes make the slab's edges central differences, as in the whole volume.
        grads: list[NDArray[np.float32]] = list(np.gradient(warped[lo:hi]))
        off = s.start - lo
        gi, gj, gk = (d[off : off + (s.stop - s.start)] for d in grads)
        hx = g[0, 0] * gi + g[0, 1] * gj + g[0, 2] * gk
        hy = g[1, 0] * gi + g[1, 1] * gj + g[1, 2] * gk
        hz = g[2, 0] * gi + g[2, 1] * gj + g[2, 2] * gk
        x, y, z = ax[s], ay[s], az[s]
        jac = np.stack([y * hz - z * hy, z * hx - x * hz, x * hy - y * hx, hx, hy, hz]).reshape(6, -1)
        r = (warped[s] - level.ref[s]).reshape(-1)
        v = weights[s].reshape(-1)
        keep = v > 0
        if not keep.all():
            jac, r, v = jac[:, keep], r[keep], v[keep]
        jw = jac * v
        return (jw @ jac.T).astype(np.float64), (jw @ r).astype(np.float64)

    parts = thread_map(part, list(slabs(nx, threads)), threads=threads)
    n = max(float(weights.sum(dtype=np.float64)), 1e-12)
    hess = np.sum([p[0] for p in parts], axis=0) / n
    grad = np.sum([p[1] for p in parts], axis=0) / n
    return hess, grad


def _step(motion: RigidMotion, delta: NDArray[np.float64], center: NDArray[np.float64]) -> RigidMotion:
    return motion @ RigidMotion.from_rotation_vector(delta[:3], translation_mm=delta[3:], center_mm=center)


def _lm(
    level: _Level,
    start: RigidMotion,
    weights: NDArray[np.float32],
    center: NDArray[np.float64],
    *,
    interp: str,
    threads: int,
    max_iter: int,
) -> tuple[RigidMotion, float, float, int]:
    """Levenberg–Marquardt on the level's objective with fixed sample weights."""
    motion = start
    ev = _objective(level, motion, weights, interp, threads)
    cost = ev.cost
    cost_start = cost
    if not np.isfinite(cost):
        return motion, cost_start, cost, 0
    lam = 1e-3
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        hess, grad = _normal_equations(level, ev, threads)
        accepted = False
        for _ in range(8):
            a = hess + lam * np.diag(np.diag(hess) + 1e-12 * np.trace(hess))
            try:
                delta = np.asarray(-np.linalg.solve(a, grad), dtype=np.float64)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            trial = _step(motion, delta, center)
            tev = _objective(level, trial, weights, interp, threads)
            if tev.cost < cost:
                accepted = True
                lam = max(lam / 3, 1e-7)
                motion, cost, ev = trial, tev.cost, tev
                break
            lam *= 4
        if not accepted:
            break
        if np.linalg.norm(delta[:3]) < _ROT_TOL_RAD and np.linalg.norm(delta[3:]) < _TRANS_TOL_MM:
            break
    return motion, cost_start, cost, it


def _optimise_level(
    level: _Level, start: RigidMotion, center: NDArray[np.float64], *, interp: str, threads: int, max_iter: int
) -> tuple[RigidMotion, float, float, int]:
    """The level's minimum, in rounds of fixed samples: each round takes the samples valid at its
    start motion with :data:`SAMPLE_SAFETY_VOX` to spare and keeps them; a new round starts when
    the motion has moved the samples by more than half that (at most :data:`SAMPLE_ROUNDS`)."""
    motion = start
    first = float("nan")
    cost = float("nan")
    total = 0
    for rnd in range(SAMPLE_ROUNDS):
        weights = _sample_weights(level, motion, extra_vox=SAMPLE_SAFETY_VOX)
        new, c0, cost, it = _lm(level, motion, weights, center, interp=interp, threads=threads, max_iter=max_iter)
        if rnd == 0:
            first = c0
        total += it
        shift = _largest_shift_vox(new, motion, level.reference)
        motion = new
        if shift < 0.5 * SAMPLE_SAFETY_VOX:
            break
    return motion, first, cost, total


def refine_motion(
    reference: Volume,
    moving: Volume,
    start: RigidMotion,
    *,
    sigma_vox: float = 1.0,
    levels: tuple[int, ...] | None = None,
    interp: str = "linear",
    center_mm: NDArray[np.float64] | None = None,
    rmsd_start: float | None = None,
    presmoothed: dict[tuple[str, float], NDArray[np.float32]] | None = None,
    match_blur: bool = True,
    threads: int | None = None,
    progress: Progress | None = None,
    cache: PreparedReference | None = None,
) -> RefineResult:
    """Refine ``start`` (reference point → moving point, world mm) by minimising the RMSD.

    ``levels`` are sub-lattice factors, coarse to fine (default: :func:`default_levels`): at
    factor ``f`` the objective is the RMSD over every ``f``-th reference voxel, both images
    presmoothed with ``max(sigma_vox, f/2)`` voxels, the moving image sampled at full
    resolution. Whatever the levels, the guarantee below is checked on the full grid.
    ``center_mm`` is the centre of the rotation parameters (default: the reference centre of
    mass); it changes the optimiser's path, not the objective. ``rmsd_start`` may pass the
    known eq. (3) RMSD of ``start`` (it is recomputed otherwise), and ``presmoothed`` images
    already smoothed (``{("ref" | "mov", sigma_vox): image}``, e.g. from the GCOM search).
    """
    n_threads = default_threads() if threads is None else threads
    prog = progress_or_noop(progress)
    ref_raw = nonnegative_weights(reference.data, name="reference")
    mov_raw = nonnegative_weights(moving.data, name="moving")
    levels = default_levels(reference.shape) if levels is None else levels
    levels = tuple(sorted({int(f) for f in levels}, reverse=True)) or (1,)
    level_sigma = {f: max(sigma_vox, 0.5 * f) if f > 1 else sigma_vox for f in levels}
    if center_mm is None:
        center_mm = center_of_mass_mm(reference.with_data(ref_raw), what="reference image")
    center = np.asarray(center_mm, dtype=float)
    smoothed: dict[tuple[str, float], NDArray[np.float32]] = dict(presmoothed or {})
    sources = {"ref": (ref_raw, reference), "mov": (mov_raw, moving)}
    top = float(np.hypot(max(level_sigma.values()), BLUR_MAX_VOX if match_blur else 0.0))
    smoothers: dict[str, FovSmoother] = {}

    shared = cache if cache is not None and cache.volume is reference else None

    def smoother(which: str) -> FovSmoother:
        if which not in smoothers:
            raw, vol = sources[which]

            def make() -> FovSmoother:
                return FovSmoother(raw, vol, max_sigma_vox=top, threads=n_threads)

            smoothers[which] = shared.get(("refine smoother", top), make) if which == "ref" and shared else make()
        return smoothers[which]

    def smoothed_at(which: str, sigma: float) -> NDArray[np.float32]:
        key = (which, round(float(sigma), 6))
        if key not in smoothed:
            if which == "ref" and shared is not None:
                smoothed[key] = shared.get(("refine smoothed", key[1]), lambda: smoother("ref").smooth(key[1]))
            else:
                smoothed[key] = smoother(which).smooth(key[1])
        return smoothed[key]

    def build(factor: int, sigma: float, *, extra_ref: float = 0.0, extra_mov: float = 0.0) -> _Level:
        ref = smoothed_at("ref", float(np.hypot(sigma, extra_ref)))
        if factor > 1:
            ref = np.ascontiguousarray(ref[::factor, ::factor, ::factor])
        ra = _scale_affine(reference.affine, factor)
        return _Level(
            factor,
            ref,
            ra,
            smoothed_at("mov", float(np.hypot(sigma, extra_mov))),
            moving.affine,
            _arm(ref.shape, ra, center),
            reference,
            moving,
            margin_vox=max(1.0, EDGE_MARGIN_SIGMAS * float(np.hypot(sigma, max(extra_ref, extra_mov)))),
        )

    def matched(factor: int, sigma: float, motion: RigidMotion) -> tuple[_Level, float]:
        """The level with the sharper image smoothed further to match the other (module docstring,
        "Two reconstructions of different smoothness"), if that lowers the objective."""
        plain = build(factor, sigma)
        blur = relative_blur_vox(smoother("ref"), smoother("mov"))
        if abs(blur) < BLUR_MIN_VOX:
            return plain, 0.0
        side = "ref" if blur > 0 else "mov"
        wts = _sample_weights(
            build(factor, sigma, **{f"extra_{side}": BLUR_MAX_VOX}), motion, extra_vox=SAMPLE_SAFETY_VOX
        )
        best = (_objective(plain, motion, wts, interp, n_threads).cost, 0.0, plain)
        # The spectra's estimate, and around it: a field of view's sharp edge, the same in both
        # images, pulls the spectral ratio towards 1.
        for k in BLUR_TUNE:
            x = min(k * abs(blur), BLUR_MAX_VOX)
            lv = build(factor, sigma, **{f"extra_{side}": x})
            c = _objective(lv, motion, wts, interp, n_threads).cost
            if c < best[0]:
                best = (c, -x if side == "ref" else x, lv)
        return best[2], best[1]

    scorer = RmsdScorer(reference, moving, interp=interp, threads=n_threads, cache=cache)
    if rmsd_start is None:
        rmsd_start = scorer.score(start)
    motion = start
    iters = []
    objectives = []
    finest = None
    blur = 0.0
    for li, f in enumerate(levels):
        if match_blur and li == len(levels) - 1:
            finest, blur = matched(f, level_sigma[f], motion)
        else:
            finest = build(f, level_sigma[f])
        motion, c0, c1, it = _optimise_level(
            finest, motion, center, interp=interp, threads=n_threads, max_iter=_MAX_ITER.get(f, 15)
        )
        iters.append(it)
        objectives.append((c0, c1))
        prog("refine", (li + 1) / len(levels))
    assert finest is not None
    # The guarantee, on one set of samples: those valid at both motions.
    both = _sample_weights(finest, start, extra_vox=0.0) * _sample_weights(finest, motion, extra_vox=0.0)
    obj_start = _objective(finest, start, both, interp, n_threads).cost
    obj_end = _objective(finest, motion, both, interp, n_threads).cost
    improved = obj_end < obj_start
    if not improved:
        motion, obj_end = start, obj_start
    rmsd_end = rmsd_start if not improved else scorer.score(motion)
    overlap = overlap_mask(reference, moving, motion)
    return RefineResult(
        motion=motion,
        start=start,
        sigma_vox=sigma_vox,
        rmsd_start=rmsd_start,
        rmsd_end=rmsd_end,
        objective_start=obj_start,
        objective_end=obj_end,
        level_objectives=tuple(objectives),
        improved=improved,
        iterations=tuple(iters),
        levels=levels,
        overlap_fraction=float(np.count_nonzero(overlap)) / float(overlap.size),
        blur_match_vox=blur,
    )
