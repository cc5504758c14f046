"""Rigid-body motion algebra: the one module that owns every conversion.

Convention (binding, see docs/conventions.md)
--------------------------------------------
A rigid motion is one 4x4 homogeneous matrix ``M`` in world millimetres (the
NIfTI scanner frame, RAS+). **The point at world position x in the reference
image is at M·x in the moving image**, so ``moving(M·x) ≈ reference(x)``. To
bring a moving image back onto the reference grid, sample ``moving`` at ``M·x``
for every reference voxel centre ``x``.

Feng et al. (2006), section II.A, write the same motion as
``x' = R (x − c) + c + t`` (rotation ``R`` about the centre ``c``, then the
translation ``t``); then ``M = [[R, t + c − R c], [0, 0, 0, 1]]``.

Euler angles are degrees with ``R = Rz · Ry · Rx``: rotation about the fixed x
axis first, then y, then z (right-handed, counter-clockwise when looking down
the axis towards the origin).

Examples
--------
>>> m = RigidMotion.from_euler((0, 15, 0), translation_mm=(10, 0, -5))
>>> [round(float(v), 6) for v in m.euler_deg()]
[0.0, 15.0, 0.0]
>>> back = m.inverse() @ m
>>> bool(np.allclose(back.matrix, np.eye(4)))
True
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from gcomreg.errors import InputError

__all__ = [
    "RIGID_ATOL",
    "RigidMotion",
    "check_rigid",
    "euler_to_rotation",
    "nearest_rotation",
    "rotation_matrix_to_vector",
    "rotation_to_euler",
    "rotation_vector_to_matrix",
]

#: Tolerance used when checking that a 3x3 block is a proper rotation (a motion made in memory).
ORTHONORMAL_ATOL = 1e-5

#: Tolerance for a matrix read from a file (:meth:`RigidMotion.from_matrix` with ``orthonormalize``):
#: the largest entry of ``R·Rᵀ − I``. A rotation written with five or more significant digits
#: passes and is snapped to the nearest rotation; a scale of 1.001, a shear or a mirror does not.
RIGID_ATOL = 1e-4

#: scipy's Euler sequence for gcomreg's angles: intrinsic z-y'-x'' is the same matrix as the
#: extrinsic x, y, z rotations of the convention (``R = Rz·Ry·Rx``); scipy returns the angles
#: in sequence order (rz, ry, rx) and, at gimbal lock, sets the last one (rx) to 0.
_EULER_SEQ = "ZYX"

_IDENTITY3 = np.eye(3)


def euler_to_rotation(angles_deg: ArrayLike) -> NDArray[np.float64]:
    """3x3 rotation ``R = Rz·Ry·Rx`` from Euler angles ``(rx, ry, rz)`` in degrees.

    >>> bool(np.allclose(euler_to_rotation((0, 0, 90)) @ [1, 0, 0], [0, 1, 0]))
    True
    """
    rx, ry, rz = np.asarray(angles_deg, dtype=float).reshape(3)
    return np.asarray(Rotation.from_euler(_EULER_SEQ, [rz, ry, rx], degrees=True).as_matrix(), dtype=float)


def rotation_to_euler(rotation: ArrayLike) -> NDArray[np.float64]:
    """Euler angles ``(rx, ry, rz)`` in degrees with ``R = Rz·Ry·Rx``.

    ``ry`` is in [−90, 90]; at gimbal lock (``|ry| = 90``) ``rx`` is set to 0 and
    the whole in-plane rotation is carried by ``rz``.
    """
    rot = Rotation.from_matrix(np.asarray(rotation, dtype=float))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        rz, ry, rx = rot.as_euler(_EULER_SEQ, degrees=True)
    return np.array([rx, ry, rz], dtype=float)


def rotation_vector_to_matrix(omega_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation by ``|ω|`` radians about the axis ``ω/|ω|`` (Rodrigues)."""
    w = np.asarray(omega_rad, dtype=float).reshape(3)
    return np.asarray(Rotation.from_rotvec(w).as_matrix(), dtype=float)


def rotation_matrix_to_vector(rotation: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rotation_vector_to_matrix` (angle in radians, in [0, π])."""
    return np.asarray(Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_rotvec(), dtype=float)


def nearest_rotation(m: ArrayLike) -> NDArray[np.float64]:
    """Closest proper rotation (det +1) to a 3x3 matrix in the Frobenius norm.

    ``‖M − R‖²`` is ``Σ_i ‖m_i − R e_i‖²`` over the columns ``m_i`` of ``M``: the point-set
    fit of the columns onto the unit axes, which :meth:`Rotation.align_vectors` solves (SVD,
    with the reflection guard, so a mirrored ``M`` still gives a proper rotation).
    """
    cols = np.asarray(m, dtype=float).reshape(3, 3).T
    return _align(cols, _IDENTITY3, None)


def _align(
    target: NDArray[np.float64], source: NDArray[np.float64], weights: NDArray[np.float64] | None
) -> NDArray[np.float64]:
    """The proper rotation ``R`` minimising ``Σ w_i ‖target_i − R source_i‖²`` (Kabsch)."""
    with warnings.catch_warnings():
        # A degenerate set (collinear points) has no unique answer; any minimiser will do,
        # as the SVD step always gave.
        warnings.filterwarnings("ignore", message="Optimal rotation is not", category=UserWarning)
        rot, _ = Rotation.align_vectors(target, source, weights=weights)
    return np.asarray(rot.as_matrix(), dtype=float)


def _rigid_problem(m: NDArray[np.float64], atol: float) -> str | None:
    """Why ``m`` is not a rigid motion (to within ``atol``), or None."""
    if m.shape != (4, 4):
        return f"shape {m.shape}; a 4x4 matrix is needed"
    if not np.all(np.isfinite(m)):
        return "it holds NaN or Inf"
    last_atol = 1e-9 if atol <= ORTHONORMAL_ATOL else 1e-6  # a matrix read from text: then set exactly
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=last_atol):
        return f"its last row is {' '.join(f'{v:g}' for v in m[3])}"
    r = m[:3, :3]
    det = float(np.linalg.det(r))
    if det < 0:
        return f"its 3x3 block mirrors: determinant {det:+.4g}"
    if float(np.abs(r @ r.T - np.eye(3)).max()) > atol:
        sv = np.linalg.svd(r, compute_uv=False)
        return f"its 3x3 block scales or shears: singular values {', '.join(f'{v:.4g}' for v in sv)}"
    return None


def check_rigid(matrix: ArrayLike, *, atol: float = RIGID_ATOL) -> NDArray[np.float64]:
    """``matrix`` as a float array when it is a rigid motion to within ``atol``, else an
    :class:`~gcomreg.errors.InputError` with the one message every reader of motions gives
    (the motion file, schedules, tracker files, DICOM Spatial Registration, ITK, ANTs and
    elastix transforms): a scale, a shear or a mirror is refused, never snapped to a rotation.
    Callers put the file and the frame in front.

    >>> check_rigid(np.diag([2.0, 2.0, 2.0, 1.0]))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    gcomreg.errors.InputError: not a rigid motion (its 3x3 block scales or shears: singular values 2, 2, 2): ...
    """
    try:
        m = np.array(matrix, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"not a rigid motion (not a matrix of numbers: {exc})") from None
    problem = _rigid_problem(m, atol)
    if problem is not None:
        raise InputError(
            f"not a rigid motion ({problem}): a rigid motion is a proper rotation (orthonormal 3x3 block, "
            f"determinant +1, to within {atol:g}) and a translation, last row 0 0 0 1"
        )
    return m


def _as_vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be three finite numbers, got {v!r}")
    return a


@dataclass(frozen=True)
class RigidMotion:
    """A rigid motion as a 4x4 world-mm matrix (reference point x → moving point M·x).

    ``matrix`` is the single source of truth; every other quantity is derived.
    Composition follows matrix order: ``(a @ b).apply(x) == a.apply(b.apply(x))``.
    """

    matrix: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        m = check_rigid(self.matrix, atol=ORTHONORMAL_ATOL)  # InputError, a ValueError
        m.setflags(write=False)
        object.__setattr__(self, "matrix", m)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def identity(cls) -> RigidMotion:
        return cls(np.eye(4))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike, *, orthonormalize: bool = False) -> RigidMotion:
        """From a 4x4 matrix. With ``orthonormalize`` (every reader of motion files does this) the
        matrix must be rigid to within :data:`RIGID_ATOL` (:func:`check_rigid`: a scale, shear or
        mirror is refused) and its 3x3 block is then snapped to the nearest rotation (the
        rounding of a matrix that went through text with few digits)."""
        if not orthonormalize:
            return cls(np.array(matrix, dtype=float))
        m = check_rigid(matrix)
        m[:3, :3] = nearest_rotation(m[:3, :3])
        m[3] = (0.0, 0.0, 0.0, 1.0)
        return cls(m)

    @classmethod
    def from_rotation(
        cls,
        rotation: ArrayLike,
        *,
        center_mm: ArrayLike = (0.0, 0.0, 0.0),
        translation_mm: ArrayLike = (0.0, 0.0, 0.0),
    ) -> RigidMotion:
        """``x' = R (x − c) + c + t`` (Feng et al. 2006, sec. II.A), all in world mm."""
        r = np.asarray(rotation, dtype=float)
        c = _as_vec3(center_mm, "center_mm")
        t = _as_vec3(translation_mm, "translation_mm")
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = t + c - r @ c
        return cls(m)

    @classmethod
    def from_euler(
        cls,
        rotation_deg: ArrayLike,
        *,
        translation_mm: ArrayLike = (0.0, 0.0, 0.0),
        center_mm: ArrayLike = (0.0, 0.0, 0.0),
    ) -> RigidMotion:
        """Euler angles ``(rx, ry, rz)`` in degrees (``R = Rz·Ry·Rx``) about ``center_mm``,
        then ``translation_mm``."""
        return cls.from_rotation(euler_to_rotation(rotation_deg), center_mm=center_mm, translation_mm=translation_mm)

    @classmethod
    def from_translation(cls, translation_mm: ArrayLike) -> RigidMotion:
        return cls.from_rotation(np.eye(3), translation_mm=translation_mm)

    @classmethod
    def from_rotation_vector(
        cls,
        omega_rad: ArrayLike,
        *,
        translation_mm: ArrayLike = (0.0, 0.0, 0.0),
        center_mm: ArrayLike = (0.0, 0.0, 0.0),
    ) -> RigidMotion:
        """Rotation vector ``ω`` (axis·angle, radians) about ``center_mm``, then ``translation_mm``."""
        return cls.from_rotation(
            rotation_vector_to_matrix(omega_rad), center_mm=center_mm, translation_mm=translation_mm
        )

    # ------------------------------------------------------------------ views
    @property
    def rotation(self) -> NDArray[np.float64]:
        """The 3x3 rotation ``R`` (a copy)."""
        return np.array(self.matrix[:3, :3])

    @property
    def offset_mm(self) -> NDArray[np.float64]:
        """The translation column of the matrix (the translation about the world origin)."""
        return np.array(self.matrix[:3, 3])

    def translation_mm(self, center_mm: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
        """``t`` in ``x' = R (x − c) + c + t``: where the centre ``c`` goes, minus ``c``."""
        c = _as_vec3(center_mm, "center_mm")
        return self.apply(c) - c

    def euler_deg(self) -> NDArray[np.float64]:
        """Euler angles ``(rx, ry, rz)`` in degrees, ``R = Rz·Ry·Rx``."""
        return rotation_to_euler(self.matrix[:3, :3])

    def rotation_vector_rad(self) -> NDArray[np.float64]:
        return rotation_matrix_to_vector(self.matrix[:3, :3])

    @property
    def rotation_angle_deg(self) -> float:
        """Total rotation angle (degrees, in [0, 180]) regardless of axis."""
        cos_t = np.clip((np.trace(self.matrix[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.rad2deg(np.arccos(cos_t)))

    # ------------------------------------------------------------------ algebra
    def inverse(self) -> RigidMotion:
        """The motion that maps moving-image points back to reference points."""
        r = self.matrix[:3, :3]
        m = np.eye(4)
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ self.matrix[:3, 3]
        return RigidMotion(m)

    def compose(self, other: RigidMotion) -> RigidMotion:
        """``self ∘ other``: apply ``other`` first, then ``self``."""
        m = self.matrix @ other.matrix
        m[:3, :3] = nearest_rotation(m[:3, :3])  # keep round-off from accumulating
        return RigidMotion(m)

    def relative_to(self, base: RigidMotion) -> RigidMotion:
        """The motion from ``base``'s pose to this one, ``self @ base⁻¹``: if ``base`` moves the
        reference to pose 0 and ``self`` moves it to pose k, the result moves pose 0 to pose k
        (how a tracker reports pose k against its baseline)."""
        return self @ base.inverse()

    def __matmul__(self, other: RigidMotion) -> RigidMotion:
        if not isinstance(other, RigidMotion):
            return NotImplemented
        return self.compose(other)

    def apply(self, points_mm: ArrayLike) -> NDArray[np.float64]:
        """Move points (world mm, shape ``(..., 3)``) from the reference to the moving pose."""
        p = np.asarray(points_mm, dtype=float)
        if p.shape[-1] != 3:
            raise ValueError(f"points must have a last axis of length 3, got shape {p.shape}")
        return p @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def allclose(self, other: RigidMotion, *, atol: float = 1e-9) -> bool:
        return bool(np.allclose(self.matrix, other.matrix, atol=atol))

    def describe(self, center_mm: ArrayLike = (0.0, 0.0, 0.0)) -> dict[str, list[float] | float]:
        """JSON-friendly views of the motion about ``center_mm``."""
        return {
            "center_mm": [float(v) for v in _as_vec3(center_mm, "center_mm")],
            "rotation_deg": [float(v) for v in self.euler_deg()],
            "translation_mm": [float(v) for v in self.translation_mm(center_mm)],
            "rotation_angle_deg": self.rotation_angle_deg,
        }


def mean_displacement_mm(a: RigidMotion, b: RigidMotion, points_mm: ArrayLike) -> float:
    """Mean distance (mm) between where motions ``a`` and ``b`` send the given points."""
    p = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    return float(np.mean(np.linalg.norm(a.apply(p) - b.apply(p), axis=1)))


def rotation_error_deg(estimate: RigidMotion, truth: RigidMotion) -> float:
    """Angle (degrees) of the rotation ``R_truthᵀ R_estimate`` that separates the two."""
    return (truth.inverse() @ estimate).rotation_angle_deg


def fit_rigid(source_mm: ArrayLike, target_mm: ArrayLike, *, weights: Sequence[float] | None = None) -> RigidMotion:
    """Least-squares rigid motion sending ``source`` points onto ``target`` points.

    Arun, Huang & Blostein (1987) / Umeyama (1991): SVD of the cross-covariance,
    with the reflection guard (det = +1), as :meth:`scipy.spatial.transform.Rotation.align_vectors`
    solves it for the centred points. This is the SVD least-squares step of
    Feng et al. (2006), sec. II.A (their ref. [28]). Points are ``(n, 3)`` in mm.
    """
    src = np.asarray(source_mm, dtype=float).reshape(-1, 3)
    dst = np.asarray(target_mm, dtype=float).reshape(-1, 3)
    if src.shape != dst.shape:
        raise ValueError(f"point sets differ in shape: {src.shape} vs {dst.shape}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    cs = w @ src
    cd = w @ dst
    r = _align(dst - cd, src - cs, w)
    return RigidMotion.from_rotation(r, center_mm=cs, translation_mm=cd - cs)
