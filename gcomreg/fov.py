"""The field of view: the region of world space where an image was measured.

A reconstruction holds numbers everywhere on its grid, but it was *measured* only where the
scanner saw: inside the circle the detector sweeps transaxially, within the detector's axial
extent. Outside that region its voxels are zero (or arbitrary), not "no activity": content of
the object that has moved out of the field of view is missing, not absent. Estimators, sums
and comparisons therefore use only what both fields of view see (docs/conventions.md, "Field
of view").

A :class:`FieldOfView` is a region in world mm (RAS+), independent of any grid:

* a cylinder about an axis parallel to world z through ``center_xy_mm`` with ``radius_mm``
  (``None``: not limited transaxially), between the planes ``z_range_mm`` (``None``: not limited
  axially) — the shape of a SPECT or PET field of view;
* and/or a mask on a grid of its own (``mask``, ``mask_affine``): the points whose nearest mask
  voxel is true — the shape of any other support (``--fov MASK``).

The grid an image is stored on bounds its field of view too (nothing was stored outside it);
:func:`grid_box_contains` tests that part. Pure numpy: no file I/O here.

>>> fov = FieldOfView(radius_mm=10.0, z_range_mm=(-5.0, 5.0))
>>> fov.contains(np.array([[0.0, 9.0, 0.0], [0.0, 11.0, 0.0], [0.0, 0.0, 6.0]])).tolist()
[True, False, False]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError

__all__ = ["FieldOfView", "acquisition_fov", "grid_box_contains", "grid_coordinates_mm"]


@dataclass(frozen=True, eq=False)
class FieldOfView:
    """Where an image was measured, in world mm (RAS+); see the module docstring.

    ``radius_mm`` (mm, > 0, or ``None``) and ``center_xy_mm`` (mm) give the transaxial cylinder
    about the scanner axis (parallel to world z); ``z_range_mm`` (mm, low < high, or ``None``)
    the axial extent; ``mask`` (bool, ``(i, j, k)``) with ``mask_affine`` (voxel → world mm) an
    arbitrary support. A point is inside when it passes every test that is given; a field of
    view with none given is all of space (the image's grid box then bounds it alone).
    """

    radius_mm: float | None = None
    center_xy_mm: tuple[float, float] = (0.0, 0.0)
    z_range_mm: tuple[float, float] | None = None
    mask: NDArray[np.bool_] | None = None
    mask_affine: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.radius_mm is not None:
            r = float(self.radius_mm)
            if not (np.isfinite(r) and r > 0):
                raise InputError(f"field of view: radius {self.radius_mm!r} mm must be a finite number > 0")
            object.__setattr__(self, "radius_mm", r)
        c = tuple(float(v) for v in self.center_xy_mm)
        if len(c) != 2 or not np.all(np.isfinite(c)):
            raise InputError("field of view: the axis centre must be two finite numbers (x, y mm)")
        object.__setattr__(self, "center_xy_mm", c)
        if self.z_range_mm is not None:
            z = tuple(float(v) for v in self.z_range_mm)
            if len(z) != 2 or not np.all(np.isfinite(z)) or not z[0] < z[1]:
                raise InputError(
                    f"field of view: axial range {self.z_range_mm!r} mm must be two finite numbers, low < high"
                )
            object.__setattr__(self, "z_range_mm", z)
        if (self.mask is None) != (self.mask_affine is None):
            raise InputError("field of view: a mask needs its affine, and an affine its mask")
        if self.mask is not None:
            m = np.asarray(self.mask, dtype=bool)
            if m.ndim != 3:
                raise InputError(f"field of view: the mask must be 3-D, got shape {m.shape}")
            if not m.any():
                raise InputError("field of view: the mask has no voxel inside")
            a = np.asarray(self.mask_affine, dtype=np.float64)
            if a.shape != (4, 4) or not np.all(np.isfinite(a)) or abs(np.linalg.det(a[:3, :3])) < 1e-12:
                raise InputError("field of view: the mask's affine must be a finite, invertible 4x4 matrix")
            m.setflags(write=False)
            object.__setattr__(self, "mask", m)
            object.__setattr__(self, "mask_affine", a)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FieldOfView):
            return NotImplemented
        if self.as_dict() != other.as_dict() or (self.mask is None) != (other.mask is None):
            return False
        if self.mask is None or other.mask is None or self.mask_affine is None or other.mask_affine is None:
            return True
        return bool(np.array_equal(self.mask, other.mask) and np.array_equal(self.mask_affine, other.mask_affine))

    def __hash__(self) -> int:
        return hash((self.radius_mm, self.center_xy_mm, self.z_range_mm, self.mask is None))

    @property
    def is_unbounded(self) -> bool:
        """True when no test is given: the field of view is the grid box alone."""
        return self.radius_mm is None and self.z_range_mm is None and self.mask is None

    def contains(self, points_mm: ArrayLike) -> NDArray[np.bool_]:
        """Which world points (``(..., 3)`` mm) lie inside (the grid box is not tested here)."""
        p = np.asarray(points_mm, dtype=np.float64)
        return self.contains_xyz(p[..., 0], p[..., 1], p[..., 2])

    def contains_xyz(
        self, x: NDArray[np.floating], y: NDArray[np.floating], z: NDArray[np.floating]
    ) -> NDArray[np.bool_]:
        """:meth:`contains` for world coordinates given as three arrays of one shape (mm)."""
        inside = np.ones(np.shape(x), dtype=bool)
        if self.radius_mm is not None:
            cx, cy = self.center_xy_mm
            dx = x - np.asarray(cx, dtype=np.asarray(x).dtype)
            dy = y - np.asarray(cy, dtype=np.asarray(y).dtype)
            inside &= dx * dx + dy * dy <= self.radius_mm**2
        if self.z_range_mm is not None:
            lo, hi = self.z_range_mm
            inside &= (z >= lo) & (z <= hi)
        if self.mask is not None and self.mask_affine is not None:
            inv = np.linalg.inv(self.mask_affine)
            shape = self.mask.shape
            idx = []
            ok = inside.copy()
            for row in range(3):
                v = np.rint(inv[row, 0] * x + inv[row, 1] * y + inv[row, 2] * z + inv[row, 3])
                ok &= (v >= 0) & (v <= shape[row] - 1)
                idx.append(np.where(ok, v, 0).astype(np.intp))
            inside = ok & self.mask[idx[0], idx[1], idx[2]]
        return inside

    def mask_on(
        self, shape: tuple[int, int, int], affine: ArrayLike, *, motion_matrix: ArrayLike | None = None
    ) -> NDArray[np.bool_]:
        """The voxels of a grid (``shape``, ``affine``: voxel → world mm) whose centre ``x`` lies
        inside; with ``motion_matrix`` ``M`` (4x4), those whose ``M·x`` lies inside instead (the
        reference voxels a moving image's field of view sees, for ``M`` reference → moving)."""
        x, y, z = grid_coordinates_mm(shape, affine, motion_matrix=motion_matrix)
        return self.contains_xyz(x, y, z)

    def shrunk(self, margin_mm: float) -> FieldOfView | None:
        """The points at least ``margin_mm`` inside (radius and axial range shrunk by it, a mask
        eroded by it); ``None`` when nothing is left."""
        if margin_mm <= 0:
            return self
        radius = None if self.radius_mm is None else self.radius_mm - margin_mm
        if radius is not None and radius <= 0:
            return None
        z = None
        if self.z_range_mm is not None:
            z = (self.z_range_mm[0] + margin_mm, self.z_range_mm[1] - margin_mm)
            if not z[0] < z[1]:
                return None
        mask = self.mask
        if mask is not None and self.mask_affine is not None:
            from scipy import ndimage as ndi

            layers = int(np.ceil(margin_mm / float(np.min(np.linalg.norm(self.mask_affine[:3, :3], axis=0)))))
            mask = ndi.binary_erosion(mask, iterations=layers, border_value=0)
            if not mask.any():
                return None
        return FieldOfView(
            radius_mm=radius, center_xy_mm=self.center_xy_mm, z_range_mm=z, mask=mask, mask_affine=self.mask_affine
        )

    def as_dict(self) -> dict[str, Any]:
        """The analytic part as the sidecar writes it (a mask travels as its own image)."""
        d: dict[str, Any] = {}
        if self.radius_mm is not None:
            d["radius_mm"] = self.radius_mm
            d["center_xy_mm"] = list(self.center_xy_mm)
        if self.z_range_mm is not None:
            d["z_range_mm"] = list(self.z_range_mm)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, what: str = "field of view") -> FieldOfView:
        """The inverse of :meth:`as_dict` (unknown keys are ignored; bad values raise InputError)."""
        if not isinstance(d, dict):
            raise InputError(f"{what}: expected an object with radius_mm / z_range_mm")
        try:
            return cls(
                radius_mm=d.get("radius_mm"),
                center_xy_mm=tuple(d.get("center_xy_mm", (0.0, 0.0))),
                z_range_mm=None if d.get("z_range_mm") is None else tuple(d["z_range_mm"]),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise InputError(f"{what}: {exc}") from exc
            raise InputError(f"{what}: not numbers ({exc})") from exc


def grid_coordinates_mm(
    shape: tuple[int, ...], affine: ArrayLike, *, motion_matrix: ArrayLike | None = None, stride: int = 1
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """World x, y, z (mm, float32) of the voxel centres of a grid, one array per axis, each of
    the grid's shape; ``stride`` keeps every ``stride``-th voxel per axis; ``motion_matrix``
    ``M`` maps them first (``M·x``)."""
    a = np.asarray(affine, dtype=np.float64)
    if motion_matrix is not None:
        a = np.asarray(motion_matrix, dtype=np.float64) @ a
    ii, jj, kk = (np.arange(0, n, stride, dtype=np.float32) for n in shape[:3])
    out = []
    for row in range(3):
        r = a[row].astype(np.float32)
        out.append((r[0] * ii)[:, None, None] + (r[1] * jj)[None, :, None] + ((r[2] * kk) + r[3])[None, None, :])
    return out[0], out[1], out[2]


def grid_box_contains(
    x: NDArray[np.floating],
    y: NDArray[np.floating],
    z: NDArray[np.floating],
    *,
    shape: tuple[int, ...],
    affine: ArrayLike,
    margin_vox: float = 0.0,
) -> NDArray[np.bool_]:
    """Which world points (three arrays, mm) lie in a grid's box: voxel index within
    ``[margin_vox, n − 1 − margin_vox]`` on every axis. With ``margin_vox = 0`` a point inside is
    one trilinear interpolation computes from stored voxels only (nothing from beyond the edge)."""
    inv = np.linalg.inv(np.asarray(affine, dtype=np.float64))
    inside = np.ones(np.shape(x), dtype=bool)
    for row in range(3):
        r = inv[row].astype(np.float32)
        v = r[0] * x + r[1] * y + r[2] * z + r[3]
        inside &= (v >= margin_vox - 1e-4) & (v <= shape[row] - 1 - margin_vox + 1e-4)
    return inside


def acquisition_fov(geometry: Any) -> FieldOfView:
    """The field of view of a SPECT acquisition's reconstruction (an
    :class:`~gcomreg.geometry.AcquisitionGeometry`; gcomreg's conventions, docs/conventions.md).

    Transaxially, the cylinder about the rotation axis (world x = y = 0) that every view sees:
    radius the smaller of the detector's half width (``n_u · bin_mm / 2``, parallel holes) and
    the smallest radius of rotation (nothing beyond the collimator face is inside the orbit).
    Axially, the detector's extent (``n_v · bin_mm``, centred on z = 0, the image grid's centre).
    """
    half_width = 0.5 * float(geometry.n_u) * float(geometry.bin_mm)
    radius = min(half_width, float(min(geometry.radius_mm)))
    half_axial = 0.5 * float(geometry.n_v) * float(geometry.bin_mm)
    return FieldOfView(radius_mm=radius, center_xy_mm=(0.0, 0.0), z_range_mm=(-half_axial, half_axial))
