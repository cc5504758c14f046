"""A dynamic brain-like PET phantom with head motion, simulated in the image domain (pure numpy/scipy).

What it is, and what it is not
------------------------------
* **Anatomy** (reference pose, world mm RAS+: +x the patient's right, +y anterior, +z superior): a
  head of scalp and soft tissue (an ellipsoid, a face in front of it, a neck below it), the skull,
  an outer layer of cerebrospinal fluid (CSF), a cortical grey-matter shell, white matter, deep grey
  nuclei (striatum, thalamus), the lateral ventricles, the cerebellum and the brain stem, the carotid
  arteries in the neck and the superior sagittal sinus. Each is an analytic solid from
  :mod:`gcomreg.simulate.phantoms` (ellipsoids, elliptic cylinders), painted in order (a later region replaces
  an earlier one where they overlap), with partial volume by sub-sampling the voxels at the edges.
  The neck goes on below the grid, so the axial field of view cuts it, as in a real head PET.
* **Tracer** (FDG-like): a plasma input function (Feng et al. 1993) and, per tissue, a two-tissue
  compartment model (``K1, k2, k3``, ``k4 = 0``) plus a blood volume fraction ``vB``; the arteries
  and the sinus hold whole blood. Early frames are therefore perfusion- and blood-dominated (the
  bolus in the carotids and the sinus, grey matter by its ``K1``), late frames uptake-dominated
  (grey matter bright, white matter about half, CSF and bone dark). Frame values are the time
  averages of the curves over the frame, decay-corrected (Bq/mL, see *counts* below).
* **Motion**: each frame is the phantom at that frame's pose (a slow drift plus a few sudden jumps
  of a few degrees and millimetres, :func:`head_motion`); motion *within* a frame is not modelled.
* **Scanner** (image domain, not PET physics): the frame's counts are drawn as Poisson numbers per
  voxel of the phantom at its pose (partial-volume activity × the frame's decay factor), then
  blurred by the scanner's resolution (Gaussian, ``fwhm_mm``, default 4.5 mm), so the noise is
  correlated over the resolution element as in a reconstruction. There are no sinograms, no
  attenuation or scatter, no reconstruction: a reconstruction's noise is higher than this at the
  same counts (OSEM amplifies it), so accuracies measured here are optimistic. PET physics is a
  later step.
* **Counts and units**: the phantom's scanner detects every decay it sees (sensitivity 1), so a
  frame's image values ``C`` (Bq/mL, decay-corrected to the scan start) give back its counts as
  ``Σ C · voxel mL · duration s × decay factor`` — what :func:`gcomreg.estimate.frames.frame_counts`
  computes from an image. ``total_counts`` scales the whole scan.

Grids: ``gcomreg.geometry.image_affine(shape, voxel_mm)`` (cubic voxels centred on the world
origin), by default a 256 mm cube (64³ → 4 mm, 128³ → 2 mm voxels).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import Progress, progress_or_noop
from gcomreg.errors import InputError
from gcomreg.geometry import fwhm_to_sigma, image_affine
from gcomreg.motion import RigidMotion
from gcomreg.simulate.phantoms import Ellipsoid, EllipticCylinder
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = [
    "BRAIN_FOV_MM",
    "BRAIN_REGIONS",
    "DEFAULT_PROTOCOL",
    "F18_HALF_LIFE_S",
    "HEAD_CENTER_MM",
    "KINETICS",
    "BrainPetSeries",
    "Kinetics",
    "Region",
    "frame_times",
    "head_motion",
    "kinetic_tacs",
    "plasma_input",
    "region_fractions",
    "simulate_brain_pet",
]

#: Edge of the default grid's cube (mm): 64³ → 4 mm voxels, 128³ → 2 mm.
BRAIN_FOV_MM = 256.0
#: Half-life of fluorine-18 (s).
F18_HALF_LIFE_S = 109.77 * 60.0
#: Centre of the brain (world mm, reference pose): the centre of the rotations of :func:`head_motion`.
HEAD_CENTER_MM = (0.0, 0.0, 15.0)
#: The default frame protocol: (number of frames, duration in s), 30 frames over 75 min.
DEFAULT_PROTOCOL: tuple[tuple[int, float], ...] = ((6, 10.0), (4, 30.0), (4, 60.0), (4, 120.0), (12, 300.0))

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_ALONG_Y = (_X, _Z, _Y)  # a cylinder whose axis is world y


@dataclass(frozen=True)
class Kinetics:
    """A two-tissue compartment model with ``k4 = 0`` (FDG-like): ``K1`` (mL/min/mL), ``k2``,
    ``k3`` (1/min) and the blood volume fraction ``vB``. ``blood=True``: the region is whole blood
    (its curve is the input function)."""

    K1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    vB: float = 0.0
    blood: bool = False


#: Kinetics per tissue class (typical FDG values in human brain; scalp, bone and CSF low).
KINETICS: dict[str, Kinetics] = {
    "grey": Kinetics(0.102, 0.130, 0.062, 0.04),
    "deep_grey": Kinetics(0.110, 0.130, 0.070, 0.05),
    "cerebellum": Kinetics(0.090, 0.120, 0.050, 0.05),
    "white": Kinetics(0.054, 0.109, 0.045, 0.02),
    "csf": Kinetics(0.002, 0.050, 0.0, 0.0),
    "soft": Kinetics(0.030, 0.150, 0.020, 0.03),
    "bone": Kinetics(0.010, 0.100, 0.010, 0.01),
    "blood": Kinetics(blood=True),
}


@dataclass(frozen=True)
class Region:
    """One painted region: ``name``, its solid (reference pose, world mm) and its tissue class (a
    key of :data:`KINETICS`)."""

    name: str
    shape: Ellipsoid | EllipticCylinder
    tissue: str


#: The head in painting order (label value = position + 1; 0 is air).
BRAIN_REGIONS: tuple[Region, ...] = (
    Region("scalp", Ellipsoid((0.0, 0.0, 10.0), (78.0, 98.0, 105.0)), "soft"),
    Region("neck", EllipticCylinder((0.0, -10.0, -120.0), (52.0, 58.0), 90.0), "soft"),
    Region("face", Ellipsoid((0.0, 50.0, -45.0), (55.0, 48.0, 58.0)), "soft"),
    Region("skull", Ellipsoid((0.0, 0.0, 14.0), (72.0, 92.0, 93.0)), "bone"),
    Region("csf", Ellipsoid((0.0, 0.0, 16.0), (67.0, 87.0, 86.0)), "csf"),
    Region("grey_matter", Ellipsoid((0.0, 0.0, 17.0), (65.0, 85.0, 83.0)), "grey"),
    Region("white_matter", Ellipsoid((0.0, 2.0, 20.0), (58.0, 77.0, 73.0)), "white"),
    Region("cerebellum", Ellipsoid((0.0, -52.0, -38.0), (46.0, 30.0, 24.0)), "cerebellum"),
    Region("brain_stem", EllipticCylinder((0.0, -22.0, -45.0), (12.0, 14.0), 32.0), "white"),
    Region("striatum_right", Ellipsoid((20.0, 12.0, 12.0), (8.0, 16.0, 12.0)), "deep_grey"),
    Region("striatum_left", Ellipsoid((-20.0, 12.0, 12.0), (8.0, 16.0, 12.0)), "deep_grey"),
    Region("thalamus_right", Ellipsoid((9.0, -12.0, 8.0), (8.0, 13.0, 9.0)), "deep_grey"),
    Region("thalamus_left", Ellipsoid((-9.0, -12.0, 8.0), (8.0, 13.0, 9.0)), "deep_grey"),
    Region("ventricle_right", Ellipsoid((8.0, 2.0, 28.0), (5.0, 30.0, 9.0)), "csf"),
    Region("ventricle_left", Ellipsoid((-8.0, 2.0, 28.0), (5.0, 30.0, 9.0)), "csf"),
    Region("carotid_right", EllipticCylinder((24.0, 12.0, -125.0), (4.0, 4.0), 95.0), "blood"),
    Region("carotid_left", EllipticCylinder((-24.0, 12.0, -125.0), (4.0, 4.0), 95.0), "blood"),
    Region("sagittal_sinus", EllipticCylinder((0.0, -8.0, 100.5), (4.0, 3.0), 70.0, _ALONG_Y), "blood"),
)


def frame_times(protocol: Sequence[tuple[int, float]] = DEFAULT_PROTOCOL) -> FrameTimes:
    """Back-to-back frames from t = 0: ``protocol`` is ``(count, duration s)`` blocks.

    >>> frame_times(((2, 10.0), (1, 60.0))).start_s.tolist()
    [0.0, 10.0, 20.0]
    """
    durations = [float(d) for n, d in protocol for _ in range(int(n))]
    if not durations:
        raise InputError("the frame protocol holds no frame")
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    return FrameTimes(starts, np.asarray(durations))


def plasma_input(t_s: ArrayLike, *, delay_s: float = 20.0) -> NDArray[np.float64]:
    """Feng et al. (1993)'s FDG plasma input (kBq/mL) at times ``t_s`` (s after the scan start;
    the bolus arrives ``delay_s`` later): ``(A1 τ − A2 − A3) e^{−λ1 τ} + A2 e^{−λ2 τ} + A3 e^{−λ3 τ}``
    with ``τ`` in minutes after arrival, 0 before."""
    tau = (np.asarray(t_s, dtype=np.float64) - delay_s) / 60.0
    a1, a2, a3 = 851.1225, 21.8798, 20.8113
    l1, l2, l3 = 4.133859, 0.01043449, 0.1190996
    tp = np.maximum(tau, 0.0)
    cp = (a1 * tp - a2 - a3) * np.exp(-l1 * tp) + a2 * np.exp(-l2 * tp) + a3 * np.exp(-l3 * tp)
    return np.where(tau > 0, cp, 0.0)


def kinetic_tacs(t_s: NDArray[np.float64], *, delay_s: float = 20.0) -> dict[str, NDArray[np.float64]]:
    """The concentration (kBq/mL, decay-corrected) of every tissue class of :data:`KINETICS` on the
    uniform time grid ``t_s`` (s, from 0): ``(1 − vB)·C_T + vB·C_p`` with
    ``C_T = C_p ⊗ K1/(k2+k3)·(k3 + k2·e^{−(k2+k3)t})``."""
    dt_min = float(t_s[1] - t_s[0]) / 60.0
    cp = plasma_input(t_s, delay_s=delay_s)
    t_min = (t_s - t_s[0]) / 60.0
    out = {}
    for name, k in KINETICS.items():
        if k.blood:
            out[name] = cp
            continue
        kk = k.k2 + k.k3
        irf = k.K1 / kk * (k.k3 + k.k2 * np.exp(-kk * t_min)) if kk > 0 else np.full_like(t_min, k.K1)
        ct = np.convolve(cp, irf)[: len(t_s)] * dt_min
        out[name] = (1.0 - k.vB) * ct + k.vB * cp
    return out


def _frame_integrals(
    times: FrameTimes, *, half_life_s: float, delay_s: float, step_s: float = 0.5
) -> tuple[dict[str, NDArray[np.float64]], dict[str, NDArray[np.float64]]]:
    """Per tissue class: the frame means of the curves (decay-corrected), and their frame integrals
    of the decaying activity (kBq·s/mL, what the counts follow)."""
    end = float(times.end_s[-1])
    t = np.arange(0.0, end + 2 * step_s, step_s, dtype=np.float64)
    curves = kinetic_tacs(t, delay_s=delay_s)
    decay = np.exp(-math.log(2.0) * t / half_life_s)
    means: dict[str, NDArray[np.float64]] = {}
    decayed: dict[str, NDArray[np.float64]] = {}
    for name, c in curves.items():
        for target, values in ((means, c), (decayed, c * decay)):
            cum = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * step_s)])
            a = np.interp(times.start_s, t, cum)
            b = np.interp(times.end_s, t, cum)
            target[name] = (b - a) / times.duration_s if target is means else b - a
    return means, decayed


def head_motion(
    times: FrameTimes,
    *,
    seed: int | Sequence[int],
    drift_deg: float = 1.5,
    drift_mm: float = 2.0,
    jumps: int = 3,
    jump_deg: tuple[float, float] = (2.0, 4.0),
    jump_mm: tuple[float, float] = (2.0, 5.0),
    center_mm: Sequence[float] = HEAD_CENTER_MM,
) -> list[RigidMotion]:
    """The head's pose in every frame (reference pose → frame pose, world mm), about ``center_mm``.

    A slow drift grows linearly from the identity at t = 0 to ``drift_deg`` / ``drift_mm`` (random
    directions) at the scan's end; ``jumps`` sudden moves at random times (uniform after the first
    minute) each add a rotation of ``jump_deg`` (uniform in the range; about a random axis leaning
    towards the left–right axis, as nodding is the commonest head motion) and a translation of
    ``jump_mm``. A frame takes the pose at its mid-time.
    """
    rng = np.random.default_rng(seed)

    def unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return v / np.linalg.norm(v)

    drift_axis = unit(rng.normal(size=3) * np.array([2.0, 1.0, 1.0]))
    drift_dir = unit(rng.normal(size=3))
    end = float(times.end_s[-1])
    jump_t = np.sort(rng.uniform(min(60.0, 0.5 * end), end, size=jumps))
    jump_rot = [
        unit(rng.normal(size=3) * np.array([2.0, 1.0, 1.0])) * math.radians(rng.uniform(*jump_deg))
        for _ in range(jumps)
    ]
    jump_tr = [unit(rng.normal(size=3)) * rng.uniform(*jump_mm) for _ in range(jumps)]
    c = np.asarray(center_mm, dtype=np.float64)
    out = []
    for t in times.mid_s:
        f = float(t) / end
        rotvec = drift_axis * math.radians(drift_deg) * f
        tr = drift_dir * drift_mm * f
        for tj, rj, dj in zip(jump_t, jump_rot, jump_tr, strict=True):
            if t >= tj:
                rotvec = rotvec + rj
                tr = tr + dj
        out.append(RigidMotion.from_rotation_vector(rotvec, center_mm=c, translation_mm=tr))
    return out


def _owner(points_mm: NDArray[np.float64], regions: Sequence[Region]) -> NDArray[np.int16]:
    """Painting order over ``(3, n)`` reference points: 0 in air, else 1 + the region's index."""
    out = np.zeros(points_mm.shape[1], dtype=np.int16)
    lo, hi = points_mm.min(axis=1), points_mm.max(axis=1)
    for r, reg in enumerate(regions):
        blo, bhi = reg.shape.bounds_mm()
        if np.any(bhi < lo) or np.any(blo > hi):
            continue
        out[reg.shape.contains(points_mm)] = r + 1
    return out


def region_fractions(
    shape: tuple[int, int, int],
    affine: NDArray[np.float64],
    *,
    motion: RigidMotion | None = None,
    regions: Sequence[Region] = BRAIN_REGIONS,
    supersample: int = 3,
    chunk_points: int = 1 << 17,
) -> NDArray[np.float32]:
    """Fraction (0..1) of every voxel that each region fills, ``(len(regions), *shape)``, with the
    head moved by ``motion`` (reference → pose). Voxels whose 3×3×3 neighbourhood of centres has one
    owner are uniform; the others are sub-sampled ``supersample³`` times."""
    m = RigidMotion.identity() if motion is None else motion
    to_ref = m.inverse().matrix @ np.asarray(affine, dtype=np.float64)
    a, t = to_ref[:3, :3], to_ref[:3, 3]
    nx, ny, nz = shape
    n_r = len(regions)

    def world(i: NDArray[np.float64], j: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([a[r, 0] * i + a[r, 1] * j + a[r, 2] * k + t[r] for r in range(3)])

    owner = np.empty(shape, dtype=np.int16)
    jj, kk = (g.reshape(-1).astype(np.float64) for g in np.indices((ny, nz)))
    rows = max(1, chunk_points // (ny * nz))
    for i0 in range(0, nx, rows):
        i1 = min(nx, i0 + rows)
        ii = np.repeat(np.arange(i0, i1, dtype=np.float64), ny * nz)
        owner[i0:i1] = _owner(world(ii, np.tile(jj, i1 - i0), np.tile(kk, i1 - i0)), regions).reshape(i1 - i0, ny, nz)
    frac = np.zeros((n_r + 1, nx * ny * nz), dtype=np.float32)
    flat = owner.reshape(-1)
    edge = ndi.maximum_filter(owner, size=3, mode="nearest") != ndi.minimum_filter(owner, size=3, mode="nearest")
    uniform = np.flatnonzero(~edge.reshape(-1))
    frac[flat[uniform], uniform] = 1.0
    todo = np.flatnonzero(edge.reshape(-1))
    k = int(supersample)
    o = (np.arange(k) + 0.5) / k - 0.5
    offs = np.stack(np.meshgrid(o, o, o, indexing="ij"), axis=-1).reshape(-1, 3)
    k3 = k**3
    per = max(1, chunk_points // k3)
    for s0 in range(0, todo.size, per):
        ids = todo[s0 : s0 + per]
        vi, vj, vk = (np.asarray(v, dtype=np.float64)[:, None] for v in np.unravel_index(ids, shape))
        pts = world((vi + offs[:, 0]).reshape(-1), (vj + offs[:, 1]).reshape(-1), (vk + offs[:, 2]).reshape(-1))
        own = _owner(pts, regions).reshape(ids.size, k3)
        counts = np.bincount(
            (np.arange(ids.size)[:, None] * (n_r + 1) + own).reshape(-1), minlength=ids.size * (n_r + 1)
        )
        frac[:, ids] = (counts.reshape(ids.size, n_r + 1).T / k3).astype(np.float32)
    return frac[1:].reshape(n_r, nx, ny, nz)


@dataclass(frozen=True)
class BrainPetSeries:
    """A simulated dynamic brain PET series (see the module docstring).

    ``frames``: one :class:`~gcomreg.volume.Volume` per frame (Bq/mL, decay-corrected, on one
    grid, ``fov=None``: the grid box); ``times``; ``motions[k]``: the true pose of frame ``k``
    (reference pose → frame pose, world mm); ``counts[k]``: the counts drawn in frame ``k`` (on the
    grid); ``labels``: the region of largest fraction per voxel at the reference pose (0 air, else
    1 + the index in :data:`BRAIN_REGIONS`); ``region_tacs[name][k]``: the noise-free, motion-free
    frame mean of each region's tissue (Bq/mL); ``seed``/``motion_seed``: the Poisson and motion
    seeds."""

    frames: tuple[Volume, ...]
    times: FrameTimes
    motions: tuple[RigidMotion, ...]
    counts: tuple[float, ...]
    labels: Volume
    region_tacs: dict[str, tuple[float, ...]]
    fwhm_mm: float
    half_life_s: float
    total_counts: float
    seed: int | None
    motion_seed: int | None

    @property
    def label_names(self) -> dict[int, str]:
        """Label value → region name (0: air)."""
        return {0: "air", **{i + 1: r.name for i, r in enumerate(BRAIN_REGIONS)}}


def simulate_brain_pet(
    *,
    size: int = 64,
    voxel_mm: float | None = None,
    protocol: Sequence[tuple[int, float]] = DEFAULT_PROTOCOL,
    motion: bool = True,
    motions: Sequence[RigidMotion] | None = None,
    seed: int | None = 0,
    motion_seed: int | None = None,
    total_counts: float = 3e8,
    fwhm_mm: float = 4.5,
    half_life_s: float = F18_HALF_LIFE_S,
    delay_s: float = 20.0,
    supersample: int = 3,
    progress: Progress | None = None,
) -> BrainPetSeries:
    """Simulate the dynamic brain PET series of the module docstring on a ``size³`` grid.

    ``voxel_mm`` defaults to ``256 / size``. ``motion=False`` keeps every frame at the reference
    pose (the motion-free series); ``motions`` gives the poses instead of :func:`head_motion`'s
    (drawn with ``motion_seed``, default ``seed``). ``total_counts`` are the counts of the whole
    scan on the grid, shared among the frames by their decaying activity; ``seed=None`` is
    noise-free (the expected images). ``fwhm_mm`` is the scanner's resolution.
    """
    if not (isinstance(size, int | np.integer) and size >= 8):
        raise InputError(f"the grid size must be an integer of at least 8, got {size!r}")
    vox = BRAIN_FOV_MM / size if voxel_mm is None else float(voxel_mm)
    if not (math.isfinite(vox) and vox > 0):
        raise InputError(f"the voxel size must be a positive number of mm, got {voxel_mm!r}")
    if not (math.isfinite(total_counts) and total_counts > 0):
        raise InputError(f"total counts must be a positive number, got {total_counts!r}")
    if not (math.isfinite(fwhm_mm) and fwhm_mm >= 0):
        raise InputError(f"the resolution FWHM must be >= 0 mm, got {fwhm_mm!r}")
    times = frame_times(protocol)
    n = len(times)
    report = progress_or_noop(progress)
    ms: int | None = None
    if motions is not None:
        poses = tuple(motions)
        if len(poses) != n:
            raise InputError(f"{len(poses)} poses for {n} frames")
    elif motion:
        ms = seed if motion_seed is None else motion_seed
        ms = 0 if ms is None else int(ms)
        poses = tuple(head_motion(times, seed=ms))
    else:
        poses = tuple(RigidMotion.identity() for _ in range(n))
    shape = (int(size),) * 3
    affine = image_affine(shape, vox)
    means, decayed = _frame_integrals(times, half_life_s=half_life_s, delay_s=delay_s)
    tissue = [r.tissue for r in BRAIN_REGIONS]
    # per frame and region: the decaying activity integral (what the counts follow) and the mean
    act_int = np.array([[decayed[t][k] for t in tissue] for k in range(n)])  # (n, regions), kBq·s/mL
    ml = vox**3 / 1000.0
    rng = np.random.default_rng(seed) if seed is not None else None
    sigma_vox = fwhm_to_sigma(fwhm_mm) / vox
    cache: dict[bytes, NDArray[np.float32]] = {}
    expected_total = []
    fracs_per_frame = []
    for k, pose in enumerate(poses):
        key = np.round(pose.matrix, 9).tobytes()
        if key not in cache:
            cache[key] = region_fractions(shape, affine, motion=pose, supersample=supersample)
        fracs_per_frame.append(key)
        expected_total.append(float(np.tensordot(act_int[k], cache[key].sum(axis=(1, 2, 3)), axes=1)) * ml)
        report("phantom poses", 0.5 * (k + 1) / n)
    scale = total_counts / float(np.sum(expected_total))  # counts per (kBq·s) in the grid
    frames, counts = [], []
    for k in range(n):
        fr = cache[fracs_per_frame[k]]
        expected = np.tensordot(act_int[k], fr, axes=1).astype(np.float64) * (ml * scale)  # counts per voxel
        drawn = rng.poisson(expected).astype(np.float64) if rng is not None else expected
        counts.append(float(drawn.sum()))
        if sigma_vox > 0:
            drawn = ndi.gaussian_filter(drawn, sigma_vox, mode="constant")
        # counts → decay-corrected Bq/mL: a detector of sensitivity 1 (module docstring)
        df = _decay_mean(times, k, half_life_s)
        conc = drawn / (ml * float(times.duration_s[k]) * df)
        frames.append(Volume(conc.astype(np.float32), affine))
        report("frames", (k + 1) / n)
    labels_frac = region_fractions(shape, affine, supersample=supersample)
    air = 1.0 - labels_frac.sum(axis=0)
    lab = np.argmax(np.concatenate([air[None], labels_frac]), axis=0).astype(np.float32)
    # noise-free region means: an image value is counts / (mL · s · decay), i.e. scale · C (kBq/mL)
    tacs = {r.name: tuple(float(means[r.tissue][k] * scale) for k in range(n)) for r in BRAIN_REGIONS}
    return BrainPetSeries(
        frames=tuple(frames),
        times=times,
        motions=poses,
        counts=tuple(counts),
        labels=Volume(lab, affine),
        region_tacs=tacs,
        fwhm_mm=float(fwhm_mm),
        half_life_s=float(half_life_s),
        total_counts=float(total_counts),
        seed=None if seed is None else int(seed),
        motion_seed=ms if motion and motions is None else None,
    )


def _decay_mean(times: FrameTimes, k: int, half_life_s: float) -> float:
    """Mean of the decay factor ``e^{−λt}`` over frame ``k``."""
    lam = math.log(2.0) / half_life_s
    a, d = float(times.start_s[k]), float(times.duration_s[k])
    return math.exp(-lam * a) * (1.0 - math.exp(-lam * d)) / (lam * d)
