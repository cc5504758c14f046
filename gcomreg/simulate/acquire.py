"""Front doors of the simulated SPECT acquisitions: one call from a phantom's name, or from
images, to the projections with their schedule and a tracker's poses.

``gcomreg simulate acquisition`` and ``gcomreg simulate project`` are parse → one call here →
write; a script calls the same functions::

    >>> from gcomreg.simulate.acquire import CountSettings, Orbit, acquire_phantom
    >>> acq = acquire_phantom("mcat", size=16, supersample=1, orbit=Orbit(n_views=6), counts=CountSettings(seed=1))
    >>> acq.schedule_kind, acq.tracker.names, acq.simulated.projections.photopeak.shape
    ('alternating', ('config1', 'config2'), (6, 16, 16))

Pure numpy (no file I/O, no click): the caller reads the inputs and writes the projections,
the schedule (gcomreg-schedule/1) and the tracker's motion file (gcomreg-motion/1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from gcomreg._helpers import Progress
from gcomreg.errors import InputError
from gcomreg.fov import FieldOfView
from gcomreg.geometry import AcquisitionGeometry
from gcomreg.motion import RigidMotion
from gcomreg.schedule import MotionSchedule
from gcomreg.simulate.acquisition import (
    DEFAULT_COUNTS_HEART,
    ObjectState,
    ScatterModel,
    SimulatedAcquisition,
    acquisition_geometry,
    check_orbit_clearance,
    forward_model,
    image_detector,
    phantom_geometry,
    replicate_state,
    simulate_acquisition,
    simulate_phantom_acquisition,
    tracker_motions,
    tracker_seed,
    unique_state_names,
)
from gcomreg.simulate.phantoms import DEFAULT_FOV_MM, PAPER_SCHEDULES, PhantomImages, make_phantom, paper_states
from gcomreg.volume import Volume, center_of_mass_mm, check_same_grid

__all__ = [
    "DEFAULT_COUNTS",
    "CountSettings",
    "Orbit",
    "PhantomAcquisitionResult",
    "PhantomAtPose",
    "TrackerPoses",
    "acquire_images",
    "acquire_phantom",
    "check_step_views",
    "phantom_at_pose",
]

#: How the motion states follow one another in time (:func:`gcomreg.simulate.acquisition.orbit_schedule`).
ScheduleKind = Literal["alternating", "periodic", "step"]
SCHEDULE_KINDS: tuple[ScheduleKind, ...] = ("alternating", "periodic", "step")


@dataclass(frozen=True)
class Orbit:
    """A step-and-shoot circular orbit: ``n_views`` per head over ``arc_deg`` (deg) per head,
    ``heads`` on adjacent arcs, the first view at gantry angle ``start_deg`` (deg; 0 = detector
    anterior), the collimator face ``radius_mm`` (mm) from the rotation axis. ``None``: the paper's
    orbit of the phantom (:data:`gcomreg.simulate.phantoms.PAPER_ORBITS`), or for images 60 views over
    180° from 0° with one head."""

    n_views: int | None = None
    arc_deg: float | None = None
    heads: int | None = None
    start_deg: float | None = None
    radius_mm: float = 250.0

    def for_phantom(self, name: str, *, size: int, voxel_mm: float | None) -> AcquisitionGeometry:
        """The geometry of phantom ``name`` on an N³ grid (``size``) of ``voxel_mm`` voxels."""
        return phantom_geometry(
            name,
            size=size,
            voxel_mm=voxel_mm,
            n_views=self.n_views,
            arc_deg=self.arc_deg,
            heads=self.heads,
            start_deg=self.start_deg,
            radius_mm=self.radius_mm,
        )

    def for_image(self, volume: Volume) -> AcquisitionGeometry:
        """The geometry whose image grid is ``volume``'s (a SPECT image grid)."""
        return acquisition_geometry(
            **image_detector(volume),
            n_views=60 if self.n_views is None else self.n_views,
            arc_deg=180.0 if self.arc_deg is None else self.arc_deg,
            heads=1 if self.heads is None else self.heads,
            start_deg=0.0 if self.start_deg is None else self.start_deg,
            radius_mm=self.radius_mm,
        )


@dataclass(frozen=True)
class CountSettings:
    """How a simulated acquisition is counted: the count level, the scatter and the Poisson noise
    (:func:`acquire_phantom` and :func:`acquire_images` take one as ``counts=``; the CLI's
    ``--counts-heart``, ``--counts-total``, ``--scatter-model`` …, ``--noise-free`` and ``--seed`` build one).

    Parameters
    ----------
    counts_heart : float or None
        Expected primary photopeak counts from the heart over all views (the paper's 1e6, 5e5 and
        1e5); the heart is then projected apart from the rest.
    counts_total : float or None
        Expected photopeak counts (primary + scatter) over all views, when ``counts_heart`` is
        ``None``. Neither: :func:`acquire_phantom` takes 1e6 from the heart
        (:data:`~gcomreg.simulate.acquisition.DEFAULT_COUNTS_HEART`); :func:`acquire_images` needs one.
    scatter : ScatterModel or None
        Scatter in the photopeak and the side windows (fraction, kernel FWHM in mm, windows in
        keV); ``None``: no scatter, the photopeak window only.
    noise : bool
        Draw Poisson counts; ``False``: the noise-free expectation.
    seed : int or None
        Seed of the Poisson draws (and of a simulated tracker's errors, a stream of its own);
        ``None`` with noise draws a fresh one, recorded in the metadata.
    """

    counts_heart: float | None = None
    counts_total: float | None = None
    scatter: ScatterModel | None = None
    noise: bool = True
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.counts_heart is not None and self.counts_total is not None:
            raise InputError("give the counts in the heart or the total counts, not both")

    def kwargs(self) -> dict[str, Any]:
        """The settings as keyword arguments of :func:`~gcomreg.simulate.acquisition.simulate_acquisition`
        and :func:`~gcomreg.simulate.acquisition.simulate_phantom_acquisition`."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: The counts settings where none are given (the fields' defaults).
DEFAULT_COUNTS = CountSettings()


@dataclass(frozen=True)
class TrackerPoses:
    """What a simulated optical tracker (a Polaris) reports for every motion state.

    ``measured[k]``: state ``k`` relative to state 0 (reference point → state point, world mm),
    each pose measured with Gaussian errors of ``rotation_sd_deg`` (deg) and
    ``translation_sd_mm`` (mm) per axis about ``center_mm``; ``truth[k]`` the exact motion;
    ``seed`` the seed of the errors (a stream of its own beside the Poisson noise's)."""

    names: tuple[str, ...]
    measured: tuple[RigidMotion, ...]
    truth: tuple[RigidMotion, ...]
    center_mm: tuple[float, float, float]
    rotation_sd_deg: float
    translation_sd_mm: float
    seed: list[int]

    def describe(self) -> dict[str, object]:
        """The measurement error, as a motion file records it."""
        return {
            "rotation_sd_deg": self.rotation_sd_deg,
            "translation_sd_mm": self.translation_sd_mm,
            "seed": self.seed,
            "model": "each pose measured with Gaussian errors; frame k = J_k T_k (J_0 T_0)^-1",
        }


@dataclass(frozen=True)
class PhantomAcquisitionResult:
    """A phantom's simulated acquisition (:func:`acquire_phantom`): the data, the schedule that
    ``recon-mc`` models, the tracker's poses, the states ``(name, reference → state)``, the
    schedule kind and the forward model's name (as the sidecar's ``projector`` records it)."""

    simulated: SimulatedAcquisition
    schedule: MotionSchedule
    tracker: TrackerPoses
    states: tuple[tuple[str, RigidMotion], ...]
    schedule_kind: ScheduleKind
    projector: str
    baseline_center_mm: NDArray[np.float64] = field(repr=False)


def check_step_views(kind: ScheduleKind, step_at: Sequence[int]) -> None:
    """A step schedule needs the time steps ``step_at`` at which the object moves; the other
    schedules take none."""
    if kind not in SCHEDULE_KINDS:
        raise InputError(f"schedule kind {kind!r}: one of {', '.join(SCHEDULE_KINDS)}")
    if kind == "step" and not step_at:
        raise InputError("a step schedule needs the time steps at which the object moves (step_at)")
    if kind != "step" and step_at:
        raise InputError(f"step_at (the views of the steps) is for a step schedule, not {kind}")


def acquire_phantom(
    name: str,
    *,
    states: Sequence[tuple[str, RigidMotion]] | None = None,
    schedule_kind: ScheduleKind | None = None,
    period_steps: int = 1,
    step_at: Sequence[int] = (),
    size: int = 64,
    voxel_mm: float | None = None,
    cardiac_state: Literal["ed", "es"] | None = None,
    supersample: int = 3,
    measured: tuple[int, int] | None = None,
    orbit: Orbit | None = None,
    counts: CountSettings = DEFAULT_COUNTS,
    oversample: int = 1,
    tracker_rotation_sd_deg: float = 0.0,
    tracker_translation_sd_mm: float = 0.0,
    progress: Progress | None = None,
) -> PhantomAcquisitionResult:
    """Acquire phantom ``name`` while it moves between motion states.

    Parameters
    ----------
    name
        ``mcat``, ``anthropomorphic`` or ``gated`` (:data:`gcomreg.simulate.phantoms.PHANTOM_NAMES`).
    states
        ``(name, reference → state motion)`` (world mm) of every state, the reference first;
        default the paper's states of the phantom. Names shared by two states become
        ``state0``, ``state1``, …
    schedule_kind, period_steps, step_at
        ``alternating`` (every state at every view), ``periodic`` (state ``(t // period_steps)
        mod n`` at time step ``t``) or ``step`` (the next state at each time step of
        ``step_at``, views per head from 0); default the paper's for the phantom.
    size, voxel_mm, cardiac_state, supersample, measured
        The grid (N³ voxels of ``voxel_mm`` mm, default 400/N), the gated phantom's phase, the
        sub-samples per axis in each voxel, and a measured detector ``(n_u, n_v)`` smaller
        than the body (:func:`gcomreg.simulate.acquisition.measured_detector`).
    orbit
        The orbit (:class:`Orbit`; default the paper's for the phantom).
    counts
        The counts (:class:`CountSettings`; 1e6 expected primary counts from the heart when it
        gives neither count), the scatter model, the Poisson noise and its seed.
    oversample
        K > 1: every state evaluated on a K-times finer grid and projected by the ray-driven
        projector (a forward model independent of the reconstruction's).
    tracker_rotation_sd_deg, tracker_translation_sd_mm
        The tracker's measurement error per axis (deg, mm; 0: exact).

    Returns
    -------
    PhantomAcquisitionResult
        The simulated data (their sidecar metadata records the states and the projector), the
        schedule, the tracker's poses, the states, the schedule kind and the projector's name.
    """
    orbit = Orbit() if orbit is None else orbit
    chosen = list(paper_states(name)) if states is None else list(states)
    if not chosen:
        raise InputError("a phantom acquisition needs at least one motion state")
    chosen = unique_state_names(chosen)
    kind: ScheduleKind = PAPER_SCHEDULES[name] if schedule_kind is None else schedule_kind  # type: ignore[assignment]
    check_step_views(kind, step_at)
    if counts.counts_heart is None and counts.counts_total is None:
        counts = replace(counts, counts_heart=DEFAULT_COUNTS_HEART)
    geometry = orbit.for_phantom(name, size=size, voxel_mm=voxel_mm)
    factory, projector_name = forward_model(geometry, oversample=oversample)
    acq = simulate_phantom_acquisition(
        name,
        chosen,
        geometry,
        projector_for=factory,
        schedule_kind=kind,
        period_steps=period_steps,
        step_at=step_at,
        cardiac_state=cardiac_state,
        supersample=supersample,
        **counts.kwargs(),
        oversample=oversample,
        measured=measured,
        progress=progress,
    )
    sim = acq.simulated
    jitter_seed = tracker_seed(sim.seed if sim.seed is not None else counts.seed)
    motions = [m for _, m in chosen]
    tracked = tracker_motions(
        motions,
        rotation_sd_deg=tracker_rotation_sd_deg,
        translation_sd_mm=tracker_translation_sd_mm,
        center_mm=acq.baseline_center_mm,
        seed=jitter_seed,
    )
    c = acq.baseline_center_mm
    tracker = TrackerPoses(
        names=tuple(n for n, _ in chosen),
        measured=tracked,
        truth=tuple(m.relative_to(motions[0]) for m in motions),
        center_mm=(float(c[0]), float(c[1]), float(c[2])),
        rotation_sd_deg=tracker_rotation_sd_deg,
        translation_sd_mm=tracker_translation_sd_mm,
        seed=jitter_seed,
    )
    sim.projections.metadata.update({"states": list(tracker.names), "projector": projector_name})
    return PhantomAcquisitionResult(
        simulated=sim,
        schedule=acq.schedule,
        tracker=tracker,
        states=tuple(chosen),
        schedule_kind=kind,
        projector=projector_name,
        baseline_center_mm=acq.baseline_center_mm,
    )


def acquire_images(
    activity: Volume,
    mu_map_cm: Volume,
    *,
    heart: Volume | None = None,
    orbit: Orbit | None = None,
    counts: CountSettings = DEFAULT_COUNTS,
    oversample: int = 1,
    metadata: Mapping[str, object] | None = None,
    progress: Progress | None = None,
) -> SimulatedAcquisition:
    """Project images of one motion state.

    Parameters
    ----------
    activity, mu_map_cm
        The activity (any unit) and the μ-map (cm⁻¹) on one SPECT image grid: n×n×m cubic voxels
        (mm) centred on the rotation axis; the detector has n×m bins of the voxel size.
    heart
        The heart's part of the activity, on the same grid (needed by ``counts.counts_heart``).
    orbit
        The orbit (:class:`Orbit`; default 60 views over 180° from 0°, one head).
    counts
        The counts (:class:`CountSettings`, which must give ``counts_heart`` or ``counts_total``),
        the scatter model, the Poisson noise and its seed.
    oversample
        K > 1: the images replicated onto a K-times finer grid (each voxel becomes K³ of its
        value) for the ray-driven projector; 1: the reconstruction's projector.
    metadata
        Extra keys for the projections' sidecar (which also records the projector's name).
    progress
        ``progress(stage, fraction)``, ``fraction`` in [0, 1].

    Returns
    -------
    SimulatedAcquisition
        The projections (counts per window, with the geometry and metadata), the noise-free
        expectation, the scale, the expected counts and the seed used.
    """
    if counts.counts_heart is None and counts.counts_total is None:
        raise InputError("give the counts: counts_heart (with the heart image) or counts_total")
    if counts.counts_heart is not None and heart is None:
        raise InputError("counts_heart needs the heart's part of the activity (heart)")
    check_same_grid(activity, mu_map_cm, what="activity and μ-map")
    if heart is not None:
        check_same_grid(activity, heart, what="activity and heart")
    orbit = Orbit() if orbit is None else orbit
    geometry = orbit.for_image(activity)
    check_orbit_clearance([activity, mu_map_cm], geometry)
    state = ObjectState(activity=activity, mu_map_cm=mu_map_cm, heart=heart)
    if oversample > 1:
        state = replicate_state(state, geometry, oversample=oversample)
    factory, projector_name = forward_model(geometry, oversample=oversample)
    meta: dict[str, object] = {
        **(metadata or {}),
        "projector": projector_name,
        "fine_grid": "voxel images replicated" if oversample > 1 else None,
    }
    return simulate_acquisition(
        [state],
        geometry,
        projector_for=factory,
        **counts.kwargs(),
        metadata=meta,
        oversample=oversample,
        progress=progress,
    )


@dataclass(frozen=True)
class PhantomAtPose:
    """A phantom evaluated at one pose (:func:`phantom_at_pose`): its images (with the field of
    view where the detector measures less than the body), the heart's part of the activity, the
    motion (reference point → moved point, world mm) and the activity's centre of mass in the
    reference pose (world mm), the centre a motion file describes the motion about."""

    images: PhantomImages
    heart: Volume
    motion: RigidMotion
    reference_center_mm: tuple[float, float, float]

    def describe(self, *, pose: str) -> dict[str, object]:
        """The phantom, its pose (named ``pose``) and its units, as the labels' sidecar records them."""
        ph = self.images
        return {
            "phantom": ph.name,
            "cardiac_state": ph.cardiac_state,
            "pose": pose,
            "supersample": ph.supersample,
            "activity_unit": ph.activity_unit,
            "motion_matrix": self.motion.matrix,
            "mu_unit": "cm^-1 at 140 keV",
            "description": ph.model.description,
        }


def phantom_at_pose(
    name: str,
    *,
    motion: RigidMotion | None = None,
    size: int = 64,
    voxel_mm: float | None = None,
    cardiac_state: Literal["ed", "es"] | None = None,
    supersample: int = 3,
    measured: tuple[int, int] | None = None,
    progress: Progress | None = None,
) -> PhantomAtPose:
    """Phantom ``name`` evaluated analytically at the pose ``motion`` (default the reference) on
    an N³ grid (``size``) of ``voxel_mm`` voxels (default 400/N mm), ``supersample`` sub-samples
    per axis in each voxel; the gated phantom at ``cardiac_state``. ``measured=(n_u, n_v)``:
    the grid the measured detector keeps (n_u × n_u × n_v voxels), the images carrying that
    field of view (the body continues beyond it)."""
    motion = RigidMotion.identity() if motion is None else motion
    bin_mm = DEFAULT_FOV_MM / size if voxel_mm is None else float(voxel_mm)
    shape: int | tuple[int, int, int] = size if measured is None else (measured[0], measured[0], measured[1])
    ph = make_phantom(
        name,
        size=shape,
        voxel_mm=bin_mm if measured is not None else voxel_mm,
        cardiac_state=cardiac_state,
        supersample=supersample,
        motion=motion,
        progress=progress,
    )
    if measured is not None:  # the field of view cuts the body: say where it was measured
        n_u, _, n_v = ph.activity.shape
        fov = FieldOfView(radius_mm=0.5 * n_u * bin_mm, z_range_mm=(-0.5 * n_v * bin_mm, 0.5 * n_v * bin_mm))
        ph = replace(ph, activity=ph.activity.with_fov(fov), mu_map_cm=ph.mu_map_cm.with_fov(fov))
    ref = motion.inverse().apply(center_of_mass_mm(ph.activity))
    return PhantomAtPose(
        images=ph,
        heart=ph.activity_of(organs=("heart",)),
        motion=motion,
        reference_center_mm=(float(ref[0]), float(ref[1]), float(ref[2])),
    )
