"""SPECT acquisitions of phantoms: motion states, counts, Poisson noise, scatter windows (pure).

The projector is a parameter. Anything with ``forward(image, *, views=None)`` returning
``(n_views, n_u, n_v)`` projections of an image on ``geometry.image_affine()`` works
(:class:`Projector`); a :data:`ProjectorFactory` builds one for a given μ-map (cm⁻¹), because
the attenuation moves with the object. ``gcomreg.system.projector.SpectProjector`` is the real one.

Forward model of a motion-present acquisition (docs/conventions.md, "SPECT geometry")::

    primary_θ = Σ_s w_θs · H_θ(μ_s) a_s

with ``a_s`` and ``μ_s`` the activity and μ-map of motion state ``s`` (each phantom evaluated
analytically at that pose) and ``w`` the schedule's per-view time fractions. Only views with
``w_θs > 0`` are projected for state ``s``.

Counts (docs/phantoms.md, "Counts")
-----------------------------------
* ``counts_heart=C``: the expected number of *primary photopeak* counts, summed over all views,
  that originate in the heart (the compartments of organ ``heart``) is ``C``. It is computed
  by projecting the heart's part of the activity on its own (the projector is linear, so the
  rest is projected separately and the two add up to the whole). Scatter, when simulated, is
  added on top of these counts.
* ``counts_total=C``: the expected photopeak counts (primary plus scatter), summed over all
  views and bins, is ``C``.
Both scale the expected projections exactly; Poisson noise is then drawn with
``numpy.random.default_rng(seed)``, one draw per energy window in window order.

Fields of view smaller than the body (beyond the paper)
-------------------------------------------------------
A camera's field of view cuts the torso: ``measured=(n_u, n_v)`` keeps only the central
``n_u × n_v`` bins of the detector the object was projected onto. The states are evaluated and
projected on the full grid, so the body continues beyond the cut: its attenuation acts on the
measured bins and its activity outside the field of view reaches them through the collimator
blur and the scatter, as a camera sees them; the measured data and the reconstruction grid
(``n_u × n_u × n_v``) then hold only the cut (:func:`measured_detector`, :func:`crop_detector`).
Counts (``counts_heart``, ``counts_total``) are those of the measured bins.

Scatter (beyond the paper)
--------------------------
The photopeak's scatter is ``S = SF · G ⊗ P``: the primary projections ``P`` of each view
blurred by a normalised 2-D Gaussian ``G`` in the detector plane (FWHM ``kernel_fwhm_mm``,
counts blurred beyond the detector edge are lost) times the scatter fraction ``SF`` (0.3 by
default, the order of the scatter-to-primary ratio of Tc-99m in a torso with a 20 % window).
The side windows follow the trapezoid that the triple-energy-window method (TEW; Ogawa et
al. 1991) assumes: the scatter spectrum is linear across the photopeak between heights
``h_l`` (lower window) and ``h_u = ρ h_l`` (upper window), so per bin

    C_lower = h_l · w_lower,   C_upper = h_u · w_upper,   S = (h_l + h_u) · w_peak / 2.

TEW's estimate ``(C_lower/w_lower + C_upper/w_upper) · w_peak/2`` is then exactly ``S`` in
expectation; with ``ρ = 0`` (the default: Tc-99m has no emission above 140.5 keV to
down-scatter) the dual-window estimate ``k · C_lower`` with ``k = w_peak / (2 w_lower)`` is
exact too (k = 2.34 for the paper's 5 % window at 120 keV and a 20 % photopeak).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol, TypedDict, TypeVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import Progress, progress_or_noop
from gcomreg.errors import InputError
from gcomreg.geometry import (
    AcquisitionGeometry,
    Collimator,
    EnergyWindow,
    ProjectionData,
    fwhm_to_sigma,
    image_affine,
    orbit,
    time_steps,
)
from gcomreg.motion import RigidMotion
from gcomreg.schedule import MotionSchedule, alternating, check_steps, periodic
from gcomreg.simulate.phantoms import DEFAULT_FOV_MM, PAPER_ORBITS, PhantomImages, make_phantom
from gcomreg.volume import Volume, center_of_mass_mm, grid_points_mm

__all__ = [
    "DEFAULT_COUNTS_HEART",
    "LOWER_SCATTER_WINDOW",
    "TRACKER_STREAM",
    "UPPER_SCATTER_WINDOW",
    "ImageDetector",
    "ObjectState",
    "PhantomAcquisition",
    "PrimaryProjections",
    "Projector",
    "ProjectorFactory",
    "ScatterModel",
    "SimulatedAcquisition",
    "acquisition_geometry",
    "add_poisson_noise",
    "center_of_mass_mm",
    "check_orbit_clearance",
    "counts_scale",
    "crop_detector",
    "forward_model",
    "fresh_seed",
    "image_detector",
    "measured_detector",
    "orbit_schedule",
    "phantom_geometry",
    "poisson_counts",
    "pose_jitter",
    "project_states",
    "ray_projector_factory",
    "replicate_state",
    "seed_from_text",
    "simulate_acquisition",
    "simulate_phantom_acquisition",
    "spect_projector_factory",
    "state_grid",
    "time_steps",
    "tracker_motions",
    "tracker_seed",
    "unique_state_names",
    "view_shift_motion",
    "view_shift_step",
    "window_expectations",
]

_F = TypeVar("_F", bound=np.floating)

#: The paper's scatter window: 5 % wide at 120 keV.
LOWER_SCATTER_WINDOW = EnergyWindow("scatter_lower", 120.0, 6.0)
#: An upper window for TEW just above the Tc-99m photopeak (155–161 keV).
UPPER_SCATTER_WINDOW = EnergyWindow("scatter_upper", 158.0, 6.0)


class Projector(Protocol):
    """A linear SPECT forward projector for one attenuation map."""

    def forward(self, image: NDArray[np.float32], *, views: NDArray[np.intp] | None = None) -> NDArray[np.floating]:
        """Project ``image`` (on the geometry's image grid) for the given view indices
        (all views if None): ``(len(views), n_u, n_v)``."""
        ...


#: Builds the projector of the acquisition geometry for a μ-map (Volume, cm⁻¹).
ProjectorFactory = Callable[[Volume], Projector]


@dataclass(frozen=True)
class ObjectState:
    """The object in one motion state, on the acquisition's image grid.

    ``activity`` in any unit (projections are scaled to counts afterwards), ``mu_map_cm`` in cm⁻¹,
    ``heart`` the heart's part of ``activity`` (needed for ``counts_heart``), or None.
    """

    activity: Volume
    mu_map_cm: Volume
    heart: Volume | None = None

    @classmethod
    def from_phantom(cls, phantom: PhantomImages) -> ObjectState:
        return cls(activity=phantom.activity, mu_map_cm=phantom.mu_map_cm, heart=phantom.activity_of(organs=("heart",)))


@dataclass(frozen=True)
class PrimaryProjections:
    """Noise-free primary (unscattered) photopeak projections in projector units.

    ``total`` is the whole object, ``heart`` the part that comes from the heart (or None),
    both ``(n_views, n_u, n_v)`` float64.
    """

    total: NDArray[np.float64]
    heart: NDArray[np.float64] | None


@dataclass(frozen=True)
class ScatterModel:
    """Scatter in the photopeak and the side windows (module docstring, "Scatter").

    ``fraction``: photopeak scatter over primary counts before edge losses; ``kernel_fwhm_mm``:
    FWHM of the 2-D Gaussian in the detector plane; ``upper``: the upper window or None (dual
    window); ``upper_to_lower``: ``ρ = h_u / h_l``, the scatter spectrum's height in the upper
    window relative to the lower one.
    """

    fraction: float = 0.3
    kernel_fwhm_mm: float = 70.0
    lower: EnergyWindow = LOWER_SCATTER_WINDOW
    upper: EnergyWindow | None = None
    upper_to_lower: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fraction) and self.fraction >= 0):
            raise InputError(f"the scatter fraction must be >= 0, got {self.fraction}")
        if not (math.isfinite(self.kernel_fwhm_mm) and self.kernel_fwhm_mm > 0):
            raise InputError(f"the scatter kernel FWHM must be > 0 mm, got {self.kernel_fwhm_mm}")
        if not (math.isfinite(self.upper_to_lower) and self.upper_to_lower >= 0):
            raise InputError(f"upper_to_lower must be >= 0, got {self.upper_to_lower}")
        for w in (self.lower, self.upper):
            if w is not None and not w.width_kev > 0:
                raise InputError(f"energy window {w.name} needs a positive width (keV)")
        if self.lower.name != "scatter_lower" or (self.upper is not None and self.upper.name != "scatter_upper"):
            raise InputError("the scatter windows are named scatter_lower and scatter_upper")

    @property
    def windows(self) -> tuple[EnergyWindow, ...]:
        return (self.lower,) if self.upper is None else (self.lower, self.upper)

    def describe(self) -> dict[str, object]:
        return {
            "model": "photopeak scatter = fraction * Gaussian(FWHM) blur of the primary; "
            "side windows "
            "from the TEW trapezoid (see docs/phantoms.md)",
            "fraction": self.fraction,
            "kernel_fwhm_mm": self.kernel_fwhm_mm,
            "upper_to_lower": self.upper_to_lower,
            "windows": [w.name for w in self.windows],
        }


@dataclass(frozen=True)
class SimulatedAcquisition:
    """The simulated data and what went into them.

    ``projections`` holds counts per window (float32; Poisson draws or, noise-free, the
    expectation); ``expected`` the noise-free expectation per window (float64); ``scale`` the
    counts per projector unit; ``heart_counts`` the expected primary photopeak counts from the
    heart (None unless ``counts_heart`` was given); ``total_counts`` the expected photopeak
    counts; ``seed`` the seed of the Poisson draws (None when noise-free).
    """

    projections: ProjectionData
    expected: dict[str, NDArray[np.float64]]
    scale: float
    heart_counts: float | None
    total_counts: float
    seed: int | None


# --------------------------------------------------------------------------- geometry helpers
def acquisition_geometry(
    *,
    n_u: int,
    n_v: int,
    bin_mm: float,
    n_views: int,
    arc_deg: float,
    heads: int = 1,
    start_deg: float = 0.0,
    radius_mm: float = 250.0,
    collimator: Collimator | None = None,
) -> AcquisitionGeometry:
    """A step-and-shoot circular orbit (``gcomreg.geometry.orbit``): ``n_views`` per head over
    ``arc_deg`` per head, heads on adjacent arcs, the photopeak window only."""
    angles, head = orbit(n_views=n_views, arc_deg=arc_deg, start_deg=start_deg, heads=heads)
    return AcquisitionGeometry(
        angles_deg=angles,
        radius_mm=(radius_mm,),
        n_u=n_u,
        n_v=n_v,
        bin_mm=bin_mm,
        head=head,
        collimator=collimator or Collimator(),
    )


def phantom_geometry(
    name: str,
    *,
    size: int = 64,
    voxel_mm: float | None = None,
    n_views: int | None = None,
    arc_deg: float | None = None,
    heads: int | None = None,
    start_deg: float | None = None,
    radius_mm: float = 250.0,
) -> AcquisitionGeometry:
    """The acquisition of phantom ``name`` on an N×N×N grid (``size``): a detector of N×N bins of
    the voxel size (default ``DEFAULT_FOV_MM / N``, a 400 mm field of view), and the paper's orbit
    for the phantom (:data:`gcomreg.simulate.phantoms.PAPER_ORBITS`) for each orbit value not given."""
    paper = PAPER_ORBITS[name]
    return acquisition_geometry(
        n_u=size,
        n_v=size,
        bin_mm=DEFAULT_FOV_MM / size if voxel_mm is None else voxel_mm,
        n_views=int(paper["n_views"] if n_views is None else n_views),
        arc_deg=float(paper["arc_deg"] if arc_deg is None else arc_deg),
        heads=int(paper["heads"] if heads is None else heads),
        start_deg=float(paper["start_deg"] if start_deg is None else start_deg),
        radius_mm=radius_mm,
    )


class ImageDetector(TypedDict):
    """The detector of a SPECT image grid (:func:`image_detector`): ``n_u × n_v`` bins of ``bin_mm`` (mm)."""

    n_u: int
    n_v: int
    bin_mm: float


def image_detector(volume: Volume) -> ImageDetector:
    """The detector whose image grid is ``volume``'s, as keyword arguments of
    :func:`acquisition_geometry` (``acquisition_geometry(**image_detector(volume), n_views=60,
    arc_deg=180.0)``); refuses grids that are not a SPECT image grid (``n × n × m`` cubic voxels,
    axis-aligned, centred on the rotation axis).

    Parameters
    ----------
    volume : Volume
        An image (its grid in world mm).

    Returns
    -------
    ImageDetector
        ``n_u = n`` and ``n_v = m`` bins of the voxel size ``bin_mm`` (mm).
    """
    nx, ny, nz = volume.shape
    sp = volume.spacing_mm
    if nx != ny or not np.allclose(sp, sp[0], rtol=1e-5):
        raise InputError(
            f"the image is {nx}×{ny}×{nz} with voxels {sp.round(4).tolist()} mm; a SPECT image "
            "grid has n×n×m cubic voxels"
        )
    expected = image_affine(volume.shape, float(sp[0]))
    if not np.allclose(volume.affine, expected, atol=1e-3 * float(sp[0])):
        raise InputError(
            "the image grid is not axis-aligned and centred on the rotation axis (world x = y = 0, "
            "z centred); write images on gcomreg.geometry.image_affine, as "
            "'gcomreg simulate phantom' does"
        )
    return {"n_u": nx, "n_v": nz, "bin_mm": float(sp[0])}


def check_orbit_clearance(volumes: Sequence[Volume], geometry: AcquisitionGeometry) -> None:
    """Refuse an orbit whose detector would pass through the object (any voxel with a non-zero
    value farther from the rotation axis than the smallest radius of rotation)."""
    reach = 0.0
    for v in volumes:
        nz = v.data != 0
        if np.any(nz):
            p = grid_points_mm(v, nz)
            reach = max(reach, float(np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2).max()))
    r = min(geometry.radius_mm)
    if reach >= r:
        raise InputError(
            f"the object reaches {reach:.0f} mm from the rotation axis but the detector passes at "
            f"{r:.0f} mm; use a radius of rotation above {math.ceil(reach)} mm"
        )


def orbit_schedule(
    states: Sequence[RigidMotion],
    geometry: AcquisitionGeometry,
    *,
    kind: Literal["alternating", "periodic", "step"],
    period_steps: int = 1,
    step_at: Sequence[int] = (),
    names: Sequence[str] = (),
) -> MotionSchedule:
    """The schedule of a motion-present acquisition on ``geometry``'s views.

    ``alternating``: every state at every view with equal time (the paper's MCAT data, moving
    back and forth between configurations at each angle). ``periodic``: state
    ``(step // period_steps) mod n_states`` at time step ``step`` (:func:`time_steps`; all heads
    see the same state at the same time), the paper's anthropomorphic mixed data. ``step``:
    state 0 until time step ``step_at[0]``, state 1 until ``step_at[1]``, … (a patient who moves
    once or twice during the acquisition; all heads move together).
    """
    if not states:
        raise InputError("a schedule needs at least one motion state")
    st = tuple(states)
    if kind == "alternating":
        return alternating(st, n_views=geometry.n_views, names=tuple(names))
    if kind == "periodic":
        if period_steps < 1:
            raise InputError(f"the period must be at least one time step, got {period_steps}")
        steps = time_steps(geometry)
        base = periodic(st, n_views=int(steps.max()) + 1, period_views=period_steps, names=tuple(names))
        return MotionSchedule(states=st, weights=base.weights[steps], names=base.names)
    if kind == "step":
        steps = time_steps(geometry)
        k = check_steps(list(step_at), n_views=int(steps.max()) + 1, n_states=len(st))
        label = np.searchsorted(np.asarray(k, dtype=np.int64), steps, side="right")
        w = np.zeros((geometry.n_views, len(st)))
        w[np.arange(geometry.n_views), label] = 1.0
        return MotionSchedule(states=st, weights=w, names=tuple(names), metadata={"step_at_views": list(k)})
    raise InputError(f"unknown schedule {kind!r}; choose alternating, periodic or step")


# ------------------------------------------------------------------ projection, counts, noise
def state_grid(
    geometry: AcquisitionGeometry, *, oversample: int = 1
) -> tuple[tuple[int, int, int], NDArray[np.float64]]:
    """Shape and affine of the grid the object states live on: the acquisition's image grid,
    or with ``oversample=K`` the K-times finer grid of the same field of view
    (``K·n_u × K·n_u × K·n_v`` voxels of ``bin_mm / K``, :mod:`gcomreg.simulate.raytrace`)."""
    k = int(oversample)
    if k != oversample or k < 1:
        raise InputError(f"the oversampling factor must be a positive integer, got {oversample}")
    shape = (k * geometry.n_u, k * geometry.n_u, k * geometry.n_v)
    return shape, image_affine(shape, geometry.bin_mm / k)


def replicate_state(state: ObjectState, geometry: AcquisitionGeometry, *, oversample: int) -> ObjectState:
    """A state on the acquisition's image grid moved to the K-times finer grid
    (:func:`state_grid`) by replication: every voxel becomes ``K³`` voxels of its value (for
    voxel inputs, which cannot be evaluated again; analytic phantoms are evaluated on the
    fine grid instead, :func:`simulate_phantom_acquisition`)."""
    from gcomreg.simulate.raytrace import replicate

    _check_state(state, geometry, 0)
    _, affine = state_grid(geometry, oversample=oversample)

    def fine(v: Volume) -> Volume:
        return Volume(replicate(v.data, oversample), affine)

    return ObjectState(
        activity=fine(state.activity),
        mu_map_cm=fine(state.mu_map_cm),
        heart=None if state.heart is None else fine(state.heart),
    )


def _check_state(state: ObjectState, geometry: AcquisitionGeometry, index: int, *, oversample: int = 1) -> None:
    shape, affine = state_grid(geometry, oversample=oversample)
    for what, v in (
        ("activity", state.activity),
        ("mu-map", state.mu_map_cm),
        ("heart activity", state.heart),
    ):
        if v is None:
            continue
        if v.shape != shape:
            raise InputError(f"state {index}: the {what} is {v.shape}, the acquisition's image grid is {shape}")
        if not np.allclose(v.affine, affine, atol=1e-3 * geometry.bin_mm):
            raise InputError(
                f"state {index}: the {what} is not on the acquisition's image grid "
                f"({geometry.bin_mm / oversample:g} mm voxels centred on the rotation axis)"
            )
        if np.any(v.data < 0):
            raise InputError(f"state {index}: the {what} has negative values")


def project_states(
    states: Sequence[ObjectState],
    geometry: AcquisitionGeometry,
    *,
    projector_for: ProjectorFactory,
    schedule: MotionSchedule | None = None,
    oversample: int = 1,
    progress: Progress | None = None,
) -> PrimaryProjections:
    """``Σ_s w_θs H_θ(μ_s) a_s`` for every view θ (and the same for the heart's part).

    Without a schedule there must be one state, present at every view. One projector is built
    per state (its μ-map); state ``s`` is projected only at the views where ``w_θs > 0``.
    With ``oversample=K`` the states are on the K-times finer grid (:func:`state_grid`) and
    ``projector_for`` must project that grid onto the acquisition's detector (e.g.
    :class:`gcomreg.simulate.raytrace.RayProjector`). A projector with ``forward_many(images, *,
    views)`` projects the heart and the rest of a state in one pass.
    """
    if not states:
        raise InputError("nothing to project: no object states")
    if schedule is None:
        if len(states) != 1:
            raise InputError(f"{len(states)} object states need a schedule saying when each is present")
        weights = np.ones((geometry.n_views, 1))
    else:
        if schedule.n_states != len(states):
            raise InputError(f"the schedule has {schedule.n_states} states but {len(states)} object states were given")
        if schedule.n_views != geometry.n_views:
            raise InputError(f"the schedule has {schedule.n_views} views, the acquisition {geometry.n_views}")
        weights = schedule.weights
    for s, st in enumerate(states):
        _check_state(st, geometry, s, oversample=oversample)
    with_heart = any(st.heart is not None for st in states)
    if with_heart and any(st.heart is None for st in states):
        raise InputError("give the heart activity for every state or for none")
    shape = (geometry.n_views, geometry.n_u, geometry.n_v)
    total = np.zeros(shape)
    heart = np.zeros(shape) if with_heart else None
    report = progress_or_noop(progress)
    n_states = len(states)
    for s, st in enumerate(states):
        views = np.flatnonzero(weights[:, s] > 0)
        if views.size == 0:
            continue
        w = weights[views, s][:, None, None]
        proj = projector_for(st.mu_map_cm)
        parts: list[tuple[NDArray[np.float32], bool]] = []
        if st.heart is not None:
            rest = np.maximum(st.activity.data - st.heart.data, np.float32(0))
            parts.append((st.heart.data, True))
            if np.any(rest > 0):
                parts.append((rest, False))
        else:
            parts.append((st.activity.data, False))
        many = getattr(proj, "forward_many", None)
        if callable(many) and len(parts) > 1:
            projected = list(many([im for im, _ in parts], views=views))
        else:
            projected = [proj.forward(im, views=views) for im, _ in parts]
        for (_, is_heart), raw in zip(parts, projected, strict=True):
            p = np.asarray(raw, dtype=np.float64)
            if p.shape != (views.size, geometry.n_u, geometry.n_v):
                raise ValueError(
                    f"the projector returned shape {p.shape} for {views.size} views, expected "
                    f"{(views.size, geometry.n_u, geometry.n_v)}"
                )
            total[views] += w * p
            if is_heart and heart is not None:
                heart[views] += w * p
        report("project", (s + 1) / n_states)
    return PrimaryProjections(total=total, heart=heart)


def window_expectations(
    primary: NDArray[np.floating],
    geometry: AcquisitionGeometry,
    *,
    scatter: ScatterModel | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Expected counts per window from primary photopeak projections ``(n_views, n_u, n_v)``:
    the photopeak (primary plus scatter) and, with ``scatter``, its side windows (module
    docstring, "Scatter"). Keys in window order, photopeak first."""
    p = np.asarray(primary, dtype=np.float64)
    if scatter is None:
        return {"photopeak": p.copy()}
    sigma_bins = float(fwhm_to_sigma(scatter.kernel_fwhm_mm)) / geometry.bin_mm
    s = scatter.fraction * ndi.gaussian_filter(p, sigma=(0.0, sigma_bins, sigma_bins), mode="constant", cval=0.0)
    s = np.maximum(s, 0.0)
    w_peak = geometry.windows[0].width_kev
    rho = scatter.upper_to_lower
    h_lower = 2.0 * s / (w_peak * (1.0 + rho))
    out = {"photopeak": p + s, "scatter_lower": h_lower * scatter.lower.width_kev}
    if scatter.upper is not None:
        out["scatter_upper"] = rho * h_lower * scatter.upper.width_kev
    return out


def measured_detector(
    n_bins: int, bin_mm: float, *, axial_fov_mm: float | None = None, transaxial_fov_mm: float | None = None
) -> tuple[int, int]:
    """``(n_u, n_v)`` of the central part of an ``n_bins × n_bins`` detector (bins of ``bin_mm``)
    that a field of view ``transaxial_fov_mm × axial_fov_mm`` wide measures (``None``: all of it).

    Each count keeps the parity of ``n_bins`` (the bins and the image grid stay centred on the
    rotation axis), rounds to the nearest such count, and is at least 2 (or 1 for an odd grid)."""

    def count(fov_mm: float | None, what: str) -> int:
        if fov_mm is None:
            return n_bins
        if not (math.isfinite(fov_mm) and fov_mm > 0):
            raise InputError(f"the {what} field of view must be a positive number of mm, got {fov_mm!r}")
        drop = max(0, round((n_bins * bin_mm - fov_mm) / (2.0 * bin_mm)))
        return max(n_bins - 2 * drop, 2 - n_bins % 2)

    return count(transaxial_fov_mm, "transaxial"), count(axial_fov_mm, "axial")


def crop_detector(
    projections: NDArray[_F], geometry: AcquisitionGeometry, *, n_u: int, n_v: int
) -> tuple[NDArray[_F], AcquisitionGeometry]:
    """The central ``n_u × n_v`` bins of ``(n_views, geometry.n_u, geometry.n_v)`` projections
    and the geometry of that smaller detector (same views, bins and orbit)."""
    du, dv = geometry.n_u - n_u, geometry.n_v - n_v
    if du < 0 or dv < 0 or du % 2 or dv % 2:
        raise InputError(
            f"a {n_u}x{n_v} detector is not a central part of the {geometry.n_u}x{geometry.n_v} one "
            "(the same parity, not larger)"
        )
    cropped = projections[:, du // 2 : geometry.n_u - du // 2, dv // 2 : geometry.n_v - dv // 2]
    return cropped, replace(geometry, n_u=n_u, n_v=n_v)


def counts_scale(
    primary: PrimaryProjections,
    windows: Mapping[str, NDArray[np.floating]],
    *,
    counts_heart: float | None = None,
    counts_total: float | None = None,
) -> float:
    """Counts per projector unit that give ``counts_heart`` expected primary photopeak counts
    from the heart, or ``counts_total`` expected photopeak counts; 1 if neither is given."""
    if counts_heart is not None and counts_total is not None:
        raise InputError("give the counts in the heart or the total counts, not both")
    if counts_heart is None and counts_total is None:
        return 1.0
    target = float(counts_heart if counts_heart is not None else counts_total)  # type: ignore[arg-type]
    if not (math.isfinite(target) and target > 0):
        raise InputError(f"the number of counts must be positive, got {target:g}")
    if counts_heart is not None:
        if primary.heart is None:
            raise InputError("counts in the heart need the heart's activity (a phantom, or a heart-only image)")
        base = float(primary.heart.sum())
        if not base > 0:
            raise InputError("the heart holds no activity that reaches the detector")
    else:
        base = float(np.asarray(windows["photopeak"]).sum())
        if not base > 0:
            raise InputError("the object projects to zero counts (no activity in the field of view)")
    return target / base


def poisson_counts(
    expected: Mapping[str, NDArray[np.floating]],
    *,
    seed: int | Sequence[int] | None,
) -> dict[str, NDArray[np.float32]]:
    """Independent Poisson draws of every window (in the mapping's order) from one
    ``numpy.random.default_rng(seed)``. Negative expectations (round-off) count as 0."""
    rng = np.random.default_rng(seed)
    return {
        name: rng.poisson(np.maximum(np.asarray(lam, dtype=np.float64), 0.0)).astype(np.float32)
        for name, lam in expected.items()
    }


def simulate_acquisition(
    states: Sequence[ObjectState],
    geometry: AcquisitionGeometry,
    *,
    projector_for: ProjectorFactory | None = None,
    schedule: MotionSchedule | None = None,
    counts_heart: float | None = None,
    counts_total: float | None = None,
    scatter: ScatterModel | None = None,
    noise: bool = True,
    seed: int | None = None,
    metadata: Mapping[str, object] | None = None,
    oversample: int = 1,
    measured: tuple[int, int] | None = None,
    progress: Progress | None = None,
) -> SimulatedAcquisition:
    """Projections of one or several object states: project, scale to counts, add scatter
    windows, draw Poisson noise (module docstring).

    Parameters
    ----------
    states : sequence of ObjectState
        The object in each motion state: activity (any unit), μ-map (cm⁻¹) and, for
        ``counts_heart``, the heart's part of the activity, each on ``geometry``'s image grid
        (or on its ``oversample``-times finer grid, :func:`state_grid`).
    geometry : AcquisitionGeometry
        The orbit (view angles in deg, radii in mm), the detector (bins of ``bin_mm`` mm) and
        the energy windows (keV).
    projector_for : callable or None
        Builds the projector for a state's μ-map (:data:`ProjectorFactory`); ``None``: the
        reconstruction's own projector for ``oversample = 1``, else the ray-driven projector of
        the finer grid (:func:`forward_model`).
    schedule : MotionSchedule or None
        Which state each view sees, as per-view time fractions; ``None``: one state, at every view.
    counts_heart : float or None
        Expected primary photopeak counts from the heart (the scale of the paper's studies);
        the heart is then projected apart from the rest.
    counts_total : float or None
        Expected photopeak counts of the whole acquisition (used when ``counts_heart`` is
        ``None``); neither: the projector's units, unscaled.
    scatter : ScatterModel or None
        Scatter in the photopeak and the side windows (fraction, kernel FWHM in mm, windows in
        keV); ``None``: no scatter, photopeak only.
    noise : bool
        Draw Poisson counts; ``False``: the noise-free expectation.
    seed : int or None
        Seed of the Poisson draws; ``None`` with noise draws a fresh one, recorded in the result
        and the metadata.
    metadata : mapping or None
        Extra keys for the projections' sidecar.
    oversample : int
        K ≥ 1: the states are on the K-times finer grid (:func:`project_states`).
    measured : (int, int) or None
        ``(n_u, n_v)``: the field of view keeps the central ``n_u × n_v`` bins of ``geometry``'s
        detector (module docstring, "Fields of view smaller than the body"); the result's
        geometry is then that detector's. ``None``: the whole detector.
    progress : callable or None
        ``progress(stage, fraction)``, ``fraction`` in [0, 1].

    Returns
    -------
    SimulatedAcquisition
        The projections (counts per window, float32, with the geometry and metadata), the
        noise-free expectation, the scale (counts per projector unit), the expected heart and
        total photopeak counts, and the seed used.
    """
    if projector_for is None:
        projector_for = forward_model(geometry, oversample=oversample)[0]
    if counts_heart is None:
        states = [ObjectState(activity=s.activity, mu_map_cm=s.mu_map_cm) for s in states]
    primary = project_states(
        states,
        geometry,
        projector_for=projector_for,
        schedule=schedule,
        oversample=oversample,
        progress=progress,
    )
    windows = window_expectations(primary.total, geometry, scatter=scatter)
    if measured is not None and measured != (geometry.n_u, geometry.n_v):
        full = geometry
        windows = {k: crop_detector(v, full, n_u=measured[0], n_v=measured[1])[0] for k, v in windows.items()}
        heart_part = (
            None if primary.heart is None else crop_detector(primary.heart, full, n_u=measured[0], n_v=measured[1])[0]
        )
        total_part, geometry = crop_detector(primary.total, full, n_u=measured[0], n_v=measured[1])
        primary = PrimaryProjections(total=total_part, heart=heart_part)
    scale = counts_scale(primary, windows, counts_heart=counts_heart, counts_total=counts_total)
    expected = {k: v * scale for k, v in windows.items()}
    heart_counts = None if primary.heart is None else float(primary.heart.sum() * scale)
    used_seed: int | None = None
    if noise:
        used_seed = fresh_seed() if seed is None else int(seed)
        counts = poisson_counts(expected, seed=used_seed)
    else:
        counts = {k: v.astype(np.float32) for k, v in expected.items()}
    out_geometry = geometry.with_windows((geometry.windows[0], *(scatter.windows if scatter else ())))
    total_counts = float(expected["photopeak"].sum())
    meta: dict[str, object] = dict(metadata or {})
    meta.update(
        {
            "counts_heart_requested": counts_heart,
            "counts_total_requested": counts_total,
            "expected_counts_photopeak": total_counts,
            "expected_primary_counts_heart": heart_counts,
            "counts_definition": "counts_heart: expected primary photopeak counts from the "
            "heart over all views; "
            "counts_total: expected photopeak counts (primary + scatter) over all views",
            "scale_counts_per_unit": scale,
            "noise": "poisson" if noise else "none",
            "seed": used_seed,
            "oversample": int(oversample),
            "scatter": scatter.describe() if scatter else None,
            "measured_detector": None if measured is None else list(measured),
            "n_states": len(states),
            "schedule_states": list(schedule.names) if schedule is not None else None,
        }
    )
    data = ProjectionData(geometry=out_geometry, windows=counts, metadata=meta)
    return SimulatedAcquisition(
        projections=data,
        expected=expected,
        scale=scale,
        heart_counts=heart_counts,
        total_counts=total_counts,
        seed=used_seed,
    )


def add_poisson_noise(
    data: ProjectionData,
    *,
    counts_heart: float | None = None,
    counts_total: float | None = None,
    seed: int,
) -> SimulatedAcquisition:
    """Poisson noise on noise-free simulated projections, rescaled to other counts first.

    ``data`` must be the expectation a noise-free simulation wrote (``metadata["noise"] ==
    "none"``, as :func:`simulate_acquisition` with ``noise=False`` records). Every window is
    multiplied by one factor — ``counts_heart`` over the recorded expected primary counts from
    the heart, or ``counts_total`` over the recorded expected photopeak counts, or 1 — which is
    exact because the expectation is linear in the counts, and then drawn as
    :func:`simulate_acquisition` draws (:func:`poisson_counts`, one ``default_rng(seed)``, one
    draw per window in window order). So one noise-free projection serves many noise
    replicates and count levels without projecting again.
    """
    meta = dict(data.metadata)
    if meta.get("noise") != "none":
        raise InputError(
            "the projections are not a noise-free simulation (their metadata must say noise: none; "
            "write them with 'simulate project|acquisition --noise-free')"
        )
    if counts_heart is not None and counts_total is not None:
        raise InputError("give the counts in the heart or the total counts, not both")
    recorded_total = meta.get("expected_counts_photopeak")
    recorded_heart = meta.get("expected_primary_counts_heart")
    factor = 1.0
    if counts_heart is not None:
        if not isinstance(recorded_heart, int | float) or not recorded_heart > 0:
            raise InputError(
                "the projections do not record their expected counts from the heart "
                "(simulate them with --counts-heart), so --counts-heart cannot rescale them"
            )
        factor = float(counts_heart) / float(recorded_heart)
    elif counts_total is not None:
        if not isinstance(recorded_total, int | float) or not recorded_total > 0:
            raise InputError("the projections do not record their expected photopeak counts")
        factor = float(counts_total) / float(recorded_total)
    if not (math.isfinite(factor) and factor > 0):
        raise InputError(f"the number of counts must be positive (scale factor {factor:g})")
    expected = {k: np.asarray(v, dtype=np.float64) * factor for k, v in data.windows.items()}
    counts = poisson_counts(expected, seed=seed)
    heart = None if not isinstance(recorded_heart, int | float) else float(recorded_heart) * factor
    total = float(expected["photopeak"].sum())
    scale = meta.get("scale_counts_per_unit")
    meta.update(
        {
            "counts_heart_requested": counts_heart,
            "counts_total_requested": counts_total,
            "expected_counts_photopeak": total,
            "expected_primary_counts_heart": heart,
            "scale_counts_per_unit": float(scale) * factor if isinstance(scale, int | float) else None,
            "noise": "poisson",
            "seed": int(seed),
            "noise_added_to_expectation": {"rescaled_by": factor},
        }
    )
    return SimulatedAcquisition(
        projections=ProjectionData(geometry=data.geometry, windows=counts, metadata=meta),
        expected=expected,
        scale=float(scale) * factor if isinstance(scale, int | float) else factor,
        heart_counts=heart,
        total_counts=total,
        seed=int(seed),
    )


#: The paper's count level where none is given: 1M expected primary photopeak counts from the heart.
DEFAULT_COUNTS_HEART = 1e6


def seed_from_text(seed: int | str) -> int:
    """A random seed from a non-negative integer, or from text: digits are the integer, other text
    the first 8 bytes of its SHA-256 (little-endian). Text seeds let a workflow give every case its
    own reproducible stream from one base seed (``2006-0.5M-config2``) without arithmetic.

    >>> seed_from_text(7), seed_from_text("7")
    (7, 7)
    >>> seed_from_text("2006-r3") == seed_from_text(" 2006-r3 ")
    True
    """
    if isinstance(seed, bool):
        raise InputError(f"{seed!r} is not a seed")
    if isinstance(seed, int):
        if seed < 0:
            raise InputError("a seed must be >= 0")
        return seed
    text = str(seed).strip()
    if text.isdigit():
        return int(text)
    if not text:
        raise InputError("an empty seed")
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


#: The random stream of a simulated tracker's measurement errors, beside the Poisson noise's.
TRACKER_STREAM = 1


def tracker_seed(noise_seed: int | None) -> list[int]:
    """The seed of a simulated tracker's measurement errors: a stream of its own,
    ``[noise_seed, TRACKER_STREAM]``, so the jitter never repeats the acquisition's Poisson noise
    (a fresh base seed when the acquisition has none, e.g. noise-free)."""
    return [fresh_seed() if noise_seed is None else int(noise_seed), TRACKER_STREAM]


def unique_state_names(states: Sequence[tuple[str, RigidMotion]]) -> list[tuple[str, RigidMotion]]:
    """``states`` with their names, or ``state0``, ``state1``, … when two share a name (a
    schedule and a tracker file name every state once)."""
    names = [n for n, _ in states]
    if len(set(names)) == len(names):
        return list(states)
    return [(f"state{k}", m) for k, (_, m) in enumerate(states)]


def fresh_seed() -> int:
    """A new random seed (from the operating system's entropy), to be recorded."""
    return int(np.random.SeedSequence().generate_state(1, np.uint32)[0])


# --------------------------------------------------------------------------- tracker
def pose_jitter(
    n: int,
    *,
    rotation_sd_deg: float,
    translation_sd_mm: float,
    center_mm: ArrayLike = (0.0, 0.0, 0.0),
    rng: np.random.Generator,
) -> tuple[RigidMotion, ...]:
    """``n`` small random motions: a rotation vector with independent Gaussian components of
    ``rotation_sd_deg`` (about ``center_mm``) and a translation with independent Gaussian
    components of ``translation_sd_mm`` (the error of one tracker pose measurement)."""
    if rotation_sd_deg < 0 or translation_sd_mm < 0:
        raise InputError("jitter standard deviations must be >= 0")
    omega = rng.normal(0.0, math.radians(rotation_sd_deg), size=(n, 3))
    trans = rng.normal(0.0, translation_sd_mm, size=(n, 3))
    return tuple(
        RigidMotion.from_rotation_vector(o, translation_mm=t, center_mm=center_mm)
        for o, t in zip(omega, trans, strict=True)
    )


def tracker_motions(
    states: Sequence[RigidMotion],
    *,
    rotation_sd_deg: float = 0.1,
    translation_sd_mm: float = 0.1,
    center_mm: ArrayLike = (0.0, 0.0, 0.0),
    seed: int | Sequence[int] | None = None,
) -> tuple[RigidMotion, ...]:
    """The motion of every state relative to state 0 as an optical tracker (a Polaris) reports it.

    Each pose ``T_k`` (reference → state) is measured with an independent error ``J_k``
    (:func:`pose_jitter`, default 0.1° and 0.1 mm per axis), and the reported motion is
    ``J_k T_k (J_0 T_0)⁻¹``: frame 0 (the baseline) is the identity, the others carry the
    errors of two measurements. Zero standard deviations give the exact ``T_k T_0⁻¹``.
    """
    if not states:
        raise InputError("no motion states to measure")
    rng = np.random.default_rng(seed)
    jit = pose_jitter(
        len(states),
        rotation_sd_deg=rotation_sd_deg,
        translation_sd_mm=translation_sd_mm,
        center_mm=center_mm,
        rng=rng,
    )
    measured = [j @ t for j, t in zip(jit, states, strict=True)]
    return (RigidMotion.identity(), *(m.relative_to(measured[0]) for m in measured[1:]))


# --------------------------------------------------------------------------- phantoms end to end
@dataclass(frozen=True)
class PhantomAcquisition:
    """A phantom acquisition: the simulated data, its schedule, and the centre of mass of the
    activity in state 0 (world mm; motion files describe motions from state 0 about it)."""

    simulated: SimulatedAcquisition
    schedule: MotionSchedule
    baseline_center_mm: NDArray[np.float64] = field(repr=False)


def simulate_phantom_acquisition(
    name: str,
    states: Sequence[tuple[str, RigidMotion]],
    geometry: AcquisitionGeometry,
    *,
    projector_for: ProjectorFactory | None = None,
    schedule_kind: Literal["alternating", "periodic", "step"] = "alternating",
    period_steps: int = 1,
    step_at: Sequence[int] = (),
    cardiac_state: Literal["ed", "es"] | None = None,
    supersample: int = 3,
    counts_heart: float | None = None,
    counts_total: float | None = None,
    scatter: ScatterModel | None = None,
    noise: bool = True,
    seed: int | None = None,
    oversample: int = 1,
    measured: tuple[int, int] | None = None,
    progress: Progress | None = None,
) -> PhantomAcquisition:
    """The named phantom evaluated analytically at every state ``(name, reference → state)`` on
    the geometry's image grid and acquired with the schedule ``schedule_kind``.

    ``oversample=K`` evaluates every state on the K-times finer grid (:func:`state_grid`;
    ``supersample`` then counts sub-samples per fine voxel) for a ``projector_for`` that
    projects that grid, such as :class:`gcomreg.simulate.raytrace.RayProjector`. ``measured=(n_u, n_v)``:
    a field of view smaller than the body (:func:`simulate_acquisition`); ``geometry`` is then
    the full detector the phantom is projected onto."""
    if not states:
        raise InputError("a phantom acquisition needs at least one motion state")
    if schedule_kind == "step":  # bad step views fail before the phantoms are made
        check_steps(list(step_at), n_views=int(time_steps(geometry).max()) + 1, n_states=len(states))
    report = progress_or_noop(progress)
    objects: list[ObjectState] = []
    baseline_com = np.zeros(3)
    fine_shape, _ = state_grid(geometry, oversample=oversample)
    for s, (_, motion) in enumerate(states):

        def phantom_progress(stage: str, fraction: float, s: int = s) -> None:
            report("phantoms", (s + fraction) / len(states))

        ph = make_phantom(
            name,
            size=fine_shape,
            voxel_mm=geometry.bin_mm / oversample,
            motion=motion,
            supersample=supersample,
            cardiac_state=cardiac_state,
            progress=phantom_progress,
        )
        check_orbit_clearance([ph.mu_map_cm], geometry)
        objects.append(ObjectState.from_phantom(ph))
        if s == 0:
            baseline_com = center_of_mass_mm(ph.activity)
    names = tuple(n for n, _ in states)
    schedule = orbit_schedule(
        [m for _, m in states],
        geometry,
        kind=schedule_kind,
        period_steps=period_steps,
        step_at=step_at,
        names=names,
    )
    meta = {
        "phantom": name,
        "fine_grid": "phantom evaluated analytically" if oversample > 1 else None,
        "cardiac_state": cardiac_state,
        "supersample": supersample,
        "schedule_kind": schedule_kind,
        "period_steps": period_steps if schedule_kind == "periodic" else None,
        "step_at_views": list(step_at) if schedule_kind == "step" else None,
    }
    sim = simulate_acquisition(
        objects,
        geometry,
        projector_for=projector_for,
        schedule=schedule,
        counts_heart=counts_heart,
        counts_total=counts_total,
        scatter=scatter,
        noise=noise,
        seed=seed,
        metadata=meta,
        oversample=oversample,
        measured=measured,
        progress=progress,
    )
    return PhantomAcquisition(simulated=sim, schedule=schedule, baseline_center_mm=baseline_com)


# --------------------------------------------------------------------------- forward models
#: Names of the two forward models, as the sidecar's ``projector`` records them.
SPECT_PROJECTOR = "gcomreg.system.projector.SpectProjector"
RAY_PROJECTOR = "gcomreg.simulate.raytrace.RayProjector"


def spect_projector_factory(geometry: AcquisitionGeometry) -> ProjectorFactory:
    """The reconstruction's SPECT projector for ``geometry``, one per μ-map; all share rotations
    and kernels. (Imported when used: ``simulate phantom`` needs no projector.)"""
    from gcomreg.system.projector import SpectProjector

    base = SpectProjector(geometry)
    return lambda mu: cast(Projector, base.with_mu_map(mu.data))


def ray_projector_factory(geometry: AcquisitionGeometry, *, oversample: int) -> ProjectorFactory:
    """The independent ray-driven projector of the ``oversample``-times finer grid."""
    from gcomreg.simulate.raytrace import RayProjector

    base = RayProjector(geometry, oversample=oversample)
    return lambda mu: cast(Projector, base.with_mu_map(mu.data))


def forward_model(geometry: AcquisitionGeometry, *, oversample: int = 1) -> tuple[ProjectorFactory, str]:
    """The projector factory of a simulation and its name: the reconstruction's own projector
    (:func:`spect_projector_factory`) for ``oversample = 1``, else the ray-driven projector of the
    K-times finer grid (:func:`ray_projector_factory`), a forward model independent of the
    reconstruction's."""
    if oversample == 1:
        return spect_projector_factory(geometry), SPECT_PROJECTOR
    return ray_projector_factory(geometry, oversample=oversample), RAY_PROJECTOR


# --------------------------------------------------------------------------- exact steps from data
def _full_circle_step_deg(geometry: AcquisitionGeometry) -> float:
    """The angle (deg) between successive views of a circular orbit of equally spaced views over
    360° (one head); refused otherwise."""
    a = np.asarray(geometry.angles_deg, dtype=np.float64)
    n = a.size
    if n < 2 or len(set(geometry.head)) != 1:
        raise InputError("a view shift needs one head and at least two views")
    step = ((a[1] - a[0] + 180.0) % 360.0) - 180.0
    expect = (a[0] + step * np.arange(n)) % 360.0
    if not np.allclose(((a - expect + 180.0) % 360.0) - 180.0, 0.0, atol=1e-6) or not np.isclose(abs(step) * n, 360.0):
        raise InputError("a view shift needs equally spaced views over exactly 360°")
    if not np.allclose(geometry.radius_mm, geometry.radius_mm[0]):
        raise InputError("a view shift needs a circular orbit (one radius of rotation)")
    return float(step)


def view_shift_motion(geometry: AcquisitionGeometry, *, views: int, rows: int) -> RigidMotion:
    """The rigid motion (reference point → moved point, world mm) that shifting the views by
    ``views`` and the rows by ``rows`` makes (:func:`view_shift_step`): a rotation about the scanner
    axis (world z through x = y = 0) by ``views`` times the angle between views, then a translation
    of ``rows`` bins along z."""
    step = _full_circle_step_deg(geometry)
    return RigidMotion.from_euler((0.0, 0.0, views * step), translation_mm=(0.0, 0.0, rows * geometry.bin_mm))


def view_shift_step(data: ProjectionData, steps: Sequence[tuple[int, int, int]]) -> ProjectionData:
    """An acquisition in which the object moves, made exactly from a motion-free one.

    For a circular orbit of equally spaced views over 360°, the object rotated about the scanner
    axis by a whole number ``k`` of views is the acquisition with its views shifted by ``k``
    (view ``i`` holds view ``i + k``), and a translation along the axis by a whole number ``r`` of
    rows is a shift of the rows (the rows that enter are empty: the object moves that far out of
    the field of view). ``steps`` holds ``(first_view, k, r)``: from ``first_view`` on, the views
    come from the copy shifted by ``k`` views and ``r`` rows (absolute states, not increments);
    :func:`view_shift_motion` gives each state's motion. Every window is shifted alike, so
    whatever physics made the data (Monte Carlo scatter, attenuation, the collimator) stays intact.
    """
    g = data.geometry
    _full_circle_step_deg(g)
    out: dict[str, NDArray[np.float32]] = {}
    for name, y in data.windows.items():
        moved = np.array(y, dtype=np.float32, copy=True)
        for first, k, r in steps:
            if not 0 < first < g.n_views:
                raise InputError(f"a step at view {first}: the views are 0 to {g.n_views - 1}")
            if abs(r) >= g.n_v:
                raise InputError(f"a shift of {r} rows leaves nothing of {g.n_v}")
            shifted = np.roll(y, -k, axis=0)
            if r > 0:
                shifted = np.concatenate([np.zeros_like(shifted[:, :, :r]), shifted[:, :, :-r]], axis=2)
            elif r < 0:
                shifted = np.concatenate([shifted[:, :, -r:], np.zeros_like(shifted[:, :, :-r])], axis=2)
            moved[first:] = shifted[first:]
        out[name] = moved
    meta = dict(data.metadata)
    meta["view_shift_steps"] = [list(st) for st in steps]
    return ProjectionData(geometry=g, windows=out, metadata=meta)
