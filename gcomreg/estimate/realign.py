"""One μ-map for every pose: reconstruct ⇄ estimate until the motion settles (pure numpy/scipy).

The paper reconstructs each pose with its own, perfectly registered μ-map. A clinic has one
CT, in one pose (the reference). Reconstructing a moved acquisition with the reference pose's
μ-map puts the attenuation correction in the wrong place, and the motion estimated from that
image is biased. :func:`realign` removes the bias by alternation:

1. **start** (round 0): the current motion ``M_k`` of each moving acquisition ``k`` is the
   identity (``start="identity"``), or the motion estimated from images reconstructed
   without attenuation correction (``start="nac"``: no μ-map, hence no mismatch, but the
   images are biased differently);
2. **round r = 1, 2, …**: reconstruct acquisition ``k`` with the μ-map moved into its pose by
   ``M_k`` (:func:`gcomreg.recon.osem.mu_map_in_pose`: ``μ_k(y) = μ(M_k⁻¹·y)``, trilinear), estimate
   the motion of that image against the reference reconstruction (which uses the μ-map as it
   is, once), and take the estimates as the new ``M_k``;
3. **stop** after the round in which every motion changed by less than ``tol_deg`` (rotation
   angle of ``M_new · M_oldˆ-1``) **and** ``tol_mm`` (mean displacement of the μ-map's voxels
   between ``M_old`` and ``M_new``), or after ``rounds`` rounds. The change of round 1 is
   measured from the start, so a converged result has at least one round whose μ-map was
   already where that round's estimate puts it (within the tolerances).

The reconstructions kept are the last round's: each made with the μ-map at the motion the
round started from, which after convergence is within the tolerances of the final estimate.

All motions map reference points to moving points (world mm, RAS+; :mod:`gcomreg.motion`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg._helpers import Progress, progress_or_noop
from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import DEFAULT_ESTIMATION, Estimate, EstimationSettings, estimate_motion
from gcomreg.geometry import ProjectionData
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.recon.osem import DEFAULT_OSEM, OsemSettings, Reconstruction, reconstruct
from gcomreg.volume import Volume, grid_points_mm

__all__ = [
    "DEFAULT_ROUNDS",
    "DEFAULT_START",
    "DEFAULT_TOL_DEG",
    "DEFAULT_TOL_MM",
    "STARTS",
    "RealignResult",
    "RealignRound",
    "motion_change",
    "realign",
]

STARTS = ("identity", "nac")
DEFAULT_ROUNDS = 4
#: The start measured closer to the truth on the MCAT pair (docs/reconstruction.md).
DEFAULT_START = "nac"
DEFAULT_TOL_DEG = 0.05
DEFAULT_TOL_MM = 0.05
#: The μ-map's voxels over which the change (mm) is averaged: every STRIDE-th along each axis.
_CHANGE_STRIDE = 2


@dataclass(frozen=True)
class RealignRound:
    """One round: the motion of each moving acquisition it ends with, and how it got there.

    ``round`` is 0 for the start (``start="nac"``: estimated from non-attenuation-corrected
    images; ``"identity"``: no estimate, ``rmsd`` empty). ``mu_motions`` are the motions the
    μ-map was moved by for this round's reconstructions (empty for round 0). ``change_deg`` /
    ``change_mm``: rotation angle (deg) and mean displacement over the μ-map's voxels (mm)
    between this round's motions and the previous round's (round 0: from the identity).
    ``rmsd`` / ``relative_rmsd``: eq. (3) of the final estimate of each pair.
    """

    round: int
    motions: tuple[RigidMotion, ...]
    mu_motions: tuple[RigidMotion, ...]
    change_deg: tuple[float, ...]
    change_mm: tuple[float, ...]
    rmsd: tuple[float, ...]
    relative_rmsd: tuple[float, ...]
    seconds: float

    @property
    def max_change_deg(self) -> float:
        return max(self.change_deg, default=0.0)

    @property
    def max_change_mm(self) -> float:
        return max(self.change_mm, default=0.0)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly: one entry per moving acquisition."""
        frames = []
        for k, m in enumerate(self.motions):
            f: dict[str, Any] = {
                "matrix": m.matrix.tolist(),
                "change_deg": self.change_deg[k],
                "change_mm": self.change_mm[k],
            }
            if self.mu_motions:
                f["mu_matrix"] = self.mu_motions[k].matrix.tolist()
            if self.rmsd:
                f["rmsd"] = self.rmsd[k]
                f["relative_rmsd"] = self.relative_rmsd[k]
            frames.append(f)
        return {"round": self.round, "seconds": round(self.seconds, 3), "frames": frames}


@dataclass(frozen=True)
class RealignResult:
    """The realigned motions, the last reconstructions and the history.

    ``estimates[k]``: the final estimate of moving acquisition ``k`` (its ``motion`` is the
    result). ``reference``: the reference reconstruction (μ-map as given). ``moving[k]``: the
    last round's reconstruction of acquisition ``k``. ``rounds``: round 0 (the start) and every
    round run. ``converged``: the last round's change was within both tolerances.
    """

    estimates: tuple[Estimate, ...]
    reference: Reconstruction
    moving: tuple[Reconstruction, ...]
    rounds: tuple[RealignRound, ...]
    converged: bool
    start: str
    tol_deg: float
    tol_mm: float
    seconds: float
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def motions(self) -> tuple[RigidMotion, ...]:
        return tuple(e.motion for e in self.estimates)

    @property
    def n_rounds(self) -> int:
        """Rounds run after the start (each reconstructs and estimates every moving acquisition)."""
        return len(self.rounds) - 1

    def history_json(self) -> dict[str, Any]:
        """The ``realign`` key of the motion file: settings, stopping rule and every round."""
        return {
            "start": self.start,
            "converged": self.converged,
            "rounds_run": self.n_rounds,
            "tol_deg": self.tol_deg,
            "tol_mm": self.tol_mm,
            "change": "rotation angle (deg) and mean displacement over the mu-map's voxels (mm) "
            "between successive rounds' motions",
            "mu_interpolation": "linear",
            "seconds": round(self.seconds, 3),
            **self.settings,
            "rounds": [r.to_json() for r in self.rounds],
        }


def motion_change(new: RigidMotion, old: RigidMotion, *, points_mm: ArrayLike) -> tuple[float, float]:
    """``(angle_deg, mean_displacement_mm)`` between two motions: the rotation angle of
    ``new`` relative to ``old`` and the mean distance between where they send ``points_mm``."""
    return rotation_error_deg(new, old), mean_displacement_mm(new, old, points_mm)


def _mu_points(mu: NDArray[np.float32], affine: NDArray[np.float64]) -> NDArray[np.float64]:
    sub = np.zeros(mu.shape, dtype=bool)
    s = _CHANGE_STRIDE
    sub[::s, ::s, ::s] = mu[::s, ::s, ::s] > 0
    if not sub.any():
        sub = mu > 0
    return grid_points_mm(Volume(mu, affine), sub)


def _check_inputs(
    reference: ProjectionData, moving: Sequence[ProjectionData], mu: NDArray[np.float32]
) -> NDArray[np.float64]:
    if not moving:
        raise InputError("realign needs at least one moving acquisition besides the reference")
    g0 = reference.geometry
    affine = g0.image_affine()
    if mu.shape != g0.image_shape:
        raise InputError(f"the μ-map has shape {mu.shape}, but the acquisitions' image grid is {g0.image_shape}")
    if not np.any(mu > 0):
        raise InputError("the μ-map has no positive voxel: nothing to realign")
    for k, d in enumerate(moving):
        g = d.geometry
        if g.image_shape != g0.image_shape or not np.allclose(g.image_affine(), affine, atol=1e-3):
            raise InputError(
                f"moving acquisition {k + 1} reconstructs on a different image grid "
                f"({g.image_shape}, {g.bin_mm} mm voxels) than the reference ({g0.image_shape}, "
                f"{g0.bin_mm} mm): one μ-map needs one grid"
            )
    return affine


class _RoundProgress:
    """Maps the reconstructions' and estimates' progress onto one bar per round."""

    def __init__(self, progress: Progress, stage: str, n_jobs: int) -> None:
        self.progress, self.stage, self.n_jobs = progress, stage, max(n_jobs, 1)
        self.job = 0
        self.best = 0.0

    def next(self) -> Progress:
        j = self.job
        self.job += 1
        self.best = 0.0

        def cb(stage: str, fraction: float) -> None:
            if stage == "osem":  # an estimate's stages restart at 0: count the job when done
                self.best = max(self.best, min(max(fraction, 0.0), 1.0))
            self.progress(self.stage, (j + self.best) / self.n_jobs)

        return cb

    def done(self) -> None:
        self.progress(self.stage, 1.0)


def realign(
    reference: ProjectionData,
    moving: Sequence[ProjectionData],
    mu_map_cm: ArrayLike,
    *,
    start: str = DEFAULT_START,
    rounds: int = DEFAULT_ROUNDS,
    tol_deg: float = DEFAULT_TOL_DEG,
    tol_mm: float = DEFAULT_TOL_MM,
    osem: OsemSettings = DEFAULT_OSEM,
    estimation: EstimationSettings = DEFAULT_ESTIMATION,
    threads: int | None = None,
    progress: Progress | None = None,
    on_round: Callable[[RealignRound], None] | None = None,
) -> RealignResult:
    """Motion of each ``moving`` acquisition relative to ``reference`` with one μ-map.

    Each round reconstructs every moving acquisition with the μ-map moved by its current
    motion and estimates its motion against the reference reconstruction (module docstring).

    Parameters
    ----------
    reference : ProjectionData
        The reference acquisition (projections in counts, and its geometry).
    moving : sequence of ProjectionData
        The moving acquisitions (at least one), each reconstructing on the reference's image grid.
    mu_map_cm : array_like
        μ-map (cm⁻¹) in the reference acquisition's pose, on the image grid every acquisition
        reconstructs on (``geometry.image_affine()``).
    start : str
        Round 0: ``"identity"`` (no motion) or ``"nac"`` (the motions estimated from images
        reconstructed without attenuation correction).
    rounds : int
        At most this many rounds after the start (≥ 1).
    tol_deg : float
        Stop once every motion's rotation changed by less than this in a round (deg, ≥ 0) …
    tol_mm : float
        … and its mean displacement over the μ-map's voxels by less than this (mm, ≥ 0).
    osem : OsemSettings
        Every reconstruction's OSEM settings (:class:`gcomreg.recon.osem.OsemSettings`).
    estimation : EstimationSettings
        Every estimate's settings (:class:`gcomreg.estimate.EstimationSettings`); GCOM points
        without refinement are unstable here (a warning says so): use ``refine=True`` or ``pa``.
    threads : int or None
        Threads of the projector and of the estimator (``None``: every CPU).
    progress : callable or None
        ``progress(f"round {r}", fraction)`` per round (``"start (no AC)"`` for round 0).
    on_round : callable or None
        ``on_round(round)`` with each :class:`RealignRound`, after the start and after every round.

    Returns
    -------
    RealignResult
        The final estimates (``motion``: reference point → moving point, world mm), the reference
        and last-round reconstructions (counts per voxel), every round's motions and changes
        (deg, mm), whether it converged, and the time (s).
    """
    method, refine = estimation.method, estimation.refine
    if start not in STARTS:
        raise InputError(f"unknown start {start!r}; choose from {', '.join(STARTS)}")
    if rounds < 1:
        raise InputError(f"realign needs at least one round, got {rounds}")
    if not (tol_deg >= 0 and tol_mm >= 0):
        raise InputError(f"the tolerances must be >= 0, got {tol_deg} deg and {tol_mm} mm")
    if method == "gcom" and not refine:
        warnings.warn(
            "GCOM points alone are unstable in realign: the best-RMSD triple jumps when the "
            "μ-map moves, and a wrong estimate misplaces the μ-map further (on the 64³ MCAT pair "
            "its error grew from about 1° to tens of degrees within 4 rounds, "
            "docs/methods.md); use --refine, or --method pa",
            MethodWarning,
            stacklevel=2,
        )
    report = progress_or_noop(progress)
    t_start = time.perf_counter()
    mu = np.asarray(mu_map_cm, dtype=np.float32)
    affine = _check_inputs(reference, moving, mu)
    points_mm = _mu_points(mu, affine)
    n = len(moving)

    def vol(rec: Reconstruction) -> Volume:
        return rec.volume

    warned: set[str] = set()

    def estimate_all(ref_img: Volume, images: Sequence[Volume], bar: _RoundProgress) -> list[Estimate]:
        out = []
        for k, img in enumerate(images):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", MethodWarning)
                try:
                    out.append(
                        estimate_motion(ref_img, img, estimation=estimation, threads=threads, progress=bar.next())
                    )
                except InputError as exc:
                    raise InputError(f"moving acquisition {k + 1}: {exc}") from exc
            for w in caught:  # each round repeats the estimator's warnings: show each once
                text = f"moving acquisition {k + 1}: {w.message}" if n > 1 else str(w.message)
                if text not in warned:
                    warned.add(text)
                    warnings.warn(text, w.category, stacklevel=3)
        return out

    def changes(new: Sequence[RigidMotion], old: Sequence[RigidMotion]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        c = [motion_change(a, b, points_mm=points_mm) for a, b in zip(new, old, strict=True)]
        return tuple(x for x, _ in c), tuple(y for _, y in c)

    history: list[RealignRound] = []
    identity = tuple(RigidMotion.identity() for _ in range(n))

    # Round 0: the start.
    t0 = time.perf_counter()
    if start == "nac":
        bar = _RoundProgress(report, "start (no AC)", 2 * (n + 1))
        nac_ref = vol(reconstruct(reference, mu_map_cm=None, osem=osem, threads=threads, progress=bar.next()))
        nac = [vol(reconstruct(d, mu_map_cm=None, osem=osem, threads=threads, progress=bar.next())) for d in moving]
        est0 = estimate_all(nac_ref, nac, bar)
        bar.done()
        current = tuple(e.motion for e in est0)
        rmsd0 = tuple(e.rmsd for e in est0)
        rel0 = tuple(e.relative_rmsd for e in est0)
    else:
        current, rmsd0, rel0 = identity, (), ()
    cdeg, cmm = changes(current, identity)
    history.append(RealignRound(0, current, (), cdeg, cmm, rmsd0, rel0, time.perf_counter() - t0))
    if on_round is not None:
        on_round(history[-1])

    ref_rec: Reconstruction | None = None
    recs: list[Reconstruction] = []
    estimates: list[Estimate] = []
    converged = False
    for r in range(1, rounds + 1):
        t0 = time.perf_counter()
        bar = _RoundProgress(report, f"round {r}", 2 * n + (1 if ref_rec is None else 0))
        if ref_rec is None:
            ref_rec = reconstruct(reference, mu_map_cm=mu, osem=osem, threads=threads, progress=bar.next())
        mu_motions = current
        recs = [
            reconstruct(d, mu_map_cm=mu, mu_motion=m, osem=osem, threads=threads, progress=bar.next())
            for d, m in zip(moving, mu_motions, strict=True)
        ]
        estimates = estimate_all(vol(ref_rec), [vol(x) for x in recs], bar)
        bar.done()
        current = tuple(e.motion for e in estimates)
        cdeg, cmm = changes(current, mu_motions)
        history.append(
            RealignRound(
                r,
                current,
                mu_motions,
                cdeg,
                cmm,
                tuple(e.rmsd for e in estimates),
                tuple(e.relative_rmsd for e in estimates),
                time.perf_counter() - t0,
            )
        )
        if on_round is not None:
            on_round(history[-1])
        if max(cdeg) < tol_deg and max(cmm) < tol_mm:
            converged = True
            break
    assert ref_rec is not None
    settings = {
        "method": estimation.label,
        "iterations": osem.iterations,
        "subsets": osem.subsets,
        "resolution_model": osem.resolution_model,
        "scatter": osem.scatter,
        "max_rounds": rounds,
    }
    return RealignResult(
        estimates=tuple(estimates),
        reference=ref_rec,
        moving=tuple(recs),
        rounds=tuple(history),
        converged=converged,
        start=start,
        tol_deg=float(tol_deg),
        tol_mm=float(tol_mm),
        seconds=time.perf_counter() - t_start,
        settings=settings,
    )
