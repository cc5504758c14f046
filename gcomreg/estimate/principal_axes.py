"""Principal-axes registration (Alpert et al. 1990; Faber & Stokely 1988), paper eqs. (4)–(6).

The principal axes are the eigenvectors of the inertia tensor of the intensity
distribution (Faber & Stokely eq. 9), computed here in world mm about the centre
of mass. Matched axes are ordered by eigenvalue; their signs are chosen so that
the first two matched pairs are no more than 90 degrees apart and the third axis
completes a right-handed set in both images. Then ``R = Σ_k e'_k ⊗ e_k`` (eq. 4),
which rotates each ``e_k`` onto ``e'_k`` (eq. 6), and the translation is the
displacement of the centre of mass.

Field of view (docs/methods.md, "Truncation and the field of view"): where a field of view cuts
the object, the moments of the two images describe different parts of it (what has moved out of
one image is missing from its moments), and the axes no longer move with the object. The
moments are then taken over the *common support*: each image weighted by the part of its field
of view whose counterpart lies in the other's (:func:`gcomreg.estimate.overlap.support_weights`),
which depends on the motion itself, so the estimate is iterated to a fixed point from the
whole-image one (``PaResult.support_rounds``; at most ``SUPPORT_ROUNDS``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcomreg._helpers import default_threads
from gcomreg.errors import InputError
from gcomreg.estimate.common import nonnegative_weights, warn, weighted_moments
from gcomreg.estimate.overlap import support_weights, truncated_mass_fraction
from gcomreg.estimate.prepared import PreparedReference
from gcomreg.fixedpoint import iterate_motion
from gcomreg.motion import RigidMotion
from gcomreg.volume import Volume, voxel_to_world

__all__ = ["Axes", "PaResult", "estimate_principal_axes", "principal_axes"]

#: Eigenvalues closer than this (relative to the largest) are called nearly degenerate.
DEGENERACY_RTOL = 0.02
#: The common-support iteration runs only when the support leaves out more than this share of
#: an image's mass (below it the whole-image moments are the common-support ones to round-off) ...
SUPPORT_MASS_TOL = 1e-4
#: ... stops when an iterate changes the motion by less than this (mm; rotations at 5 cm) ...
SUPPORT_TOL_MM = 1e-3
#: ... and after at most this many rounds.
SUPPORT_ROUNDS = 20


@dataclass(frozen=True)
class Axes:
    """Centre of mass (world mm), inertia eigenvalues (mm², ascending) and unit axes (columns)."""

    center_mm: NDArray[np.float64]
    eigenvalues_mm2: NDArray[np.float64]
    axes: NDArray[np.float64]  # (3, 3), column k is the axis of eigenvalues_mm2[k]
    mass: float

    @property
    def min_relative_gap(self) -> float:
        """Smallest gap between eigenvalues divided by the largest eigenvalue."""
        ev = self.eigenvalues_mm2
        return float(min(ev[1] - ev[0], ev[2] - ev[1]) / max(ev[2], 1e-30))


def principal_axes(volume: Volume, *, weights: NDArray[np.float32] | None = None, threads: int | None = None) -> Axes:
    """Centre of mass and inertia-tensor eigen-decomposition of a volume (world mm); with
    ``weights`` (0–1 on the volume's grid), of the intensities times the weights."""
    w = nonnegative_weights(volume.data, name="input")
    if weights is not None:
        w = w * weights
    m = weighted_moments(w, second=True, threads=default_threads() if threads is None else threads)
    if m.cov_ijk is None:
        raise InputError("the image has no positive voxel")
    a = volume.affine[:3, :3]
    cov = a @ m.cov_ijk @ a.T  # second central moments in world mm² (per unit mass)
    inertia = np.trace(cov) * np.eye(3) - cov  # Faber & Stokely (1988) eq. 9, per unit mass
    ev, vec = np.linalg.eigh(inertia)
    return Axes(
        center_mm=voxel_to_world(volume.affine, m.mean_ijk),
        eigenvalues_mm2=ev,
        axes=vec,
        mass=m.mass,
    )


def match_axes(ref: NDArray[np.float64], mov: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sign-fix two axis sets (columns): both right-handed, first two pairs at most 90° apart."""
    e = ref.copy()
    f = mov.copy()
    for k in (0, 1):
        if np.dot(e[:, k], f[:, k]) < 0:
            f[:, k] = -f[:, k]
    e[:, 2] = np.cross(e[:, 0], e[:, 1])
    f[:, 2] = np.cross(f[:, 0], f[:, 1])
    return e, f


@dataclass(frozen=True)
class PaResult:
    """Principal-axes estimate. ``support_rounds``: rounds of the common-support iteration (0 when
    both fields of view hold the whole object); ``truncated_fraction``: the largest share of an
    image's mass outside the common support at the result; ``whole_image_motion``: the estimate
    from the whole images (the common-support rounds start there) — its difference from
    ``motion`` is the truncation bias the iteration removed."""

    motion: RigidMotion
    reference_axes: Axes
    moving_axes: Axes
    support_rounds: int = 0
    truncated_fraction: float = 0.0
    whole_image_motion: RigidMotion | None = None


def _from_axes(ar: Axes, am: Axes) -> RigidMotion:
    e, f = match_axes(ar.axes, am.axes)
    rot = f @ e.T  # Σ_k f_k ⊗ e_k  (eq. 4)
    return RigidMotion.from_rotation(rot, center_mm=ar.center_mm, translation_mm=am.center_mm - ar.center_mm)


def estimate_principal_axes(
    reference: Volume, moving: Volume, *, threads: int | None = None, cache: PreparedReference | None = None
) -> PaResult:
    """Motion of ``moving`` relative to ``reference`` by principal axes (paper eqs. 4–6), on the
    common support of the two fields of view (module docstring). ``cache``: the reference's
    :class:`~gcomreg.estimate.prepared.PreparedReference` keeps its whole-image axes."""
    if cache is not None and cache.volume is reference:
        ar = cache.get(("principal axes",), lambda: principal_axes(reference, threads=threads))
    else:
        ar = principal_axes(reference, threads=threads)
    am = principal_axes(moving, threads=threads)
    for ax, name in ((ar, "reference"), (am, "moving")):
        if ax.min_relative_gap < DEGENERACY_RTOL:
            warn(
                f"the {name} image's inertia eigenvalues are nearly degenerate "
                f"({', '.join(f'{v:.4g}' for v in ax.eigenvalues_mm2)} mm²; smallest gap "
                f"{100 * ax.min_relative_gap:.2g}% of the largest): its principal axes are ill-defined "
                "and the rotation may be wrong by a swap of axes; try --method gcom"
            )
    whole = _from_axes(ar, am)
    wr = support_weights(reference, moving, whole)
    wm = support_weights(moving, reference, whole.inverse())
    lost = max(truncated_mass_fraction(reference, wr), truncated_mass_fraction(moving, wm))
    if lost <= SUPPORT_MASS_TOL:
        return PaResult(motion=whole, reference_axes=ar, moving_axes=am, whole_image_motion=whole)
    found: dict[str, Axes] = {}

    def on_support(m: RigidMotion) -> RigidMotion:
        found["ref"] = principal_axes(reference, weights=support_weights(reference, moving, m), threads=threads)
        found["mov"] = principal_axes(moving, weights=support_weights(moving, reference, m.inverse()), threads=threads)
        return _from_axes(found["ref"], found["mov"])

    motion, rounds, _ = iterate_motion(
        on_support, whole, center_mm=ar.center_mm, tol_mm=SUPPORT_TOL_MM, max_rounds=SUPPORT_ROUNDS
    )
    wr = support_weights(reference, moving, motion)
    wm = support_weights(moving, reference, motion.inverse())
    lost = max(truncated_mass_fraction(reference, wr), truncated_mass_fraction(moving, wm))
    return PaResult(
        motion=motion,
        reference_axes=found["ref"],
        moving_axes=found["mov"],
        support_rounds=rounds,
        truncated_fraction=lost,
        whole_image_motion=whole,
    )
