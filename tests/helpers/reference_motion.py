"""The rigid-motion algebra gcomreg had before it used scipy's ``Rotation``, kept as a reference.

gcomreg.motion now calls :class:`scipy.spatial.transform.Rotation`; tests/foundation/test_motion.py checks
the library-backed functions against these hand-written ones (``R = Rz·Ry·Rx`` from the
fixed-axis matrices, the gimbal-lock rule ``rx = 0``, Rodrigues, the SVD fits), so the
convention of docs/conventions.md is proved unchanged, not only assumed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _rx(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_to_rotation(angles_deg: ArrayLike) -> NDArray[np.float64]:
    """3x3 rotation ``R = Rz·Ry·Rx`` from Euler angles ``(rx, ry, rz)`` in degrees.

    >>> bool(np.allclose(euler_to_rotation((0, 0, 90)) @ [1, 0, 0], [0, 1, 0]))
    True
    """
    rx, ry, rz = np.deg2rad(np.asarray(angles_deg, dtype=float).reshape(3))
    return _rz(rz) @ _ry(ry) @ _rx(rx)


def rotation_to_euler(rotation: ArrayLike) -> NDArray[np.float64]:
    """Euler angles ``(rx, ry, rz)`` in degrees with ``R = Rz·Ry·Rx``.

    ``ry`` is in [−90, 90]; at gimbal lock (``|ry| = 90``) ``rx`` is set to 0 and
    the whole in-plane rotation is carried by ``rz``.
    """
    r = np.asarray(rotation, dtype=float)
    sy = -r[2, 0]
    sy = float(np.clip(sy, -1.0, 1.0))
    ry = np.arcsin(sy)
    if abs(sy) < 1.0 - 1e-12:
        rx = np.arctan2(r[2, 1], r[2, 2])
        rz = np.arctan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: cos(ry) = 0
        rx = 0.0
        rz = np.arctan2(-r[0, 1], r[1, 1])
    return np.rad2deg(np.array([rx, ry, rz]))


def rotation_vector_to_matrix(omega_rad: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: rotation by ``|ω|`` radians about the axis ``ω/|ω|``."""
    w = np.asarray(omega_rad, dtype=float).reshape(3)
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    a = np.sin(theta) / theta
    b = (1.0 - np.cos(theta)) / theta**2
    return np.eye(3) + a * k + b * (k @ k)


def rotation_matrix_to_vector(rotation: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rotation_vector_to_matrix` (angle in radians, in [0, π])."""
    r = np.asarray(rotation, dtype=float)
    cos_t = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    theta = np.arccos(cos_t)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-7:
        return v / 2.0
    if np.pi - theta < 1e-5:
        # Near 180 degrees: axis from the symmetric part, sign fixed by v.
        b = (r + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(b), 0.0, None))
        i = int(np.argmax(axis))
        axis = b[:, i] / np.sqrt(b[i, i])
        if np.dot(axis, v) < 0:
            axis = -axis
        return axis * theta
    return v * (theta / (2.0 * np.sin(theta)))


def nearest_rotation(m: ArrayLike) -> NDArray[np.float64]:
    """Closest proper rotation to a 3x3 matrix in the Frobenius norm (SVD, det +1)."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=float))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def fit_rigid(source_mm: ArrayLike, target_mm: ArrayLike, *, weights: ArrayLike | None = None) -> NDArray[np.float64]:
    """4x4 least-squares rigid motion sending ``source`` points onto ``target`` points.

    Arun, Huang & Blostein (1987) / Umeyama (1991): SVD of the cross-covariance,
    with the reflection guard (det = +1). This is the SVD least-squares step of
    Feng et al. (2006), sec. II.A (their ref. [28]). Points are ``(n, 3)`` in mm.
    """
    src, dst = (np.asarray(p, dtype=float).reshape(-1, 3) for p in (source_mm, target_mm))
    w = np.full(len(src), 1.0 / len(src)) if weights is None else np.asarray(weights, float) / np.sum(weights)
    cs, cd = w @ src, w @ dst
    u, _, vt = np.linalg.svd((src - cs).T @ ((dst - cd) * w[:, None]))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return np.block([[r, (cd - r @ cs)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
