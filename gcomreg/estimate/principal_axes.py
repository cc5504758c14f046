"""Principal-axes registration (Alpert et al. 1990; Faber & Stokely 1988), paper eqs. (4)–(6).

The principal axes are the eigenvectors of the inertia tensor of the intensity
distribution (Faber & Stokely eq. 9), computed here in world mm about the centre
of mass. Matched axes are ordered by eigenvalue; their signs are chosen so that
the first two matched pairs are no more than 90 degrees apart and the third axis
completes a right-handed set in both images. Then ``R = Σ_k e'_k ⊗ e_k`` (eq. 4),
which rotates each ``e_k`` onto ``e'_k`` (eq. 6), and the translation is the
displacement of the centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import InputError
from gcomreg.estimate.common import nonnegative_weights, warn, weighted_moments
from gcomreg.motion import RigidMotion
from gcomreg.parallel import default_threads
from gcomreg.volume import Volume, voxel_to_world

__all__ = ["Axes", "PaResult", "estimate_principal_axes", "principal_axes"]

#: Eigenvalues closer than this (relative to the largest) are called nearly degenerate.
DEGENERACY_RTOL = 0.02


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


def principal_axes(volume: Volume, *, threads: int | None = None) -> Axes:
    """Centre of mass and inertia-tensor eigen-decomposition of a volume (world mm)."""
    w = nonnegative_weights(volume.data, name="input")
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
    motion: RigidMotion
    reference_axes: Axes
    moving_axes: Axes


def estimate_principal_axes(reference: Volume, moving: Volume, *, threads: int | None = None) -> PaResult:
    """Motion of ``moving`` relative to ``reference`` by principal axes (paper eqs. 4–6)."""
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
    e, f = match_axes(ar.axes, am.axes)
    rot = f @ e.T  # Σ_k f_k ⊗ e_k  (eq. 4)
    motion = RigidMotion.from_rotation(rot, center_mm=ar.center_mm, translation_mm=am.center_mm - ar.center_mm)
    return PaResult(motion=motion, reference_axes=ar, moving_axes=am)
