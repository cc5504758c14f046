"""Image and motion figures of merit (pure numpy).

* ``rmsd`` — Feng et al. (2006) eq. (3): ``sqrt( (1/N) Σ_i (I_i(t) − I'_i(t+dt))² )`` over all
  N voxels of the reference grid, in image units.
* ``relative_rmsd`` — "the RMSD scaled by the counts" (paper, sec. III.A): the RMSD divided by
  the mean voxel value of the reference image, ``rmsd · N / Σ_i I_i(t)``. Dimensionless; it
  compares noise levels with different total counts (a fraction, not percent).
* ``rmse`` — the paper's Table III: the RMSD between an image and a truth image.
* ``image_rmsd`` — the RMSD of two images on one grid over the voxels both fields of view hold
  (:func:`fov_intersection`; docs/conventions.md, "Field of view"), and its relative value.
* motion errors — estimate against truth: per-axis translation (mm) and Euler angles (deg), the
  angle of the residual rotation, and the mean displacement (mm) over the object's voxels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.volume import Volume, check_same_grid

__all__ = ["MotionError", "fov_intersection", "image_rmsd", "motion_error", "relative_rmsd", "rmsd", "rmse"]


def rmsd(a: NDArray[np.floating], b: NDArray[np.floating]) -> float:
    """Root-mean-square difference over all voxels (paper eq. 3). Arrays of one shape."""
    if a.shape != b.shape:
        raise ValueError(f"RMSD needs images of one shape, got {a.shape} and {b.shape}")
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return float(np.sqrt(np.mean(d * d)))


def relative_rmsd(rmsd_value: float, reference: NDArray[np.floating]) -> float:
    """RMSD scaled by the counts: ``rmsd / mean(reference)`` (dimensionless)."""
    mean = float(np.mean(reference, dtype=np.float64))
    if mean <= 0:
        return float("nan")
    return rmsd_value / mean


def rmse(image: NDArray[np.floating], truth: NDArray[np.floating]) -> float:
    """Root-mean-square error of ``image`` against ``truth`` (the paper's Table III)."""
    return rmsd(image, truth)


def fov_intersection(a: Volume, b: Volume) -> NDArray[np.bool_] | None:
    """The voxels of two images on one grid that both fields of view hold (``None``: every voxel,
    both fields of view being the grid box)."""
    check_same_grid(a, b, what="images")
    if (a.fov is None or a.fov.is_unbounded) and (b.fov is None or b.fov.is_unbounded):
        return None
    return a.fov_mask() & b.fov_mask()


def image_rmsd(image: Volume, reference: Volume, *, mask: NDArray[np.bool_] | None = None) -> tuple[float, float]:
    """``(RMSD, relative RMSD)`` of ``image`` against ``reference`` (eq. 3; with a truth image as
    reference, the RMSE of Table III) over the voxels both fields of view hold, and only those
    in ``mask`` if given. The relative value divides by the reference's mean over those voxels."""
    sel = fov_intersection(image, reference)
    if mask is not None:
        sel = mask if sel is None else sel & mask
    a, b = (image.data, reference.data) if sel is None else (image.data[sel], reference.data[sel])
    if a.size == 0:
        return float("nan"), float("nan")
    e = rmsd(a, b)
    return e, relative_rmsd(e, b)


@dataclass(frozen=True)
class MotionError:
    """How far an estimated motion is from the truth (units in the names)."""

    translation_mm: tuple[float, float, float]  # estimate − truth, about center_mm, per axis
    rotation_deg: tuple[float, float, float]  # Euler (Rz·Ry·Rx) estimate − truth, per axis
    rotation_error_deg: float  # angle of R_truthᵀ R_estimate
    translation_error_mm: float  # |translation estimate − translation truth| about center_mm
    mean_displacement_error_mm: float  # mean |M_est x − M_true x| over the object's voxels
    max_displacement_error_mm: float

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def motion_error(
    estimate: RigidMotion,
    truth: RigidMotion,
    *,
    points_mm: ArrayLike,
    center_mm: ArrayLike,
) -> MotionError:
    """Compare two motions over the object's voxel centres ``points_mm`` ((n, 3) world mm)."""
    p = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    te = estimate.translation_mm(center_mm) - truth.translation_mm(center_mm)
    re = estimate.euler_deg() - truth.euler_deg()
    re = (re + 180.0) % 360.0 - 180.0
    disp = np.linalg.norm(estimate.apply(p) - truth.apply(p), axis=1)
    return MotionError(
        translation_mm=(float(te[0]), float(te[1]), float(te[2])),
        rotation_deg=(float(re[0]), float(re[1]), float(re[2])),
        rotation_error_deg=rotation_error_deg(estimate, truth),
        translation_error_mm=float(np.linalg.norm(te)),
        mean_displacement_error_mm=mean_displacement_mm(estimate, truth, p),
        max_displacement_error_mm=float(disp.max()) if len(disp) else 0.0,
    )
