"""Fixed-point iterations over rigid motions: a motion as a 6-vector, and Anderson acceleration.

Several estimators alternate two steps until the motion stops changing: the projection-space
fit and the motion-modelled reconstruction (:mod:`gcomreg.estimate.projections`), realignment's
reconstruction and estimation, the common-support moments of principal axes and GCOM points
(:mod:`gcomreg.estimate.overlap`). Each is a map ``p ← G(p)`` on motions; written on 6-vectors
``(ω·lever, t)`` — the rotation vector about a centre ``c`` (rad) times a lever arm (mm), and the
displacement of ``c`` (mm) — it is accelerated by Anderson's method. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.motion import RigidMotion

__all__ = ["LEVER_MM", "anderson", "iterate_motion", "motion_from_vector", "motion_vector", "secant_step"]

#: Rotations are compared with translations at this lever arm (mm per rad: a 5 cm lever).
LEVER_MM = 50.0


def motion_vector(motion: RigidMotion, center_mm: ArrayLike, *, lever_mm: float = LEVER_MM) -> NDArray[np.float64]:
    """``(ω·lever_mm, t)``: the rotation vector (rad) about ``center_mm`` scaled to mm at the lever
    arm, and the displacement of ``center_mm`` (mm)."""
    c = np.asarray(center_mm, dtype=np.float64)
    return np.concatenate([motion.rotation_vector_rad() * lever_mm, motion.apply(c[None, :])[0] - c])


def motion_from_vector(vector: ArrayLike, center_mm: ArrayLike, *, lever_mm: float = LEVER_MM) -> RigidMotion:
    """The inverse of :func:`motion_vector`."""
    v = np.asarray(vector, dtype=np.float64)
    return RigidMotion.from_rotation_vector(v[:3] / lever_mm, translation_mm=v[3:], center_mm=center_mm)


def anderson(ps: list[NDArray[np.float64]], gs: list[NDArray[np.float64]], *, memory: int = 3) -> NDArray[np.float64]:
    """Anderson acceleration of the fixed-point iteration ``p ← G(p)`` (Walker & Ni 2011).

    ``ps[k]`` the iterates, ``gs[k] = G(ps[k])``. With residuals ``f_k = g_k − p_k`` the next
    iterate is ``g_k − ΔG γ``, ``γ`` minimising ``|f_k − ΔF γ|`` over the last ``memory``
    differences; the extrapolation is capped at ten times the plain step.

    >>> g = lambda p: 0.5 * p + 1.0  # fixed point 2
    >>> ps = [np.array([0.0]), np.array([1.0])]
    >>> float(anderson(ps, [g(p) for p in ps])[0])
    2.0
    """
    g = gs[-1]
    f = [gk - pk for pk, gk in zip(ps, gs, strict=True)]
    k = len(f)
    if k < 2:
        return g
    lo = max(0, k - 1 - memory)
    d_f = np.stack([f[i + 1] - f[i] for i in range(lo, k - 1)], axis=1)
    d_g = np.stack([gs[i + 1] - gs[i] for i in range(lo, k - 1)], axis=1)
    gamma = np.linalg.lstsq(d_f, f[-1], rcond=1e-8)[0]
    nxt = g - d_g @ gamma
    cap = 10.0 * float(np.linalg.norm(f[-1])) + 1e-9
    jump = nxt - g
    n = float(np.linalg.norm(jump))
    if n > cap:
        nxt = g + jump * (cap / n)
    return np.asarray(nxt, dtype=np.float64)


def iterate_motion(
    step: Callable[[RigidMotion], RigidMotion],
    start: RigidMotion,
    *,
    center_mm: ArrayLike,
    tol_mm: float,
    max_rounds: int,
    memory: int = 3,
) -> tuple[RigidMotion, int, bool]:
    """The fixed point ``M = step(M)`` from ``start``, Anderson-accelerated on motion vectors.

    Stops when an iterate changes the motion vector (:func:`motion_vector`, rotations at the
    default lever arm) by less than ``tol_mm``, or after ``max_rounds`` calls of ``step``.
    Returns ``(motion, rounds, converged)``; the motion returned is the last value ``step``
    gave, never an extrapolation that ``step`` has not been evaluated at.
    """
    c = np.asarray(center_mm, dtype=np.float64)
    p = motion_vector(start, c)
    ps: list[NDArray[np.float64]] = []
    gs: list[NDArray[np.float64]] = []
    last = start
    for k in range(1, max_rounds + 1):
        last = step(motion_from_vector(p, c))
        g = motion_vector(last, c)
        if float(np.linalg.norm(g - p)) < tol_mm:
            return last, k, True
        ps.append(p)
        gs.append(g)
        p = anderson(ps, gs, memory=memory)
    return last, max_rounds, False


#: The largest contraction rate :func:`secant_step` extrapolates for (a step of at most 1 / (1 − 0.8) = 5 plain steps).
SECANT_MAX_RATE = 0.8


def secant_step(ps: list[NDArray[np.float64]], gs: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """The next iterate of ``p ← G(p)`` by scalar secant (Aitken) extrapolation along the residual.

    With residuals ``r_k = G(p_k) − p_k`` the contraction rate is estimated as
    ``λ = (r_k · r_{k−1}) / (r_{k−1} · r_{k−1})`` (clipped to ``[0, SECANT_MAX_RATE]``) and the
    next iterate is ``p_k + r_k / (1 − λ)``: where the error shrinks by ``λ`` a round (an
    alternation whose image absorbs part of the motion's error), that lands on the fixed point.
    One rate for every parameter makes it robust to noisy ``G`` where :func:`anderson`'s
    least squares over several differences is not (an alternation of reconstruction and fit).

    >>> g = lambda p: 0.75 * p + 0.5  # fixed point 2, rate 0.75
    >>> ps = [np.array([0.0]), np.array([0.5])]
    >>> float(secant_step(ps, [g(p) for p in ps])[0])
    2.0
    """
    g = gs[-1]
    if len(ps) < 2:
        return np.asarray(g, dtype=np.float64)
    r = g - ps[-1]
    r0 = gs[-2] - ps[-2]
    rate = float(np.clip(np.dot(r, r0) / max(float(np.dot(r0, r0)), 1e-300), 0.0, SECANT_MAX_RATE))
    return np.asarray(ps[-1] + r / (1.0 - rate), dtype=np.float64)
