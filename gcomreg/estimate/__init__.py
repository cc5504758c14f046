"""Motion estimation from pairs of 3-D images (pure numpy/scipy).

* :func:`estimate_motion` — the entry point the CLI and the workflow runner call;
* :mod:`.gcom` — generalized centre-of-mass points (Feng et al. 2006, eqs. 1–3);
* :mod:`.principal_axes` — principal axes (paper eqs. 4–6);
* :mod:`.refine` — intensity-based refinement (beyond the paper).

Every motion maps reference points to moving points (world mm, RAS+); see
:mod:`gcomreg.motion`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcomreg._helpers import Progress
from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate.common import check_pair, nonnegative_weights, warn
from gcomreg.estimate.gcom import DEFAULT_SIGMAS_VOX, GcomResult, RmsdScorer, estimate_gcom, point_set_spread
from gcomreg.estimate.overlap import EDGE_WARN_FRACTION, edge_fraction
from gcomreg.estimate.prepared import prepared
from gcomreg.estimate.principal_axes import PaResult, estimate_principal_axes
from gcomreg.estimate.refine import RefineResult, refine_motion, refine_presmoothing
from gcomreg.metrics import relative_rmsd
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.volume import Volume, center_of_mass_mm, grid_points_mm

__all__ = ["DEFAULT_ESTIMATION", "METHODS", "Estimate", "EstimationSettings", "estimate_motion"]

METHODS = ("gcom", "pa")


@dataclass(frozen=True)
class EstimationSettings:
    """How :func:`estimate_motion` estimates a rigid motion, with the defaults (the one place
    they are set).

    :func:`estimate_motion`, :func:`gcomreg.estimate.realign.realign` and
    :func:`gcomreg.estimate.frames.estimate_frames` take one as ``estimation=``; the CLI's
    estimation options (``--method``, ``--refine``, ``--refine-sigma``, ``--powers``,
    ``--sigmas``) build one.

    Parameters
    ----------
    method : str
        ``"gcom"``: generalized centre-of-mass points (Feng et al. 2006, the paper's method);
        ``"pa"``: principal axes (paper eqs. 4–6).
    refine : bool
        Then minimise the RMSD (paper eq. 3) over the six rigid parameters (rotation in deg,
        translation in mm), starting from the method's estimate.
    n_powers : int
        Number N (≥ 3) of GCOM power functions ``I¹ … Iᴺ``, one centre-of-mass point each.
    sigmas_vox : tuple of float
        GCOM presmoothing widths (Gaussian σ, voxels, ≥ 0) tried; the one with the lowest
        RMSD wins.
    points : str
        ``"best3"``: every triple of the N points, the one of lowest RMSD; ``"all"``: a
        least-squares fit of all N points at once.
    interp : str
        Interpolation that moves the moving image when scoring and refining: ``"linear"``
        (trilinear), ``"nearest"``, ``"cubic"`` or ``"gaussian"``.
    refine_sigma_vox : float
        Gaussian presmoothing (σ, voxels, ≥ 0) of both images inside the refinement objective.
    """

    method: str = "gcom"
    refine: bool = False
    n_powers: int = 5
    sigmas_vox: tuple[float, ...] = DEFAULT_SIGMAS_VOX
    points: str = "best3"
    interp: str = "linear"
    refine_sigma_vox: float = 1.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")
        if self.points not in ("best3", "all"):
            raise InputError(f"points must be 'best3' or 'all', got {self.points!r}")
        if self.n_powers < 3:
            raise InputError(f"at least three powers are needed to fix a rotation, got {self.n_powers}")
        if not self.refine_sigma_vox >= 0:
            raise InputError(f"the refinement's presmoothing must be >= 0 voxels, got {self.refine_sigma_vox}")
        # A list given for the widths is kept as a tuple: the settings stay hashable and frozen.
        object.__setattr__(self, "sigmas_vox", tuple(float(v) for v in self.sigmas_vox))

    @property
    def label(self) -> str:
        """The method as the motion files and reports name it: ``gcom``, ``pa``, ``gcom+refine`` …"""
        return self.method + ("+refine" if self.refine else "")


#: :class:`EstimationSettings` with every default.
DEFAULT_ESTIMATION = EstimationSettings()


@dataclass(frozen=True)
class Estimate:
    """One motion estimate (moving relative to reference) with everything a report needs.

    ``motion`` maps reference points to moving points (world mm). ``center_mm`` is the
    reference centre of mass: ``rotation_deg``/``translation_mm`` views are about it.
    ``rmsd`` is eq. (3) on the unsmoothed images at ``motion``; ``relative_rmsd`` divides it
    by the mean reference voxel value (see :mod:`gcomreg.metrics`).
    """

    motion: RigidMotion
    method: str
    center_mm: NDArray[np.float64]
    rmsd: float
    relative_rmsd: float
    rmsd_unmoved: float
    seconds: float
    gcom: GcomResult | None = None
    pa: PaResult | None = None
    refine: RefineResult | None = None
    warnings: tuple[str, ...] = field(default=())
    #: The images were divided by this before estimating (the reference's largest value,
    #: :class:`gcomreg.estimate.prepared.PreparedReference`); ``rmsd`` and
    #: ``rmsd_unmoved`` are in the images' own units, the methods' internals (``gcom``, ``refine``)
    #: in units of the divided images, which :meth:`details` multiplies back.
    intensity_scale: float = 1.0

    def details(self) -> dict[str, Any]:
        """Method details for the motion file (JSON-friendly)."""
        k = self.intensity_scale
        d: dict[str, Any] = {"rmsd_unmoved": self.rmsd_unmoved, "seconds": round(self.seconds, 4)}
        if self.gcom is not None:
            d["gcom"] = {
                "sigma_vox": self.gcom.sigma_vox,
                "powers": list(self.gcom.powers),
                "rmsd": self.gcom.rmsd * k,
                "points_reference_mm": self.gcom.points_reference_mm.tolist(),
                "points_moving_mm": self.gcom.points_moving_mm.tolist(),
                "conditioning_mm": self.gcom.conditioning_mm,
                "spread_mm": point_set_spread(self.gcom.points_reference_mm[[p - 1 for p in self.gcom.powers]]),
                "candidates": len(self.gcom.candidates),
                "scored_full_grid": self.gcom.n_scored_full,
                "support_rounds": self.gcom.support_rounds,
                "truncated_fraction": self.gcom.truncated_fraction,
            }
        if self.pa is not None:
            d["pa"] = {
                "center_reference_mm": self.pa.reference_axes.center_mm.tolist(),
                "center_moving_mm": self.pa.moving_axes.center_mm.tolist(),
                "eigenvalues_reference_mm2": self.pa.reference_axes.eigenvalues_mm2.tolist(),
                "eigenvalues_moving_mm2": self.pa.moving_axes.eigenvalues_mm2.tolist(),
                "support_rounds": self.pa.support_rounds,
                "truncated_fraction": self.pa.truncated_fraction,
            }
        if self.refine is not None:
            r = self.refine
            d["refine"] = {
                "sigma_vox": r.sigma_vox,
                "rmsd_start": r.rmsd_start * k,
                "rmsd_end": r.rmsd_end * k,
                "objective_start": r.objective_start * k,
                "objective_end": r.objective_end * k,
                "level_objectives": [[v * k for v in pair] for pair in r.level_objectives],
                "improved": r.improved,
                "levels": list(r.levels),
                "iterations": list(r.iterations),
                "start_matrix": r.start.matrix.tolist(),
                "overlap_fraction": r.overlap_fraction,
            }
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d


def estimate_motion(
    reference: Volume,
    moving: Volume,
    *,
    estimation: EstimationSettings = DEFAULT_ESTIMATION,
    threads: int | None = None,
    progress: Progress | None = None,
) -> Estimate:
    """Estimate the rigid motion of ``moving`` relative to ``reference``.

    Warnings about weak assumptions (a cut object, a near-symmetric one, little overlap) are
    issued as :class:`~gcomreg.errors.MethodWarning` and also kept in ``Estimate.warnings``.

    Parameters
    ----------
    reference, moving : Volume
        The two images (any non-negative unit, the same for both) with their affines (voxel →
        world mm, RAS+) and fields of view; the grids may differ.
    estimation : EstimationSettings
        Method (``gcom`` or ``pa``), refinement, GCOM powers, presmoothing widths (voxels),
        point selection, interpolation and the refinement's presmoothing (voxels); defaults:
        GCOM points, no refinement (:class:`EstimationSettings`).
    threads : int or None
        Threads (``None``: every CPU). The result does not depend on it.
    progress : callable or None
        ``progress(stage, fraction)``, ``fraction`` in [0, 1].

    Returns
    -------
    Estimate
        ``motion`` (reference point → moving point, world mm), the method's label, the
        reference's centre of mass (mm), the RMSD before and after (images' units), the time
        (s), each method's details and the warnings issued.
    """
    e = estimation
    method, refine, interp = e.method, e.refine, e.interp
    t0 = time.perf_counter()
    # Both images divided by the reference's scale (gcomreg.estimate.prepared): every estimator
    # works with values of order 1 whatever the unit, and the reference's own work is kept for
    # the next image estimated against it.
    prep = prepared(reference)
    scale = prep.scale
    reference = prep.volume
    moving = prep.moving(moving)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MethodWarning)
        check_pair(reference, moving)
        gres = pres = rres = None
        if method == "gcom":
            keep = tuple(refine_presmoothing(reference.shape, e.refine_sigma_vox)) if refine else ()
            gres = estimate_gcom(
                reference,
                moving,
                n_powers=e.n_powers,
                sigmas_vox=e.sigmas_vox,
                points=e.points,
                interp=interp,
                keep_smoothed=keep,
                # Before a refinement, the paper's search alone: the refinement's objective is
                # over the overlap already, and from that start it ends where it ends from the
                # common-support rounds' (docs/methods.md, "Truncation"), in a fifth of the time.
                common_support=not refine,
                threads=threads,
                progress=progress,
                cache=prep,
            )
            motion = gres.motion
        else:
            pres = estimate_principal_axes(reference, moving, threads=threads, cache=prep)
            motion = pres.motion
        ref_w = nonnegative_weights(reference.data, name="reference")
        center = center_of_mass_mm(reference.with_data(ref_w), what="reference image")
        if refine:
            rres = refine_motion(
                reference,
                moving,
                motion,
                sigma_vox=e.refine_sigma_vox,
                interp=interp,
                center_mm=center,
                rmsd_start=gres.rmsd if gres is not None else None,
                presmoothed=gres.smoothed if gres is not None else None,
                threads=threads,
                progress=progress,
                cache=prep,
            )
            motion = rres.motion
        scorer = RmsdScorer(reference, moving, interp=interp, threads=threads, cache=prep)
        if rres is not None:
            rmsd_final = rres.rmsd_end
        elif gres is not None:
            rmsd_final = gres.rmsd
        else:
            rmsd_final = scorer.score(motion)
        rmsd_unmoved = scorer.score(RigidMotion.identity())
        _warn_if_cut(reference, moving, gres=gres, pres=pres, refined=rres.motion if rres is not None else None)
    msgs = []
    for w in caught:
        if issubclass(w.category, MethodWarning):
            msgs.append(str(w.message))
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return Estimate(
        motion=motion,
        method=e.label,
        center_mm=center,
        rmsd=rmsd_final * scale,
        relative_rmsd=relative_rmsd(rmsd_final, reference.data),
        rmsd_unmoved=rmsd_unmoved * scale,
        intensity_scale=scale,
        seconds=time.perf_counter() - t0,
        gcom=gres,
        pa=pres,
        refine=rres,
        warnings=tuple(dict.fromkeys(msgs)),
    )


def _warn_if_cut(
    reference: Volume,
    moving: Volume,
    *,
    gres: GcomResult | None,
    pres: PaResult | None,
    refined: RigidMotion | None = None,
) -> None:
    """Warn when a field of view cuts the object, with the bias the overlap rules removed.

    The bias is the difference between the estimate from the whole images and the one on the
    common support, or the refined one over the overlap (rotation angle, and mean displacement
    over the reference object's voxels): what a method that ignores the field of view would have
    got wrong, as far as the common-support rounds or the refinement can tell."""
    cut = [
        (name, f)
        for name, v in (("reference", reference), ("moving", moving))
        if (f := edge_fraction(v)) > EDGE_WARN_FRACTION
    ]
    if not cut:
        return
    where = " and ".join(f"the {name} image ({100 * f:.0f}% of its maximum on the edge)" for name, f in cut)
    how = (
        "the refinement over the overlap"
        if refined is not None
        else "GCOM points and principal axes on the common support"
    )
    msg = (
        f"the edge of the field of view cuts the object in {where}: the estimate uses only what both "
        f"fields of view see (the overlap; {how})"
    )
    d = reference.data
    pts = grid_points_mm(reference, d > 0.05 * float(d.max()))
    for res, label in ((gres, "GCOM"), (pres, "principal-axes")):
        if res is None:
            continue
        whole = res.whole_image_motion or (res.motion if refined is not None else None)
        if whole is None:
            continue
        final, why = (
            (refined, "refined")
            if refined is not None
            else (res.motion, f"truncation bias removed, {res.support_rounds} common-support rounds")
        )
        msg += (
            f"; the whole-image {label} estimate was {rotation_error_deg(whole, final):.2g}° / "
            f"{mean_displacement_mm(whole, final, pts):.2g} mm away from it ({why})"
        )
    warn(msg)
