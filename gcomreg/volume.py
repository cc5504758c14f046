"""A 3-D image on a grid: voxel array plus its voxel-to-world affine.

Axis order and units: ``data[i, j, k]`` is the voxel with index ``(i, j, k)``
(NIfTI order); ``affine`` maps ``(i, j, k, 1)`` to world ``(x, y, z, 1)`` in mm,
RAS+ (the NIfTI scanner frame). Pure numpy: no file I/O here. The affine arithmetic is
:mod:`nibabel.affines` (``apply_affine``, ``voxel_sizes``: plain numpy, no file access), here
in one place for the whole package.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from nibabel.affines import apply_affine, voxel_sizes
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError
from gcomreg.fov import FieldOfView

__all__ = [
    "Volume",
    "center_of_mass_mm",
    "check_same_grid",
    "grid_points_mm",
    "spacing_mm",
    "voxel_to_world",
    "world_to_voxel",
]


@dataclass(frozen=True)
class Volume:
    """An image (``data``, float32, 3-D), its affine (4x4, voxel index → world mm RAS+) and its
    field of view (:class:`~gcomreg.fov.FieldOfView`, world mm; ``None``: the grid box alone,
    what an image with no other knowledge of where it was measured gets)."""

    data: NDArray[np.float32]
    affine: NDArray[np.float64]
    fov: FieldOfView | None = None

    def __post_init__(self) -> None:
        d = np.asarray(self.data)
        if d.ndim != 3:
            raise InputError(f"a volume must be 3-D, got {d.ndim}-D data of shape {d.shape}")
        a = np.asarray(self.affine, dtype=float)
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise InputError("the affine must be a finite 4x4 matrix")
        if abs(np.linalg.det(a[:3, :3])) < 1e-12:
            raise InputError("the affine is singular (zero voxel size or collinear axes)")
        if d.dtype != np.float32:
            d = d.astype(np.float32)
        object.__setattr__(self, "data", d)
        object.__setattr__(self, "affine", a)

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.data.shape
        return (int(s[0]), int(s[1]), int(s[2]))

    @property
    def spacing_mm(self) -> NDArray[np.float64]:
        """Voxel size along i, j, k (mm): the column norms of the affine."""
        return spacing_mm(self.affine)

    @property
    def voxel_volume_ml(self) -> float:
        """Volume of one voxel in millilitres (cm³)."""
        return float(abs(np.linalg.det(self.affine[:3, :3])) / 1000.0)

    def with_data(self, data: ArrayLike) -> Volume:
        """The same grid (and field of view) holding other values."""
        return Volume(np.asarray(data, dtype=np.float32), self.affine, self.fov)

    def with_fov(self, fov: FieldOfView | None) -> Volume:
        """The same image with another field of view."""
        return Volume(self.data, self.affine, fov)

    def fov_mask(self) -> NDArray[np.bool_]:
        """The voxels whose centre lies in the field of view (all of them when it is ``None``)."""
        if self.fov is None or self.fov.is_unbounded:
            return np.ones(self.shape, dtype=bool)
        return self.fov.mask_on(self.shape, self.affine)

    def center_mm(self) -> NDArray[np.float64]:
        """World position (mm) of the geometric centre of the grid."""
        return voxel_to_world(self.affine, (np.array(self.shape) - 1) / 2.0)


def voxel_to_world(affine: ArrayLike, ijk: ArrayLike) -> NDArray[np.float64]:
    """World mm of voxel indices (shape ``(..., 3)``) through a 4x4 affine.

    >>> voxel_to_world(np.diag([2.0, 2.0, 3.0, 1.0]), [[1, 2, 3]]).tolist()
    [[2.0, 4.0, 9.0]]
    """
    return np.asarray(apply_affine(np.asarray(affine, dtype=float), np.asarray(ijk, dtype=float)), dtype=np.float64)


def world_to_voxel(affine: ArrayLike, xyz_mm: ArrayLike) -> NDArray[np.float64]:
    """Voxel indices (fractional, shape ``(..., 3)``) of world points (mm) under a 4x4 affine.

    >>> world_to_voxel(np.diag([2.0, 2.0, 3.0, 1.0]), [[2.0, 4.0, 9.0]]).tolist()
    [[1.0, 2.0, 3.0]]
    """
    return voxel_to_world(np.linalg.inv(np.asarray(affine, dtype=float)), xyz_mm)


def spacing_mm(affine: ArrayLike) -> NDArray[np.float64]:
    """Voxel size along i, j, k (mm) of a 4x4 voxel-to-world affine: its column norms."""
    return np.asarray(voxel_sizes(np.asarray(affine, dtype=float)), dtype=np.float64)


def center_of_mass_mm(volume: Volume, *, what: str = "image") -> NDArray[np.float64]:
    """Intensity-weighted mean of the voxel centres (world mm, RAS+); negative voxels weigh 0.

    The one centre-of-mass function of gcomreg (reports, estimators, the tracker, the
    projection-space fit). Sums are float64; raises :class:`InputError` ("the {what} holds no
    activity") when no voxel is positive.

    >>> v = Volume(np.pad(np.ones((1, 1, 1), np.float32), ((2, 0), (0, 0), (0, 0))), np.eye(4))
    >>> center_of_mass_mm(v).tolist()
    [2.0, 0.0, 0.0]
    """
    w = np.clip(volume.data, 0.0, None).astype(np.float64)
    total = float(w.sum())
    if not total > 0:
        raise InputError(f"the {what} holds no activity")
    ijk = [float(w.sum(axis=tuple(a for a in range(3) if a != i)) @ np.arange(n)) for i, n in enumerate(w.shape)]
    return voxel_to_world(volume.affine, np.array(ijk) / total)


def grid_points_mm(volume: Volume, mask: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """World mm of voxel centres, ``(n, 3)``: all voxels, or those where ``mask`` is true."""
    idx = np.argwhere(mask) if mask is not None else np.indices(volume.shape).reshape(3, -1).T
    return voxel_to_world(volume.affine, idx)


def check_same_grid(a: Volume, b: Volume, *, what: str = "images", atol_mm: float = 1e-3) -> None:
    """Raise :class:`InputError` unless ``a`` and ``b`` share shape and affine."""
    if a.shape != b.shape:
        raise InputError(f"the {what} are on different grids: shape {a.shape} vs {b.shape}")
    if not np.allclose(a.affine, b.affine, atol=atol_mm):
        raise InputError(
            f"the {what} are on different grids: their affines differ by up to "
            f"{np.abs(a.affine - b.affine).max():.3g} mm"
        )
