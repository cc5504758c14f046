"""Rigid motion inside one SPECT acquisition, estimated from the projections (pure numpy/scipy).

The paper's GCOM method needs an angularly complete image of every motion state; a patient who
moves once or twice during one acquisition gives none. This module estimates such *step*
motion from the projections themselves (``gcomreg estimate-projections``, docs/methods.md).

Model
-----
The views split into segments (time steps ``[K_s, K_{s+1})``), one rigid state per segment,
state 0 the reference. The expected counts of a view ``θ`` in segment ``s`` are::

    ŷ_θ(M_s) = H_θ(μ ∘ M_s⁻¹) (x ∘ M_s⁻¹)

``x`` the reference image, ``μ`` the μ-map (reference pose), ``M_s`` the state's motion
(reference point → state point, world mm), ``x ∘ M⁻¹`` the content moved by ``M``
(:func:`move_image`). ``M_s`` maximises the Poisson log-likelihood ``Σ y log ŷ − ŷ`` of the
segment's views only, by Levenberg–Marquardt on the Fisher scoring system ``(Jᵀ W J + λ D) δ =
Jᵀ W (y − ŷ)``, ``W = 1/ŷ``. The update ``δ = (ω, t)`` (rotation vector, rad, about the
reference image's centre of mass ``c``; translation, mm) is composed on the left,
``M ← D(δ)·M`` with ``D(δ)y = R(ω)(y − c) + c + t``; the Jacobian is analytic in the image,
``∂ŷ/∂t_k = −H(∂_k x_M)``, ``∂ŷ/∂ω_k = −H(((y − c) × ∇x_M)_k)`` (the μ-map's dependence is left
out of the Jacobian but kept in ŷ). The fit runs coarse to fine: detector bins summed 4×4 and
2×2 (counts stay Poisson), the image summed over 4³ and 2³ voxels, the μ-map averaged.

Alternation (``estimate_projection_motion``): the reference image is the motion-modelled OSEM
of all the data with the current motions (:func:`gcomreg.recon.osem.reconstruct_motion`), then the
motions are refitted, round after round, until a round changes them by less than ``tol_mm``
(the fixed-point residual ``|G(p) − p|``, rotations at 5 cm; ``ProjectionMotionResult.converged``)
or ``rounds`` rounds have run. Round 1 starts from the uncorrected OSEM (a blend of all poses)
and fits *every* segment to it, segment 0 included; the motions are then expressed relative to
segment 0 (``M_s M_0⁻¹``), so the blend's pose does not bias the others. The reference image
absorbs part of the motions' error every round, so plain alternation creeps towards the fixed
point (on a SimSET acquisition 2.65° → 3.48° → 4.01° → 4.87° → 5.01° for a 6° step); the rounds
are extrapolated by the secant rate of their residuals (:func:`gcomreg.fixedpoint.secant_step`).
The first rounds run on the detector binned 2×2 (and the image grid alike: eight times less work)
until they change the motions by less than 0.3 mm, then at the detector's own resolution.

After every round's fits, neighbouring segments whose poses the data do not tell apart are
merged (:meth:`_Stage.merge_segments`): the step between them must pass the detection's two
tests again, now with the full projection model instead of a sinusoid. This removes the
spurious steps that the sinusoid's leftover structure creates beside a large true step.

Detection (:func:`detect_steps`)
--------------------------------
Per view the centre of mass of the counts, transaxial ``u_c`` and axial ``v_c`` (mm), minus
that of the forward projection of the uncorrected reconstruction (the track a static object
gives, attenuation included). Without attenuation a static object's track is
``u_c = x cos θ − y sin θ``, ``v_c = z`` with ``(x, y, z)`` its centre of mass (the first
Helgason–Ludwig consistency condition), so a step gives each segment its own ``(x, y, z)``:
the difference is modelled per segment as ``(α cos θ + β sin θ, γ)`` plus smooth terms shared
by all segments (harmonics up to order 4, what the reconstruction's track leaves over).
Binary segmentation: the split that most reduces the weighted residual sum of squares is
accepted if the reduction ``Δχ²`` exceeds the Bonferroni-corrected χ²₃ quantile (``alpha``
over the candidate steps) **and** the track moves by more than ``min_step_mm`` (default 1 mm;
RMS over the two segments' views of the change in ``(u_c, v_c)``). Variances are Poisson,
scaled by the robust spread of the residuals' first differences, or by the current model's
residual when that is larger. The reported range of a
step is the set of positions whose ``Δχ²`` is within 3.84 (χ²₁, 95 %) of the best.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from gcomreg._helpers import Progress, progress_or_noop
from gcomreg.errors import InputError
from gcomreg.fixedpoint import LEVER_MM, motion_vector, secant_step
from gcomreg.geometry import AcquisitionGeometry, ProjectionData, time_steps
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import DEFAULT_OSEM, OsemSettings, reconstruct, reconstruct_motion
from gcomreg.resample import move_image
from gcomreg.schedule import MotionSchedule
from gcomreg.system.projector import SpectProjector
from gcomreg.volume import Volume, center_of_mass_mm

__all__ = [
    "REFERENCE_POSE",
    "ProjectionMotionResult",
    "RoundRecord",
    "SegmentFit",
    "StepDetection",
    "bin_projections",
    "coarse_geometry",
    "detect_steps",
    "estimate_projection_motion",
    "fit_segment_motion",
    "segments_from_schedule",
    "step_schedule",
]

#: ``mu_to_reference`` of a μ-map in the reference pose (:func:`fit_segment_motion`): the identity.
REFERENCE_POSE = RigidMotion.identity()

#: A fit stops when the update is below this (rad and mm).
_STEP_TOL = (2e-5, 2e-3)
#: ... or when the log-likelihood it predicts to gain is below this: a step of about a Cramér–Rao
#: SD, below the bumps that trilinear interpolation leaves in the objective (tens of units at 1M).
_MIN_GAIN = 0.5


# ---------------------------------------------------------------------- small pieces
def coarse_geometry(geometry: AcquisitionGeometry, factor: int) -> AcquisitionGeometry:
    """The geometry with ``factor × factor`` detector bins merged (``n_u``, ``n_v`` divisible)."""
    if factor == 1:
        return geometry
    if geometry.n_u % factor or geometry.n_v % factor:
        raise InputError(f"the detector ({geometry.n_u}×{geometry.n_v}) is not divisible by {factor}")
    return replace(
        geometry,
        n_u=geometry.n_u // factor,
        n_v=geometry.n_v // factor,
        bin_mm=geometry.bin_mm * factor,
    )


def bin_projections(counts: ArrayLike, factor: int) -> NDArray[np.float32]:
    """``(n, n_u, n_v)`` counts summed over ``factor × factor`` bins (still Poisson counts)."""
    y = np.asarray(counts, dtype=np.float32)
    if factor == 1:
        return y
    n, nu, nv = y.shape
    return y.reshape(n, nu // factor, factor, nv // factor, factor).sum(axis=(2, 4), dtype=np.float32)


def _bin_image(x: NDArray[np.float32], factor: int, *, mean: bool) -> NDArray[np.float32]:
    """Image summed (activity: projections keep their counts) or averaged (μ) over ``factor³``."""
    if factor == 1:
        return x
    a, b, c = (s // factor for s in x.shape)
    out = x.reshape(a, factor, b, factor, c, factor).sum(axis=(1, 3, 5), dtype=np.float32)
    if mean:
        out /= np.float32(factor**3)
    return out


def _levels(geometry: AcquisitionGeometry, *, min_size: int = 16) -> list[int]:
    """Coarse-to-fine factors (…, 4, 2, 1) whose grids keep at least ``min_size`` bins."""
    out = [1]
    f = 2
    while (
        geometry.n_u % f == 0
        and geometry.n_v % f == 0
        and geometry.n_u // f >= min_size
        and geometry.n_v // f >= min(min_size, geometry.n_v)
        and f <= 4
    ):
        out.insert(0, f)
        f *= 2
    return out


def _center_of_mass(image: NDArray[np.float32], affine: NDArray[np.float64]) -> NDArray[np.float64]:
    return center_of_mass_mm(Volume(image, affine), what="reference image")


def _log(m: RigidMotion, c: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(ω, t)``: rotation vector (rad) about ``c`` and the displacement of ``c`` (mm)."""
    return motion_vector(m, c, lever_mm=1.0)


#: Parameter vectors (ω rad, t mm) are compared with ω scaled by this (mm per rad: a 5 cm lever).
_SCALE = np.array([LEVER_MM] * 3 + [1.0] * 3)


def _delta(omega_rad: NDArray[np.float64], t_mm: NDArray[np.float64], c: NDArray[np.float64]) -> RigidMotion:
    return RigidMotion.from_rotation_vector(omega_rad, translation_mm=t_mm, center_mm=c)


# ---------------------------------------------------------------------- one segment
@dataclass(frozen=True)
class SegmentFit:
    """The motion of one segment (reference point → segment point, world mm) and its fit.

    ``sd`` are Cramér–Rao standard deviations at the solution (rotation vector about
    ``center_mm`` in deg, then translation in mm, x y z): the degrees of freedom the segment's
    arc leaves weak show up as large values. ``deviance`` is the Poisson deviance per view.
    """

    views: tuple[int, ...]
    motion: RigidMotion
    iterations: int
    deviance_per_view: float
    sd_rotation_deg: tuple[float, float, float]
    sd_translation_mm: tuple[float, float, float]
    seconds: float
    informative_bins: int = 0  # detector bins (at the finest level fitted) whose model holds a count or more

    @property
    def deviance(self) -> float:
        """The Poisson deviance of the segment's views at the solution (finest level fitted)."""
        return self.deviance_per_view * len(self.views)


class _Level:
    """One resolution level: binned data, coarse projector, image and μ-map for a segment."""

    def __init__(
        self,
        geometry: AcquisitionGeometry,
        counts: NDArray[np.float32],
        views: NDArray[np.int64],
        image: NDArray[np.float32],
        mu_map_cm: NDArray[np.float32] | None,
        factor: int,
        *,
        resolution_model: bool,
        threads: int | None,
        projector: SpectProjector | None = None,
    ) -> None:
        self.geometry = coarse_geometry(geometry, factor)
        self.views = views
        self.y = bin_projections(counts, factor)
        self.x = _bin_image(image, factor, mean=False)
        self.mu_map_cm = None if mu_map_cm is None else _bin_image(mu_map_cm, factor, mean=True)
        self.affine = self.geometry.image_affine()
        self.base = (
            projector
            if projector is not None
            else SpectProjector(self.geometry, resolution_model=resolution_model, threads=threads)
        )
        self.floor = np.float32(1e-3 * max(float(self.y.max()), 1e-12))
        self.total = float(self.y.sum(dtype=np.float64))

    def projector(self, mu_motion: RigidMotion) -> SpectProjector:
        """The coarse projector with the μ-map moved by ``mu_motion`` (its factors made on use)."""
        mu_m = None if self.mu_map_cm is None else move_image(self.mu_map_cm, affine=self.affine, motion=mu_motion)
        return self.base.with_mu_map(mu_m)

    def model(self, motion: RigidMotion, projector: SpectProjector) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """ŷ (scaled to the segment's counts) and the moved image (scaled alike) for ``projector``."""
        xm = move_image(self.x, affine=self.affine, motion=motion)
        yhat = projector.forward(xm, views=self.views)
        # The scale is profiled out (Poisson ML: Σŷ = Σy), so the image may be in any unit.
        tot = float(yhat.sum(dtype=np.float64))
        k = np.float32(self.total / tot) if tot > 0 else np.float32(1.0)
        return yhat * k, xm * k

    def nll(self, yhat: NDArray[np.float32]) -> float:
        yh = np.maximum(yhat, self.floor).astype(np.float64)
        return float(np.sum(yh - self.y * np.log(yh)))


def _jacobian(
    level: _Level,
    xm: NDArray[np.float32],
    p: SpectProjector,
    c: NDArray[np.float64],
    yhat: NDArray[np.float32],
) -> NDArray[np.float64]:
    """``(n_meas, 6)``: derivatives of ŷ by (ω_x, ω_y, ω_z) rad about ``c`` and (t_x, t_y, t_z) mm."""
    a = level.affine
    grad_vox = np.gradient(xm.astype(np.float64))
    inv = np.linalg.inv(a[:3, :3])
    g = [inv[0, i] * grad_vox[0] + inv[1, i] * grad_vox[1] + inv[2, i] * grad_vox[2] for i in range(3)]  # world ∂/∂x_i
    ijk = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in xm.shape), indexing="ij")
    r = [a[i, 0] * ijk[0] + a[i, 1] * ijk[1] + a[i, 2] * ijk[2] + a[i, 3] - c[i] for i in range(3)]
    cross = [r[1] * g[2] - r[2] * g[1], r[2] * g[0] - r[0] * g[2], r[0] * g[1] - r[1] * g[0]]
    cols = [*cross, *g]
    jac = np.stack(
        [-p.forward(np.asarray(col, dtype=np.float32), views=level.views).ravel() for col in cols], axis=1
    ).astype(np.float64)
    # With the scale profiled out (ŷ ← ŷ·Σy/Σŷ), each column loses its share of the total.
    y64 = yhat.ravel().astype(np.float64)
    tot = y64.sum()
    if tot > 0:
        jac -= y64[:, None] * (jac.sum(axis=0) / tot)[None, :]
    return jac


def _fit_level(
    level: _Level,
    motion: RigidMotion,
    *,
    mu_to_reference: RigidMotion | None,
    center: NDArray[np.float64],
    max_iterations: int,
    fresh_jacobian: bool = True,
    mu_tolerance_mm: float = 0.0,
) -> tuple[RigidMotion, int, NDArray[np.float32], NDArray[np.float64]]:
    """Levenberg–Marquardt on one level; returns motion, iterations, the final ŷ and the Fisher matrix.

    The μ-map moves by ``M·mu_to_reference`` (``mu_to_reference=None``: it stays where it is). With
    ``fresh_jacobian`` False the Jacobian of the first iterate is kept (a chord method: one
    projection per iteration instead of seven). ``mu_tolerance_mm``: the μ-map (and its
    attenuation factors) is moved again only when the motion has moved a point 5 cm from the
    centre by more than this since it was last moved (0: for every candidate), and once the
    iterations have converged with a μ-map left behind, it is moved into place and they go on.
    The iterations stop when the predicted gain of the log-likelihood falls below ``_MIN_GAIN``
    (a step of about one Cramér–Rao SD), or when no damped step improves it."""

    def mu_motion(m: RigidMotion) -> RigidMotion:
        return RigidMotion.identity() if mu_to_reference is None else m @ mu_to_reference

    def moved_mm(a: RigidMotion, b: RigidMotion) -> float:
        d = _log(a @ b.inverse(), center) * _SCALE
        return float(max(np.linalg.norm(d[:3]), np.linalg.norm(d[3:])))

    mu_at = motion
    refreshes = 0
    p = level.projector(mu_motion(motion))
    yhat, xm = level.model(motion, p)
    f = level.nll(yhat)
    lam = 1e-3
    fisher = np.zeros((6, 6))
    done = 0
    jac = None
    for it in range(1, max_iterations + 1):
        done = it
        if jac is None or fresh_jacobian:
            jac = _jacobian(level, xm, p, center, yhat)
        w = 1.0 / np.maximum(yhat.ravel(), level.floor).astype(np.float64)
        res = (level.y.ravel() - yhat.ravel()).astype(np.float64)
        fisher = jac.T @ (jac * w[:, None])
        grad = jac.T @ (w * res)
        d = np.diag(fisher).copy()
        d[d <= 0] = 1.0
        accepted = False
        converged = False
        scale = 1.0  # < 1 after a rejected step: the minimum of the quadratic along it
        for _ in range(4):
            try:
                step = scale * np.linalg.solve(fisher + lam * np.diag(d), grad)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            if 0.5 * float(step @ grad) < _MIN_GAIN:  # the predicted gain: nothing left to find
                converged = True
                break
            cand = _delta(step[:3], step[3:], center) @ motion
            p2 = p
            if mu_tolerance_mm <= 0 or moved_mm(cand, mu_at) > mu_tolerance_mm:
                p2 = level.projector(mu_motion(cand))
            y2, x2 = level.model(cand, p2)
            f2 = level.nll(y2)
            if f2 <= f:
                if p2 is not p:
                    mu_at = cand
                motion, yhat, xm, p, f = cand, y2, x2, p2, f2
                lam = max(lam / (3.0 if scale == 1.0 else 1.0), 1e-7)
                accepted = True
                break
            # f(a) ≈ f − a g + a² c along the step, with f(1) = f2: its minimum, once; then damp more
            g_lin = float(step @ grad)
            if scale == 1.0:
                scale = float(np.clip(0.5 * g_lin / (f2 - f + g_lin), 0.1, 0.7))
            else:
                scale = 1.0
                lam *= 8.0
        small = np.linalg.norm(step[:3]) < _STEP_TOL[0] and np.linalg.norm(step[3:]) < _STEP_TOL[1]
        if converged or not accepted or small:
            if mu_to_reference is None or refreshes >= 2 or moved_mm(motion, mu_at) < 0.1 * mu_tolerance_mm:
                break
            refreshes += 1
            # converged with the μ-map where it was: move it into place and go on from there
            mu_at = motion
            p = level.projector(mu_motion(motion))
            yhat, xm = level.model(motion, p)
            f = level.nll(yhat)
    return motion, done, yhat, fisher


def fit_segment_motion(
    counts: ArrayLike,
    geometry: AcquisitionGeometry,
    reference_image: ArrayLike,
    *,
    views: Sequence[int] | NDArray[np.integer],
    mu_map_cm: ArrayLike | None,
    initial: RigidMotion | None = None,
    mu_to_reference: RigidMotion | None = REFERENCE_POSE,
    center_mm: ArrayLike | None = None,
    levels: Sequence[int] | None = None,
    max_iterations: Sequence[int] | int | None = None,
    resolution_model: bool = True,
    threads: int | None = None,
    projectors: dict[int, SpectProjector] | None = None,
    mu_tolerance_mm: float = 0.0,
    fresh_jacobian: bool | None = None,
) -> SegmentFit:
    """The rigid motion that best explains ``counts[views]`` (Poisson ML, coarse to fine).

    ``counts``: all the acquisition's photopeak counts ``(n_views, n_u, n_v)``;
    ``reference_image``: the object in the reference pose on ``geometry.image_affine()``'s grid;
    ``mu_map_cm``: the μ-map, cm⁻¹, in the pose ``mu_to_reference⁻¹`` relative to the reference
    (default :data:`REFERENCE_POSE`, the identity: the μ-map is in the reference pose) — the model
    moves it by ``M·mu_to_reference`` for the segment's motion ``M`` (not at all with
    ``mu_to_reference=None``: a μ-map already in the segment's pose). ``initial`` is the
    starting motion (default identity), ``center_mm`` the rotation centre of the update
    (default the image's centre of mass). ``levels``: bin factors coarse → fine (default down to
    16 bins, e.g. 4, 2, 1 at 64); ``max_iterations`` per level. ``projectors`` caches
    μ-free projectors per factor (made on first use). ``mu_tolerance_mm``: on the finest
    level, how far (mm, at 5 cm from the centre) a candidate may move before the μ-map is moved
    again (0: for every candidate).
    """
    t0 = time.perf_counter()
    y = np.asarray(counts, dtype=np.float32)
    x = np.asarray(reference_image, dtype=np.float32)
    if x.shape != geometry.image_shape:
        raise InputError(f"the reference image has shape {x.shape}, expected {geometry.image_shape}")
    idx = np.asarray(views, dtype=np.int64).reshape(-1)
    if idx.size == 0:
        raise InputError("a segment needs at least one view")
    mu = None if mu_map_cm is None else np.asarray(mu_map_cm, dtype=np.float32)
    affine = geometry.image_affine()
    c = _center_of_mass(x, affine) if center_mm is None else np.asarray(center_mm, dtype=np.float64)
    lv = list(levels) if levels is not None else _levels(geometry)
    if max_iterations is None:  # most iterations where they are cheap
        iters = [10] * (len(lv) - 1) + [20]
    elif isinstance(max_iterations, int):
        iters = [max_iterations] * len(lv)
    else:
        iters = list(max_iterations)
    motion = initial or RigidMotion.identity()
    total_it = 0
    fisher = np.eye(6)
    level = None
    yh_level = np.zeros(0, np.float32)
    for factor, n_it in zip(lv, iters, strict=True):
        cache = projectors if projectors is not None else {}
        level = _Level(
            geometry,
            y[idx],
            idx,
            x,
            mu,
            factor,
            resolution_model=resolution_model,
            threads=threads,
            projector=cache.get(factor),
        )
        cache[factor] = level.base
        motion, n, yh_level, fisher = _fit_level(
            level,
            motion,
            mu_to_reference=mu_to_reference,
            center=c,
            max_iterations=n_it,
            fresh_jacobian=(factor != 1 or len(lv) == 1) if fresh_jacobian is None else fresh_jacobian,
            mu_tolerance_mm=mu_tolerance_mm if factor == 1 else 0.0,
        )
        total_it += n
    assert level is not None
    try:
        cov = np.linalg.inv(fisher)
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(6, np.inf)
    yy = level.y.astype(np.float64)
    yh = np.maximum(yh_level, level.floor).astype(np.float64)
    dev = 2.0 * float(np.sum(yh - yy + np.where(yy > 0, yy * np.log(np.where(yy > 0, yy, 1.0) / yh), 0.0)))
    return SegmentFit(
        views=tuple(int(v) for v in idx),
        motion=motion,
        iterations=total_it,
        deviance_per_view=dev / idx.size,
        sd_rotation_deg=tuple(float(v) for v in np.rad2deg(sd[:3])),  # type: ignore[arg-type]
        sd_translation_mm=tuple(float(v) for v in sd[3:]),  # type: ignore[arg-type]
        seconds=time.perf_counter() - t0,
        informative_bins=int(np.count_nonzero(yh >= 1.0)),
    )


# ---------------------------------------------------------------------- detection
@dataclass(frozen=True)
class StepDetection:
    """Steps found in the projections' centres of mass (time steps, i.e. views per head).

    ``step_at``: first time step of each new segment; ``ranges``: the 95 % range of each step
    (inclusive); ``chi2``: each accepted split's ``Δχ²`` (3 degrees of freedom) and
    ``threshold`` the Bonferroni-corrected quantile it had to exceed; ``shift_mm``: the change
    of the centre-of-mass track each step implies (RMS over the two segments' views);
    ``labels``: the segment of every view.
    ``com_difference_mm``: ``(n_views, 2)`` measured centres (u, v) minus the fitted track;
    ``noise_inflation``: the factor applied to the Poisson variances at the last test.
    """

    step_at: tuple[int, ...]
    ranges: tuple[tuple[int, int], ...]
    chi2: tuple[float, ...]
    shift_mm: tuple[float, ...]
    threshold: float
    labels: NDArray[np.int64] = field(repr=False)
    com_difference_mm: NDArray[np.float64] = field(repr=False)
    noise_inflation: float = 1.0

    @property
    def n_segments(self) -> int:
        return len(self.step_at) + 1


def _centres(y: NDArray[np.float32], bin_mm: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per view: centres (u, v) in mm and their Poisson variances (mm²)."""
    y64 = y.astype(np.float64)
    n_u, n_v = y.shape[1:]
    u = (np.arange(n_u) - (n_u - 1) / 2.0) * bin_mm
    v = (np.arange(n_v) - (n_v - 1) / 2.0) * bin_mm
    tot = y64.sum(axis=(1, 2))
    tot = np.where(tot > 0, tot, 1.0)
    pu = y64.sum(axis=2)
    pv = y64.sum(axis=1)
    cu = pu @ u / tot
    cv = pv @ v / tot
    var_u = (pu * (u[None, :] - cu[:, None]) ** 2).sum(axis=1) / tot**2
    var_v = (pv * (v[None, :] - cv[:, None]) ** 2).sum(axis=1) / tot**2
    return np.stack([cu, cv], axis=1), np.stack([var_u, var_v], axis=1)


def _design(theta: NDArray[np.float64], labels: NDArray[np.int64], n_seg: int, harmonics: int) -> NDArray[np.float64]:
    """Rows: transaxial centres (first n) then axial centres (next n); columns: per segment
    (cos θ, sin θ | 0), (0 | 1), then the shared smooth terms of attenuation and blur:
    transaxial 1, cos kθ, sin kθ (k = 2 … harmonics); axial cos kθ, sin kθ (k = 1 … harmonics − 1)."""
    n = theta.size
    z = np.zeros(n)
    cols: list[NDArray[np.float64]] = []
    for s in range(n_seg):
        m = (labels == s).astype(np.float64)
        cols += [np.concatenate([np.cos(theta) * m, z]), np.concatenate([np.sin(theta) * m, z]), np.concatenate([z, m])]
    cols.append(np.concatenate([np.ones(n), z]))
    for k in range(2, harmonics + 1):
        cols += [np.concatenate([np.cos(k * theta), z]), np.concatenate([np.sin(k * theta), z])]
    for k in range(1, harmonics):
        cols += [np.concatenate([z, np.cos(k * theta)]), np.concatenate([z, np.sin(k * theta)])]
    return np.stack(cols, axis=1)


def _wls(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    p = np.asarray(np.linalg.lstsq(a, b, rcond=1e-10)[0], dtype=np.float64)
    r = b - a @ p
    return float(r @ r), p


def detect_steps(
    counts: ArrayLike,
    geometry: AcquisitionGeometry,
    *,
    static_model: ArrayLike | None = None,
    min_segment_steps: int = 3,
    max_steps: int = 4,
    alpha: float = 1e-3,
    min_step_mm: float = 1.0,
    harmonics: int = 4,
) -> StepDetection:
    """Steps of patient motion in ``counts`` (``(n_views, n_u, n_v)`` photopeak counts).

    Per view the centres of mass ``(u_c, v_c)`` (mm), minus those of ``static_model`` (the
    forward projection of a reconstruction of all the data; without it the raw centres, which
    attenuation bends far from a sinusoid). The track is modelled per segment as
    ``(α cos θ + β sin θ, γ)`` (Helgason–Ludwig order 1: the centre of mass ``(α, −β, γ)``)
    plus harmonics shared by all segments up to ``harmonics``. Binary
    segmentation accepts a split when its weighted ``Δχ²`` (3 degrees of freedom, the
    variance scaled by the larger of the first-difference and the current residual estimates)
    exceeds the Bonferroni-corrected ``χ²₃`` quantile at ``alpha`` **and** the track moves by more
    than ``min_step_mm`` (RMS over the two segments' views of the change in ``(u_c, v_c)``).
    ``min_segment_steps``: shortest segment (time steps);
    ``max_steps``: most steps reported.
    """
    y = np.asarray(counts, dtype=np.float32)
    if y.ndim != 3 or y.shape[0] != geometry.n_views:
        raise InputError(f"the counts must be ({geometry.n_views}, n_u, n_v), got {y.shape}")
    steps = time_steps(geometry)
    n = int(steps.max()) + 1
    theta = np.deg2rad(np.asarray(geometry.angles_deg))
    cy, var_y = _centres(y, geometry.bin_mm)
    if static_model is not None:
        cm, _ = _centres(np.asarray(static_model, dtype=np.float32), geometry.bin_mm)
        cy = cy - cm
    var = np.maximum(var_y, (1e-3 * geometry.bin_mm) ** 2)
    w = 1.0 / np.sqrt(np.concatenate([var[:, 0], var[:, 1]]))
    b = np.concatenate([cy[:, 0], cy[:, 1]]) * w
    threshold = float(stats.chi2.isf(alpha / max(1, n - 1), 3))

    def fit(ks: list[int]) -> tuple[float, NDArray[np.float64], int]:
        lab = np.searchsorted(np.asarray(ks, dtype=np.int64), steps, side="right")
        a = _design(theta, lab, len(ks) + 1, harmonics) * w[:, None]
        rss, p = _wls(a, b)
        return rss, p, a.shape[1]

    # Noise beyond Poisson: the robust spread of the first differences (along time) of the
    # weighted residuals of the static track; a step is one outlier among the differences.
    _, p_static, _ = fit([])
    res = b - (_design(theta, np.zeros(theta.size, np.int64), 1, harmonics) * w[:, None]) @ p_static
    res = res.reshape(2, -1).T
    order = np.argsort(steps * 16 + np.asarray(geometry.head), kind="stable")
    dd = np.diff(res[order], axis=0) / np.sqrt(2.0)
    phi_diff = 1.0
    if dd.shape[0] >= 4:
        mad = np.median(np.abs(dd - np.median(dd, axis=0)), axis=0) * 1.4826
        phi_diff = float(max(1.0, float(np.max(mad)) ** 2))
    ks: list[int] = []
    found: dict[int, tuple[float, float, tuple[int, int]]] = {}
    phi = phi_diff
    while len(ks) < max_steps:
        rss0, _, q0 = fit(ks)
        phi = max(phi_diff, rss0 / max(1, b.size - q0)) if ks else phi_diff
        bounds = [0, *ks, n]
        best: tuple[float, int, float, tuple[int, int]] | None = None
        for lo, hi in itertools.pairwise(bounds):
            cands = np.arange(lo + min_segment_steps, hi - min_segment_steps + 1)
            if cands.size == 0:
                continue
            gains = np.empty(cands.size)
            shifts = np.empty(cands.size)
            seg = bounds.index(lo)
            for i, k in enumerate(cands):
                rss1, p1, _ = fit(sorted([*ks, int(k)]))
                gains[i] = (rss0 - rss1) / phi
                # the new segment is seg + 1: the change of the track it implies, RMS over the views of
                # the two segments (what the data see; a short arc cannot pin a 3-D centre on its own)
                dp = p1[3 * (seg + 1) : 3 * (seg + 2)] - p1[3 * seg : 3 * (seg + 1)]
                near_views = (steps >= lo) & (steps < hi)
                du = dp[0] * np.cos(theta[near_views]) + dp[1] * np.sin(theta[near_views])
                shifts[i] = float(np.sqrt(np.mean(du**2) + dp[2] ** 2))
            i = int(np.argmax(gains))
            if gains[i] > threshold and shifts[i] > min_step_mm and (best is None or gains[i] > best[0]):
                near = cands[gains >= gains[i] - 3.84]
                best = (float(gains[i]), int(cands[i]), float(shifts[i]), (int(near.min()), int(near.max())))
        if best is None:
            break
        found[best[1]] = (best[0], best[2], best[3])
        ks = sorted([*ks, best[1]])
    labels = np.searchsorted(np.asarray(ks, dtype=np.int64), steps, side="right").astype(np.int64)
    _, p_final, _ = fit(ks)
    track = _design(theta, labels, len(ks) + 1, harmonics) @ p_final
    resid = cy - np.stack([track[: theta.size], track[theta.size :]], axis=1)
    return StepDetection(
        step_at=tuple(ks),
        ranges=tuple(found[k][2] for k in ks),
        chi2=tuple(found[k][0] for k in ks),
        shift_mm=tuple(found[k][1] for k in ks),
        threshold=threshold,
        labels=labels,
        com_difference_mm=resid,
        noise_inflation=phi,
    )


# ---------------------------------------------------------------------- schedules
def segments_from_schedule(schedule: MotionSchedule, geometry: AcquisitionGeometry) -> NDArray[np.int64]:
    """The state of every view of a 0/1 schedule; clear errors when it does not fit the data."""
    from gcomreg.schedule import view_states

    if schedule.n_views != geometry.n_views:
        raise InputError(f"the schedule has {schedule.n_views} views but the projections have {geometry.n_views}")
    labels = view_states(schedule)
    empty = [s for s in range(schedule.n_states) if not np.any(labels == s)]
    if empty:
        raise InputError(
            f"state(s) {', '.join(str(s) for s in empty)} of the schedule have no views; "
            "every state needs at least one view to be estimated"
        )
    if labels[0] != 0:
        raise InputError("the first view must be in state 0 (the reference segment)")
    return labels


def step_schedule(
    labels: NDArray[np.integer],
    motions: Sequence[RigidMotion],
    *,
    names: Sequence[str] = (),
    metadata: dict[str, object] | None = None,
) -> MotionSchedule:
    """A 0/1 schedule from per-view state labels and the states' motions."""
    lab = np.asarray(labels, dtype=np.int64)
    w = np.zeros((lab.size, len(motions)))
    w[np.arange(lab.size), lab] = 1.0
    return MotionSchedule(
        states=tuple(motions),
        weights=w,
        names=tuple(names) or tuple(f"state{s}" for s in range(len(motions))),
        metadata=dict(metadata or {}),
    )


# ---------------------------------------------------------------------- alternation
@dataclass(frozen=True)
class RoundRecord:
    """One round: the motions after it (state 0 the identity), its timing (s) and
    ``residual_mm``, the fixed-point residual ``|G(p) − p|`` (the fit's change of the motions
    the reference was made with, mm, rotations at 5 cm; NaN in a first round from the
    uncorrected image). The last round's motions are those of the round with the smallest
    residual."""

    round: int
    motions: tuple[RigidMotion, ...]
    fits: tuple[SegmentFit, ...]
    seconds_reference: float
    seconds_fit: float
    residual_mm: float = float("nan")
    binning: int = 1  # detector bins merged (binning × binning) in this round; the image alike
    merged: tuple[int, ...] = ()  # segments merged into their predecessor after this round's fits


@dataclass(frozen=True)
class ProjectionMotionResult:
    """Motions of every state (``motions[0]`` the identity; reference → state, world mm),
    the schedule (timing and these motions), the last reference image (reference pose,
    unfiltered OSEM), the detection (``None`` when the segments were given), the rounds and
    ``center_mm``, the reference image's centre of mass about which rotations are described."""

    motions: tuple[RigidMotion, ...]
    schedule: MotionSchedule
    reference_image: NDArray[np.float32] = field(repr=False)
    detection: StepDetection | None
    rounds: tuple[RoundRecord, ...]
    center_mm: tuple[float, float, float]
    fits: tuple[SegmentFit, ...]
    seconds: float
    converged: bool = False  # the last round, at full resolution, changed the motions by less than tol_mm


def estimate_projection_motion(
    data: ProjectionData,
    *,
    mu_map_cm: ArrayLike | None,
    labels: NDArray[np.integer] | None = None,
    reference_image: ArrayLike | None = None,
    rounds: int = 6,
    osem: OsemSettings = DEFAULT_OSEM,
    min_step_mm: float = 1.0,
    min_segment_steps: int = 3,
    max_iterations: int | None = None,
    accelerate: bool = True,
    mu_tolerance_mm: float = 0.5,
    tol_mm: float = 0.05,
    coarse_rounds: bool = True,
    names: Sequence[str] = (),
    progress: Progress | None = None,
    log: Callable[[str], None] | None = None,
    threads: int | None = None,
) -> ProjectionMotionResult:
    """Step motion inside one acquisition: segments (given ``labels`` per view, or detected)
    and each segment's rigid motion, alternating with the motion-modelled reconstruction.

    ``mu_map_cm``: μ-map in the reference (first segment's) pose, cm⁻¹, or ``None`` (no
    attenuation). ``reference_image``: the starting reference image (reference pose); default
    the uncorrected OSEM. ``rounds``: fits after the start (each but the first preceded by a
    recon-mc); ``osem``: the OSEM of the reference images (its ``resolution_model`` is the fit's
    projector's too). ``log`` receives one line per round.
    """
    t0 = time.perf_counter()
    report = progress_or_noop(progress)
    say = log or (lambda s: None)
    if rounds < 1:
        raise InputError(f"need at least one round, got {rounds}")
    g = data.geometry
    y = np.asarray(data.photopeak, dtype=np.float32)
    if float(y.sum()) <= 0:
        raise InputError("the projections hold no counts")
    mu = None if mu_map_cm is None else np.asarray(mu_map_cm, dtype=np.float32)
    affine = g.image_affine()
    resolution_model = osem.resolution_model
    rec_kw = dict(mu_map_cm=mu, osem=osem, threads=threads)
    ts = time.perf_counter()
    uncorrected = reconstruct(data, **rec_kw).image  # type: ignore[arg-type]
    detection = None
    if labels is None:
        static = SpectProjector(g, mu_map_cm=mu, resolution_model=resolution_model, threads=threads).forward(
            uncorrected
        )
        detection = detect_steps(
            y, g, static_model=static, min_step_mm=min_step_mm, min_segment_steps=min_segment_steps
        )
        lab = detection.labels
        if detection.step_at:
            say(
                "detected step(s) at time step "
                + ", ".join(
                    f"{k} (95% range {r[0]}-{r[1]}, Δχ² {c:.0f} > {detection.threshold:.0f}, {s:.1f} mm)"
                    for k, r, c, s in zip(
                        detection.step_at, detection.ranges, detection.chi2, detection.shift_mm, strict=True
                    )
                )
            )
        else:
            say(f"no step detected (threshold Δχ² {detection.threshold:.0f}, {min_step_mm:g} mm): no motion")
    else:
        lab = np.asarray(labels, dtype=np.int64)
        if lab.shape != (g.n_views,):
            raise InputError(f"need one state label per view ({g.n_views}), got shape {lab.shape}")
    n_states = int(lab.max()) + 1
    state_names = tuple(names) if len(names) == n_states else tuple(f"state{s}" for s in range(n_states))
    meta: dict[str, object] = {"source": "gcomreg estimate-projections"}
    if detection is not None:
        meta["detected_step_at_views"] = list(detection.step_at)
    if n_states == 1:
        sched = step_schedule(lab, [RigidMotion.identity()], names=state_names, metadata=meta)
        x0 = uncorrected if reference_image is None else np.asarray(reference_image, np.float32)
        return ProjectionMotionResult(
            motions=(RigidMotion.identity(),),
            schedule=sched,
            reference_image=x0,
            detection=detection,
            rounds=(),
            center_mm=tuple(float(v) for v in _center_of_mass(x0, affine)),  # type: ignore[arg-type]
            fits=(),
            seconds=time.perf_counter() - t0,
        )
    start_given = reference_image is not None
    x = np.asarray(reference_image, dtype=np.float32) if start_given else uncorrected
    if x.shape != g.image_shape:
        raise InputError(f"the reference image has shape {x.shape}, expected {g.image_shape}")
    center = _center_of_mass(x, affine)
    t_ref = time.perf_counter() - ts
    fine = _Stage(data, y, mu, 1, rec_kw, resolution_model=resolution_model, threads=threads)
    factor = _COARSE if (coarse_rounds and rounds >= 4 and not start_given and fine.can_bin(_COARSE)) else 1
    stage = fine if factor == 1 else fine.binned(factor)
    if factor > 1:  # the coarse rounds start from the uncorrected image at their resolution
        x = _bin_image(x, factor, mean=False)
    motions: list[RigidMotion] = [RigidMotion.identity()] * n_states
    records: list[RoundRecord] = []
    fits: list[SegmentFit] = []
    history_p: list[NDArray[np.float64]] = []
    history_g: list[NDArray[np.float64]] = []
    best: tuple[float, list[RigidMotion], int] = (float("inf"), [], 1)
    vec = np.zeros(6 * (n_states - 1))
    fresh = True  # the next fit starts from the uncorrected image (a blend of all poses)
    fine_rounds = 0
    total = rounds + (_COARSE_ROUNDS if factor > 1 else 0)
    for r in range(total):
        if stage.factor == 1:
            fine_rounds += 1
        if r > 0 and not fresh:
            ts = time.perf_counter()
            # Trilinear, as the fit moves images: both steps then climb one joint likelihood.
            x = stage.reference(lab, motions)
            t_ref = time.perf_counter() - ts
        tf = time.perf_counter()
        n_it: Sequence[int] | int | None = max_iterations
        if n_it is None:
            n_it = [10] * (len(_levels(stage.geometry)) - 1) + [20] if fresh else 20
        raw = stage.fit_all(
            lab,
            x,
            motions,
            center=center,
            first=fresh,
            max_iterations=n_it,
            mu_tolerance_mm=mu_tolerance_mm,
        )
        merged: tuple[int, ...] = ()
        # Merges are tested at the detector's own resolution, once the reference was reconstructed
        # with the current motions: the first fits, against the uncorrected image (a blend of every
        # pose), draw the segments' poses towards each other, and binned rows blur a step of one
        # row, so a small true step beside a large one would merge away (SimSET: 3°/3.3 mm beside 9°).
        if detection is not None and n_states > 1 and not fresh and stage.factor == 1:
            lab, raw, merged = stage.merge_segments(lab, x, raw, detection=detection, min_step_mm=min_step_mm)
            if merged:
                n_states = int(lab.max()) + 1
                state_names = tuple(f"state{s}" for s in range(n_states))
                history_p.clear()
                history_g.clear()
                best = (float("inf"), [], 1)
        m0_inv = raw[0].motion.inverse()
        fits = [replace(f, motion=f.motion @ m0_inv) for f in raw[1:]]
        report("fit", (r + 0.5) / rounds)
        fitted = np.concatenate([_log(f.motion, center) * _SCALE for f in fits]) if fits else np.zeros(0)
        residual = float("nan")
        if (fresh and not start_given) or merged:
            vec = fitted  # the start of the fixed-point iteration p ← G(p)
        else:
            # |G(p) − p| (mm; rotations at 5 cm): how far the fit moved from the motions the
            # reference was reconstructed with
            residual = float(np.linalg.norm(fitted - vec))
            if residual < best[0] and stage.factor == 1:
                best = (residual, [RigidMotion.identity(), *(f.motion for f in fits)], stage.factor)
            history_p.append(vec)
            history_g.append(fitted)
            vec = secant_step(history_p, history_g) if accelerate else fitted
        fresh = False
        motions = [RigidMotion.identity()]
        for s in range(1, n_states):
            v = vec[6 * (s - 1) : 6 * s] / _SCALE
            motions.append(_delta(v[:3], v[3:], center))
        converged = np.isfinite(residual) and residual < (tol_mm if stage.factor == 1 else _COARSE_TOL_MM)
        rec = RoundRecord(
            round=r + 1,
            motions=tuple(motions),
            fits=tuple(fits),
            seconds_reference=t_ref,
            seconds_fit=time.perf_counter() - tf,
            residual_mm=residual,
            binning=stage.factor,
            merged=merged,
        )
        records.append(rec)
        if merged:
            say(
                f"round {r + 1}: merged segment(s) {', '.join(map(str, merged))} into the one before "
                "(one pose explains both)"
            )
        say(
            f"round {r + 1}{_stage_note(stage.factor, fine_rounds, rounds)}: "
            + "; ".join(
                f"state {s}: {m.rotation_angle_deg:.2f}°, {np.linalg.norm(m.translation_mm(center)):.2f} mm"
                for s, m in enumerate(motions)
                if s > 0
            )
            + (f"; change {residual:.3f} mm" if np.isfinite(residual) else "")
            + f" (reference {t_ref:.1f} s, fit {rec.seconds_fit:.1f} s)"
        )
        report("rounds", min(1.0, fine_rounds / rounds))
        coarse_done = stage.factor > 1 and (converged or r + 1 >= _COARSE_ROUNDS)
        if stage.factor == 1 and (converged or fine_rounds >= rounds):
            break
        if coarse_done:
            # on to the detector's own resolution, from the coarse rounds' motions (the next
            # round's reference is recon-mc at that resolution)
            stage = fine
            history_p.clear()
            history_g.clear()
    if best[1] and len(best[1]) == n_states:
        # the answer: the fit of the most self-consistent round (smallest |G(p) − p|), not an
        # extrapolation no reference image has been reconstructed with
        motions = best[1]
    elif fits:
        motions = [RigidMotion.identity(), *(f.motion for f in fits)]
    sched = step_schedule(lab, motions, names=state_names, metadata=meta)
    return ProjectionMotionResult(
        motions=tuple(motions),
        schedule=sched,
        reference_image=x,
        detection=detection,
        rounds=tuple(records),
        center_mm=(float(center[0]), float(center[1]), float(center[2])),
        fits=tuple(fits),
        seconds=time.perf_counter() - t0,
        converged=bool(records and records[-1].binning == 1 and records[-1].residual_mm < tol_mm),
    )


#: The coarse rounds merge this many detector bins per axis (and image voxels alike) ...
_COARSE = 2
#: ... and hand over to the full resolution once a round changes the motions by less than this
#: (mm; rotations at 5 cm), or after this many rounds.
_COARSE_TOL_MM = 0.3
_COARSE_ROUNDS = 8
#: Shared smooth terms of the step tests (detection and merges): harmonics up to this order.
_HARMONICS = 4
#: Rounds after the first fit by the chord method (one Jacobian per fit).
_CHORD = True


def _stage_note(factor: int, fine_rounds: int, rounds: int) -> str:
    return f" (detector binned {factor}x{factor})" if factor > 1 else f" ({fine_rounds}/{rounds} at full resolution)"


class _Stage:
    """The alternation at one resolution: the data (detector bins merged ``factor × factor``),
    the μ-map and image grid alike, the projectors (cached), recon-mc and the segment fits."""

    def __init__(
        self,
        data: ProjectionData,
        counts: NDArray[np.float32],
        mu_map_cm: NDArray[np.float32] | None,
        factor: int,
        rec_kw: dict[str, Any],
        *,
        resolution_model: bool,
        threads: int | None,
    ) -> None:
        self.data = data
        self.geometry = data.geometry
        self.y = counts
        self.mu = mu_map_cm
        self.factor = factor
        self.rec_kw = {**rec_kw, "mu_map_cm": mu_map_cm}
        self.resolution_model = resolution_model
        self.threads = threads
        self.cache: dict[int, SpectProjector] = {}

    def can_bin(self, factor: int) -> bool:
        g = self.geometry
        return g.n_u % factor == 0 and g.n_v % factor == 0 and g.n_u // factor >= 32 and g.n_v // factor >= 8

    def binned(self, factor: int) -> _Stage:
        g = coarse_geometry(self.geometry, factor)
        y = bin_projections(self.y, factor)
        data = ProjectionData(g.with_windows(g.windows[:1]), {"photopeak": y}, {})
        mu = None if self.mu is None else _bin_image(self.mu, factor, mean=True)
        kw = {k: v for k, v in self.rec_kw.items() if k != "mu_map_cm"}
        return _Stage(data, y, mu, factor, kw, resolution_model=self.resolution_model, threads=self.threads)

    def reference(self, labels: NDArray[np.int64], motions: Sequence[RigidMotion]) -> NDArray[np.float32]:
        """recon-mc of all the data with the motions (trilinear, as the fit moves images)."""
        return reconstruct_motion(self.data, step_schedule(labels, motions), interp="linear", **self.rec_kw).image

    def fit(
        self,
        views: NDArray[np.int64],
        x: NDArray[np.float32],
        *,
        initial: RigidMotion | None,
        mu_to_reference: RigidMotion | None,
        center: NDArray[np.float64],
        first: bool,
        max_iterations: Sequence[int] | int,
        mu_tolerance_mm: float,
    ) -> SegmentFit:
        return fit_segment_motion(
            self.y,
            self.geometry,
            x,
            views=views,
            mu_map_cm=self.mu,
            mu_to_reference=mu_to_reference,
            initial=initial,
            levels=None if first else [1],
            max_iterations=max_iterations,
            resolution_model=self.resolution_model,
            threads=self.threads,
            projectors=self.cache,
            mu_tolerance_mm=mu_tolerance_mm,
            center_mm=center,
            fresh_jacobian=None if first else not _CHORD,
        )

    def fit_all(
        self,
        labels: NDArray[np.int64],
        x: NDArray[np.float32],
        motions: Sequence[RigidMotion],
        *,
        center: NDArray[np.float64],
        first: bool,
        max_iterations: Sequence[int] | int,
        mu_tolerance_mm: float,
    ) -> list[SegmentFit]:
        """Every segment fitted to the reference image ``x``, segment 0 too (raw motions: the
        caller refers them to segment 0's, ``M_s M_0⁻¹``). The uncorrected image of the first
        round is a blend of all poses, and a recon-mc image drifts from pose 0 by what it absorbs
        of the others' errors. The μ-map is in pose 0: it stays for segment 0 and moves by
        ``M_s M_0⁻¹`` for the others."""
        n = int(labels.max()) + 1
        kw: dict[str, Any] = dict(
            center=center, first=first, max_iterations=max_iterations, mu_tolerance_mm=mu_tolerance_mm
        )
        f0 = self.fit(np.flatnonzero(labels == 0), x, initial=None, mu_to_reference=None, **kw)
        m0_inv = f0.motion.inverse()
        out = [f0]
        for s in range(1, n):
            start = None if first else motions[s] @ f0.motion
            out.append(self.fit(np.flatnonzero(labels == s), x, initial=start, mu_to_reference=m0_inv, **kw))
        return out

    def merge_segments(
        self,
        labels: NDArray[np.int64],
        x: NDArray[np.float32],
        raw: list[SegmentFit],
        *,
        detection: StepDetection,
        min_step_mm: float,
    ) -> tuple[NDArray[np.int64], list[SegmentFit], tuple[int, ...]]:
        """Merge neighbouring segments whose fitted poses the data do not tell apart.

        For a pair ``(s, s + 1)`` the model — the reference image moved by each segment's pose,
        μ-map along, projected — is evaluated with the pair at one pose (the better of the two)
        and every other segment at its own; the measured centres of mass minus that model are
        then tested for the step as :func:`detect_steps` tests a split (a rigid shift of the
        segment whose pose was not used, against the smooth terms all views share). The step
        stands if it still gains more than the detection's threshold (``Δχ²``, the detection's
        noise inflation) **and** moves the track by more than ``min_step_mm``; otherwise the later
        segment joins the earlier one (the one with the weakest case first, then the test again).
        The model takes out what the sinusoid of the detection could not (the attenuation and
        blur of a large true step, whose leftovers the step test took for motion beside it), and
        the shared terms take out what the model leaves (scatter, a missing μ-map: on Monte
        Carlo data a 3°/3.3 mm step beside a 9° one merged away when the model's residual itself
        was scored). Returns the new labels, the fits (the merged segment keeps the earlier one's)
        and the merged segments' indices."""
        lab = labels.copy()
        fits = list(raw)
        merged: list[int] = []
        bin_mm = self.geometry.bin_mm
        cy, var = _centres(self.y, bin_mm)
        var = np.maximum(var, (1e-3 * bin_mm) ** 2) * detection.noise_inflation
        cache: dict[tuple[int, int], NDArray[np.float64]] = {}

        def track(s: int, pose: int) -> NDArray[np.float64]:
            """Model centres (u, v) of segment ``s``'s views with segment ``pose``'s motion."""
            if (s, pose) not in cache:
                views = np.flatnonzero(lab == s)
                level = _Level(
                    self.geometry, self.y[views], views, x, self.mu, 1,
                    resolution_model=self.resolution_model, threads=self.threads, projector=self.cache.get(1),
                )  # fmt: skip
                self.cache[1] = level.base
                m = fits[pose].motion
                mu_motion = RigidMotion.identity() if pose == 0 else m @ fits[0].motion.inverse()
                yhat, _ = level.model(m, level.projector(mu_motion))
                cache[(s, pose)] = _centres(yhat, bin_mm)[0]
            return cache[(s, pose)]

        theta = np.deg2rad(np.asarray(self.geometry.angles_deg))
        wt = 1.0 / np.sqrt(np.concatenate([var[:, 0], var[:, 1]]))

        def step_left(s: int) -> tuple[float, float]:
            """``(Δχ², shift mm)`` of the step between segments ``s`` and ``s + 1`` that the data
            still hold once the pair is modelled at one pose (the better of the two) and every
            other segment at its own: the measured centres minus that model, fitted as the
            detection fits them (a rigid shift of the segment whose pose was not used, against
            the smooth terms all views share, which take up what the model leaves out: scatter,
            a missing μ-map)."""
            va, vb = np.flatnonzero(lab == s), np.flatnonzero(lab == s + 1)
            meas = np.concatenate([cy[va], cy[vb]])
            w = 1.0 / np.concatenate([var[va], var[vb]])
            chi = [float(np.sum(w * (meas - np.concatenate([track(s, p), track(s + 1, p)])) ** 2)) for p in (s, s + 1)]
            pose = s if chi[0] <= chi[1] else s + 1
            other = s + 1 if pose == s else s
            model = np.zeros_like(cy)
            for q in range(len(fits)):
                model[lab == q] = track(q, pose if q in (s, s + 1) else q)
            r = cy - model
            b = np.concatenate([r[:, 0], r[:, 1]]) * wt
            ind = (lab == other).astype(np.int64)
            rss0, _ = _wls(_design(theta, np.zeros_like(ind), 1, _HARMONICS) * wt[:, None], b)
            rss1, p1 = _wls(_design(theta, ind, 2, _HARMONICS) * wt[:, None], b)
            dp = p1[3:6] - p1[0:3]
            views = lab == other
            du = dp[0] * np.cos(theta[views]) + dp[1] * np.sin(theta[views])
            return rss0 - rss1, float(np.sqrt(np.mean(du**2) + dp[2] ** 2))

        while len(fits) > 1:
            weakest: tuple[float, int] | None = None
            for s in range(len(fits) - 1):
                gain, shift = step_left(s)
                if (gain <= detection.threshold or shift <= min_step_mm) and (weakest is None or gain < weakest[0]):
                    weakest = (gain, s)
            if weakest is None:
                break
            s = weakest[1]
            merged.append(s + 1 + sum(1 for m in merged if m <= s + 1))
            lab[lab == s + 1] = s
            lab[lab > s + 1] -= 1
            fits = [*fits[: s + 1], *fits[s + 2 :]]
            cache.clear()
        return lab, fits, tuple(merged)
