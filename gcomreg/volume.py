"""A 3-D image on a grid: voxel array plus its voxel-to-world affine.

Axis order and units: ``data[i, j, k]`` is the voxel with index ``(i, j, k)``
(NIfTI order); ``affine`` maps ``(i, j, k, 1)`` to world ``(x, y, z, 1)`` in mm,
RAS+ (the NIfTI scanner frame). Pure numpy: no file I/O here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError

__all__ = ["Volume", "check_same_grid", "grid_points_mm", "voxel_to_world"]


@dataclass(frozen=True)
class Volume:
    """An image (``data``, float32, 3-D) and its affine (4x4, voxel index → world mm RAS+)."""

    data: NDArray[np.float32]
    affine: NDArray[np.float64]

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
        return np.sqrt((self.affine[:3, :3] ** 2).sum(axis=0))

    @property
    def voxel_volume_ml(self) -> float:
        """Volume of one voxel in millilitres (cm³)."""
        return float(abs(np.linalg.det(self.affine[:3, :3])) / 1000.0)

    def with_data(self, data: ArrayLike) -> Volume:
        """The same grid holding other values."""
        return Volume(np.asarray(data, dtype=np.float32), self.affine)

    def center_mm(self) -> NDArray[np.float64]:
        """World position (mm) of the geometric centre of the grid."""
        return voxel_to_world(self.affine, (np.array(self.shape) - 1) / 2.0)


def voxel_to_world(affine: ArrayLike, ijk: ArrayLike) -> NDArray[np.float64]:
    """World mm of voxel indices (shape ``(..., 3)``) through a 4x4 affine."""
    a = np.asarray(affine, dtype=float)
    p = np.asarray(ijk, dtype=float)
    return p @ a[:3, :3].T + a[:3, 3]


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
