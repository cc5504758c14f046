"""Generalized centre-of-mass (GCOM) points and the motion they imply (Feng et al. 2006, sec. II.A).

Eq. (1): for an image ``I`` and power ``n``, ``p_n = Σ_i x_i I_i^n / Σ_i I_i^n`` (world mm).
Eq. (2): under a rigid motion the points move with the object, so three (or more)
matched points fix the six degrees of freedom by SVD least squares (their ref. [28]).
Eq. (3): among the candidates — every presmoothing sigma (0 to 5.5 voxels, step 0.5) and
every triple of the powers ``1..N`` — the one with the lowest RMSD between the reference and
the moved, **unsmoothed** moving image wins.

The search here prunes, so it does far less work than scoring every candidate at full size:
presmoothing shares one FFT per image; the power sums reduce the volume with one BLAS product
per power; the RMSD of every candidate is first computed on a sub-lattice of the reference grid
(4x at 128³, 2x at 64³; exact RMSD of those voxels, full-resolution moving image), the best
survivors on the next finer one, and only the finalists on the full grid. Pruning can lose the
exhaustive winner: the tests require the choice's full-grid RMSD within 1 % of the best of all
candidates (against the plain search in ``tests/helpers/reference_gcom.py``); docs/benchmarks.md counts
how often the choice differs over many noisy pairs ("GCOM search: pruning against scoring every
candidate").

Field of view (docs/methods.md, "Truncation and the field of view"): where a field of view cuts
the object, the points of the two images are centroids of different parts of it and no longer
move with it; the RMSD likewise counts content that moved out of view as a difference. So the
RMSD is taken over the overlap (:class:`RmsdScorer`), presmoothing is normalised inside each
field of view, and when the common support of the two fields of view leaves out part of either
image's mass, the points are computed on that support (each image weighted by the part of its
field of view whose counterpart lies in the other's) of the current choice, and the search is
run again on that support for as long as the choice's RMSD over the overlap falls
(``GcomResult.support_rounds``). A fixed-point iteration of one triple's points is not used: the
points of a triple are often nearly collinear, so their rotation amplifies noise, and the RMSD
criterion of the search is what keeps the paper's method stable.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg._helpers import Progress, default_threads, progress_or_noop, thread_map
from gcomreg.errors import InputError
from gcomreg.estimate.common import (
    nonnegative_weights,
    power_centroids,
    warn,
)
from gcomreg.estimate.overlap import (
    EDGE_WARN_FRACTION,
    FovSmoother,
    edge_fraction,
    overlap_mask,
    support_weights,
    truncated_mass_fraction,
)
from gcomreg.estimate.prepared import PreparedReference
from gcomreg.motion import RigidMotion, fit_rigid
from gcomreg.resample import VoxelMap, resample, voxel_map
from gcomreg.volume import Volume, voxel_to_world

__all__ = [
    "DEFAULT_SIGMAS_VOX",
    "GcomCandidate",
    "GcomResult",
    "estimate_gcom",
    "gcom_points",
    "point_set_conditioning",
    "point_set_spread",
]

#: The paper's presmoothing grid: 0 to 5.5 voxels in steps of 0.5 (12 values).
DEFAULT_SIGMAS_VOX: tuple[float, ...] = tuple(0.5 * i for i in range(12))

#: Candidates kept after the first sub-lattice round, and after each later one.
KEEP_FIRST_ROUND = 20
KEEP_LATER_ROUNDS = 3
#: Warn of a near-symmetric object when no triple of points is this far (voxels) from a line.
NEAR_SYMMETRIC_VOX = 0.05
#: The first scoring round uses the coarsest sub-lattice with at least this many voxels.
MIN_COARSE_VOXELS = 32768
#: The common-support rounds run when the support leaves out more than this share of an image's
#: mass, go on while the choice's RMSD falls by more than SUPPORT_RMSD_RTOL (relative), and are
#: at most SUPPORT_ROUNDS searches.
SUPPORT_MASS_TOL = 1e-4
SUPPORT_RMSD_RTOL = 1e-3
SUPPORT_ROUNDS = 4
#: ... and only when the common support moves some GCOM point by at least this much (voxels);
#: below it the truncation does not bias the points, and the paper's search (eq. 3 over the whole
#: grid) stands.
SUPPORT_SHIFT_VOX = 0.1


def scoring_strides(shape: tuple[int, ...]) -> list[int]:
    """Sub-lattice strides of the scoring rounds, coarse to fine, ending with the full grid.

    128³ gives ``[4, 2, 1]`` (32³ voxels in the first round), 64³ gives ``[2, 1]``, and
    images under 64³ voxels (whose 2× sub-lattice would hold under 32³) are scored on the full
    grid only.
    """
    n = float(np.prod(shape))
    first = 1
    for s in (4, 2):
        if n / s**3 >= MIN_COARSE_VOXELS:
            first = s
            break
    return [s for s in (4, 2, 1) if s <= first]


def _powers_of(
    image: NDArray[np.float32], n_powers: int, threads: int, weights: NDArray[np.float32] | None = None
) -> list[NDArray[np.float64]]:
    """Index-space centroids of ``image**n`` (times ``weights``, a support) for ``n = 1..n_powers``
    (the image divided by its largest value on the support first)."""
    mx = float(image.max() if weights is None else (image * weights).max())
    if mx <= 0:
        raise InputError("an image has no positive voxel after presmoothing (on the common support)")
    base = image * np.float32(1.0 / mx)
    out = []
    for n, m in enumerate(power_centroids(base, n_powers, weights=weights, threads=threads), start=1):
        if m.mass <= 0:
            raise InputError(f"power {n} of an image underflows to zero; use fewer powers")
        out.append(m.mean_ijk)
    return out


def gcom_points(
    volume: Volume, *, n_powers: int = 5, sigma_vox: float = 0.0, threads: int | None = None
) -> NDArray[np.float64]:
    """GCOM points ``p_1..p_N`` (eq. 1) in world mm, shape ``(N, 3)``, after optional presmoothing.

    Negative voxels count as zero; intensities are divided by their maximum first
    (this does not change the points, and keeps ``I**5`` in floating-point range).
    """
    w = nonnegative_weights(volume.data, name="input")
    w = FovSmoother(w, volume, max_sigma_vox=sigma_vox, threads=threads).smooth(sigma_vox)
    n_threads = default_threads() if threads is None else threads
    return voxel_to_world(volume.affine, np.array(_powers_of(w, n_powers, n_threads)))


def point_set_conditioning(points_mm: ArrayLike) -> float:
    """How well a set of matched points pins down a rotation, in mm.

    The second singular value of the centred ``(n, 3)`` point matrix divided by
    ``sqrt(n)``: the RMS distance of the points from their best-fit line. Near zero,
    the points are (nearly) collinear and the rotation about that line is undetermined.
    """
    p = np.asarray(points_mm, dtype=float)
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(s[1] / np.sqrt(len(p))) if len(s) > 1 else 0.0


def point_set_spread(points_mm: ArrayLike) -> float:
    """The largest distance between two of a set of points (mm): how far apart the matched
    points lie. With :func:`point_set_conditioning` (their distance from a line) it says how
    well they fix a rotation: spread points far from a line fix it well."""
    p = np.asarray(points_mm, dtype=float)
    if len(p) < 2:
        return 0.0
    diff = p[:, None, :] - p[None, :, :]
    return float(np.sqrt((diff**2).sum(axis=-1)).max())


@dataclass(frozen=True)
class GcomCandidate:
    """One (sigma, powers) choice and the motion its points give."""

    sigma_vox: float
    powers: tuple[int, ...]
    motion: RigidMotion
    rmsd_coarse: float = float("nan")  # RMSD over the 4x sub-lattice of the reference grid
    rmsd_medium: float = float("nan")  # RMSD over the 2x sub-lattice
    rmsd: float = float("nan")  # RMSD over the whole grid (eq. 3); NaN if not scored there


@dataclass(frozen=True)
class GcomResult:
    """The chosen GCOM estimate and how it was found."""

    motion: RigidMotion
    sigma_vox: float
    powers: tuple[int, ...]
    rmsd: float  # eq. (3), unsmoothed images, full reference grid
    points_reference_mm: NDArray[np.float64]  # (N, 3): all N GCOM points at the chosen sigma
    points_moving_mm: NDArray[np.float64]
    conditioning_mm: float  # point_set_conditioning of the chosen reference points
    widest_conditioning_mm: float  # the largest over all sigmas and triples
    candidates: tuple[GcomCandidate, ...] = field(repr=False)  # distinct candidates, as scored
    n_scored_full: int = 0
    #: Presmoothed (non-negative) images kept on request: ``{("ref" | "mov", sigma_vox): image}``.
    smoothed: dict[tuple[str, float], NDArray[np.float32]] = field(default_factory=dict, repr=False)
    #: Rounds of the common-support iteration (0: both fields of view hold the whole object).
    support_rounds: int = 0
    #: The largest share of an image's mass outside the common support at ``motion``.
    truncated_fraction: float = 0.0
    #: The search's choice on the whole images (None when the support iteration did not run):
    #: its difference from ``motion`` is the truncation bias the iteration removed.
    whole_image_motion: RigidMotion | None = None


def _point_table(
    vol: Volume,
    image: NDArray[np.float32],
    *,
    sigmas: tuple[float, ...],
    n_powers: int,
    threads: int,
    progress: Progress,
    keep: tuple[float, ...] = (),
    weights: NDArray[np.float32] | None = None,
) -> tuple[dict[float, NDArray[np.float64]], dict[float, NDArray[np.float32]]]:
    """GCOM points (world mm) at every sigma of ``image`` (non-negative, on ``vol``'s grid),
    presmoothed inside ``vol``'s field of view and weighted by ``weights`` (a support) if given;
    and the presmoothed images for the sigmas in ``keep``."""
    smoother = FovSmoother(image, vol, max_sigma_vox=max(sigmas), threads=threads)
    table: dict[float, NDArray[np.float64]] = {}
    kept: dict[float, NDArray[np.float32]] = {}
    for i, s in enumerate(sigmas):
        img = smoother.smooth(s)
        if s in keep:
            kept[s] = img
        table[s] = voxel_to_world(vol.affine, np.array(_powers_of(img, n_powers, threads, weights)))
        progress("GCOM points", (i + 1) / len(sigmas))
    return table, kept


def _is_binary(data: NDArray[np.floating]) -> bool:
    nz = data[data > 0]
    return nz.size > 0 and float(nz.min()) == float(nz.max())


def candidate_motions(
    points_ref: dict[float, NDArray[np.float64]],
    points_mov: dict[float, NDArray[np.float64]],
    *,
    points: str,
) -> list[GcomCandidate]:
    """Every (sigma, powers) candidate: a triple of powers (``best3``) or all powers (``all``)."""
    cands = []
    for s, pr in points_ref.items():
        pm = points_mov[s]
        n = len(pr)
        groups = [tuple(range(n))] if points == "all" else list(itertools.combinations(range(n), 3))
        for g in groups:
            idx = list(g)
            cands.append(GcomCandidate(sigma_vox=s, powers=tuple(i + 1 for i in g), motion=fit_rigid(pr[idx], pm[idx])))
    return cands


class RmsdScorer:
    """RMSD (eq. 3) between the reference and the moved moving image over the overlap, on
    sub-lattices or the full grid.

    ``score(motion, stride)`` samples the full-resolution moving image at ``M·x`` for the
    reference voxels ``x`` with indices divisible by ``stride`` that both fields of view see
    (:func:`gcomreg.estimate.overlap.overlap_mask`), and divides the sum of squares by their
    number: stride 1 is the exact RMSD over the overlap, larger strides exact RMSDs over a
    regular subset of it. With both images whole inside their grids this is eq. (3) over the
    voxels whose moved position stays on the moving grid.
    """

    def __init__(
        self,
        reference: Volume,
        moving: Volume,
        *,
        interp: str = "linear",
        overlap: bool = True,
        threads: int | None = None,
        cache: PreparedReference | None = None,
    ):
        self.reference = reference
        self.moving = moving
        self.interp = interp
        self.overlap = overlap
        self.threads = default_threads() if threads is None else threads
        self._cache = cache

    def _ref(self, stride: int) -> NDArray[np.float32]:
        def make() -> NDArray[np.float32]:
            r = self.reference.data
            return np.ascontiguousarray(r[::stride, ::stride, ::stride])

        if self._cache is not None and self._cache.volume is self.reference:
            return self._cache.get(("sub-lattice", stride), make)
        if not hasattr(self, "_ref_sub"):
            self._ref_sub: dict[int, NDArray[np.float32]] = {}
        if stride not in self._ref_sub:
            self._ref_sub[stride] = make()
        return self._ref_sub[stride]

    def vmap(self, motion: RigidMotion) -> VoxelMap:
        return voxel_map(reference_affine=self.reference.affine, moving_affine=self.moving.affine, motion=motion)

    def moved(self, motion: RigidMotion, *, stride: int = 1, threads: int | None = None) -> NDArray[np.float32]:
        return resample(
            self.moving.data,
            self.vmap(motion),
            output_shape=self.reference.shape,
            interp=self.interp,
            stride=stride,
            threads=self.threads if threads is None else threads,
        )

    def score(self, motion: RigidMotion, *, stride: int = 1, threads: int | None = None) -> float:
        moved = self.moved(motion, stride=stride, threads=threads)
        if not self.overlap:  # eq. (3) over the whole grid, content moved off the grid counting as 0
            d0 = moved - self._ref(stride)
            return float(np.sqrt(np.mean(np.square(d0, dtype=np.float32), dtype=np.float64)))
        valid = overlap_mask(self.reference, self.moving, motion, stride=stride)
        if not valid.any():
            return float("inf")
        d = (moved - self._ref(stride))[valid]
        return float(np.sqrt(np.mean(np.square(d, dtype=np.float32), dtype=np.float64)))

    def score_many(self, motions: list[RigidMotion], *, stride: int) -> list[float]:
        """Score several motions, one per thread (each resample single-threaded)."""
        self._ref(stride)
        if stride == 1:
            return [self.score(m, stride=1) for m in motions]
        return thread_map(lambda m: self.score(m, stride=stride, threads=1), motions, threads=self.threads)


def _dedupe(cands: list[GcomCandidate]) -> list[GcomCandidate]:
    """Candidates with distinct motions (matrices equal to 1e-9 are scored once)."""
    seen: set[bytes] = set()
    uniq = []
    for c in cands:
        k = np.round(c.motion.matrix[:3], 9).tobytes()
        if k not in seen:
            seen.add(k)
            uniq.append(c)
    return uniq


def estimate_gcom(
    reference: Volume,
    moving: Volume,
    *,
    n_powers: int = 5,
    sigmas_vox: tuple[float, ...] = DEFAULT_SIGMAS_VOX,
    points: str = "best3",
    interp: str = "linear",
    exhaustive: bool = False,
    keep_smoothed: tuple[float, ...] = (),
    common_support: bool = True,
    threads: int | None = None,
    progress: Progress | None = None,
    cache: PreparedReference | None = None,
) -> GcomResult:
    """The GCOM motion estimate of ``moving`` relative to ``reference`` (paper sec. II.A).

    ``points``: ``best3`` tries every triple of the powers ``1..n_powers``; ``all`` fits all
    ``n_powers`` points at once (the paper's alternative). ``interp`` is the interpolation
    used to move the moving image when scoring (trilinear by default). ``exhaustive`` scores
    every candidate on the full grid (the plain search; slow, for checking). ``keep_smoothed``
    lists presmoothing sigmas whose smoothed images the result keeps (``smoothed``), so a
    refinement that presmooths with them need not smooth again. ``common_support``: where an edge
    of a field of view cuts the object, search again on the common support (module docstring);
    ``False``: the paper's search alone (what :func:`gcomreg.estimate.estimate_motion` does
    before a refinement, whose objective is over the overlap already). ``cache`` (the reference's
    :class:`~gcomreg.estimate.prepared.PreparedReference`, whose ``volume`` is ``reference``) keeps
    the reference's points and smoothed images for the next image estimated against it.
    """
    if n_powers < 3:
        raise InputError(f"at least three powers are needed to fix a rotation, got {n_powers}")
    if points not in ("best3", "all"):
        raise InputError(f"points must be 'best3' or 'all', got {points!r}")
    sig = tuple(sorted({float(s) for s in sigmas_vox}))
    if not sig or min(sig) < 0:
        raise InputError("presmoothing sigmas must be a non-empty list of values >= 0 (voxels)")
    for vol, name in ((reference, "reference"), (moving, "moving")):
        if _is_binary(vol.data):
            raise InputError(
                f"the {name} image is binary (one non-zero value): every power gives the same "
                "centre-of-mass point, so GCOM cannot fix a rotation; use --method pa"
            )
    n_threads = default_threads() if threads is None else threads
    prog = progress_or_noop(progress)
    prog("GCOM points", 0.0)
    raw = (nonnegative_weights(reference.data, name="reference"), nonnegative_weights(moving.data, name="moving"))
    # Where no field-of-view edge cuts either object (the rule of the truncation warning), the
    # paper's method on the whole images: the field of view plays no part (a reconstruction's
    # cylinder, shrunk by the collimator blur, may pass through the body's faint edge, and
    # masking it there would move the points for nothing).
    cut = max(edge_fraction(reference), edge_fraction(moving)) > EDGE_WARN_FRACTION
    vols = (reference, moving) if cut else (reference.with_fov(None), moving.with_fov(None))
    # The two images are independent: one thread each (FFT and reductions single-threaded
    # inside), which uses two cores better than splitting every FFT in two.
    outer = min(2, n_threads)
    inner = max(1, n_threads // outer)

    def tables(
        weights: tuple[NDArray[np.float32], NDArray[np.float32]] | None, keep: tuple[float, ...], stage: str
    ) -> list[tuple[dict[float, NDArray[np.float64]], dict[float, NDArray[np.float32]]]]:
        done = [0.0, 0.0]

        def points_of(which: int) -> tuple[dict[float, NDArray[np.float64]], dict[float, NDArray[np.float32]]]:
            def report(_: str, fraction: float) -> None:
                done[which] = fraction
                prog(stage, 0.5 * (done[0] + done[1]))

            if which == 0 and weights is None and cache is not None and cache.volume is reference:
                return cache.get(
                    ("gcom points", sig, n_powers, tuple(keep), cut),
                    lambda: _point_table(
                        vols[0], raw[0], sigmas=sig, n_powers=n_powers, threads=inner, progress=report, keep=keep
                    ),
                )
            return _point_table(
                vols[which],
                raw[which],
                sigmas=sig,
                n_powers=n_powers,
                threads=inner,
                progress=report,
                keep=keep,
                weights=None if weights is None else weights[which],
            )

        return thread_map(points_of, [0, 1], threads=outer)

    (pref, kept_ref), (pmov, kept_mov) = tables(None, tuple(keep_smoothed), "GCOM points")
    spread = max(float(np.linalg.norm(p - p[0], axis=1).max()) for p in pref.values())
    if spread < 1e-3 * float(reference.spacing_mm.min()):
        raise InputError(
            "all generalized centre-of-mass points coincide (a binary or constant object), so "
            "GCOM cannot fix a rotation; use --method pa"
        )
    # First the paper's search: eq. (3) over the whole grid, points over the whole images.
    scorer = RmsdScorer(vols[0], vols[1], interp=interp, overlap=False, threads=n_threads, cache=cache)
    strides = [1] if exhaustive else scoring_strides(reference.shape)
    table, finalists = _search(pref, pmov, scorer, points=points, strides=strides, progress=prog)
    best = min(finalists, key=lambda c: c.rmsd)
    n_full = len(finalists)

    def supports(m: RigidMotion) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        return support_weights(reference, moving, m), support_weights(moving, reference, m.inverse())

    def lost_mass(w: tuple[NDArray[np.float32], NDArray[np.float32]]) -> float:
        return max(truncated_mass_fraction(reference, w[0]), truncated_mass_fraction(moving, w[1]))

    rounds = 0
    whole: RigidMotion | None = None
    w = supports(best.motion)
    lost = lost_mass(w)
    support_tables = None
    if common_support and cut and lost > SUPPORT_MASS_TOL:
        # Does the common support move the points? If not (by less than SUPPORT_SHIFT_VOX), the
        # truncation cannot bias them and the paper's answer stands.
        support_tables = tables(w, (), "GCOM points (common support)")
        (pref_s, _), (pmov_s, _) = support_tables
        shift = max(float(np.abs(a[s] - b[s]).max()) for a, b in ((pref, pref_s), (pmov, pmov_s)) for s in pref)
        if shift < SUPPORT_SHIFT_VOX * float(reference.spacing_mm.min()):
            support_tables = None
    if cut and not common_support:
        # A refinement follows and reports eq. (3) over the overlap: the start's RMSD there too
        best = replace(
            best,
            rmsd=RmsdScorer(reference, moving, interp=interp, overlap=True, threads=n_threads, cache=cache).score(
                best.motion
            ),
        )
    if support_tables is not None:
        # The search again with every candidate's points on the common support of the current
        # choice, scored over the overlap of the fields of view, as long as the choice's RMSD
        # over the overlap falls (a descent: it ends).
        whole = best.motion
        scorer = RmsdScorer(reference, moving, interp=interp, overlap=True, threads=n_threads, cache=cache)
        best = replace(best, rmsd=scorer.score(best.motion))
        for _ in range(SUPPORT_ROUNDS):
            (pref_s, _), (pmov_s, _) = support_tables or tables(w, (), "GCOM points (common support)")
            support_tables = None
            table_s, finalists_s = _search(pref_s, pmov_s, scorer, points=points, strides=strides, progress=prog)
            n_full += len(finalists_s)
            rounds += 1
            cand = min(finalists_s, key=lambda c: c.rmsd)
            if not cand.rmsd < best.rmsd * (1.0 - SUPPORT_RMSD_RTOL):
                break
            best, pref, pmov, table = cand, pref_s, pmov_s, table_s
            w = supports(best.motion)
        lost = lost_mass(w)
    idx = [p - 1 for p in best.powers]
    cond = point_set_conditioning(pref[best.sigma_vox][idx])
    widest = max(
        point_set_conditioning(p[list(tri)])
        for p in pref.values()
        for tri in itertools.combinations(range(n_powers), 3)
    )
    voxel = float(reference.spacing_mm.min())
    if widest < NEAR_SYMMETRIC_VOX * voxel:
        warn(
            "the GCOM points are nearly collinear: every triple at every sigma lies within "
            f"{widest:.3g} mm ({widest / voxel:.2g} voxel) of a common line (the object is close to "
            "symmetric about it, or its activity sits in two compartments), so the rotation about "
            "that line is poorly determined; compare with --method pa or use --refine"
        )
    return GcomResult(
        motion=best.motion,
        sigma_vox=best.sigma_vox,
        powers=best.powers,
        rmsd=best.rmsd,
        points_reference_mm=pref[best.sigma_vox],
        points_moving_mm=pmov[best.sigma_vox],
        conditioning_mm=cond,
        widest_conditioning_mm=widest,
        candidates=tuple(table.values()),
        n_scored_full=n_full,
        smoothed={**{("ref", s): v for s, v in kept_ref.items()}, **{("mov", s): v for s, v in kept_mov.items()}},
        support_rounds=rounds,
        truncated_fraction=lost,
        whole_image_motion=whole,
    )


def _search(
    pref: dict[float, NDArray[np.float64]],
    pmov: dict[float, NDArray[np.float64]],
    scorer: RmsdScorer,
    *,
    points: str,
    strides: list[int],
    progress: Progress,
) -> tuple[dict[int, GcomCandidate], list[GcomCandidate]]:
    """Score every distinct candidate, pruning on the sub-lattices: ``(table, finalists)``."""
    uniq = _dedupe(candidate_motions(pref, pmov, points=points))
    progress("scoring", 0.0)
    table = dict(enumerate(uniq))
    alive = list(table)
    for si, stride in enumerate(strides):
        values = scorer.score_many([table[i].motion for i in alive], stride=stride)
        field_name = {1: "rmsd", 2: "rmsd_medium"}.get(stride, "rmsd_coarse")
        for i, v in zip(alive, values, strict=True):
            table[i] = replace(table[i], **{field_name: v})  # type: ignore[arg-type]
        if stride != 1:
            keep = KEEP_FIRST_ROUND if si == 0 else KEEP_LATER_ROUNDS
            alive = [alive[j] for j in np.argsort(values, kind="stable")[:keep]]
        progress("scoring", (si + 1) / len(strides))
    return table, [table[i] for i in alive]
