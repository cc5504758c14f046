"""Analytic phantoms for SPECT simulation, evaluated exactly at any rigid pose (pure numpy/scipy).

A phantom is an ordered list of **compartments** (body outline, lungs, spine, liver, heart
walls and cavities), each a simple analytic solid (ellipsoid, elliptical cylinder, capsule)
in the *reference* pose, with an activity concentration and a linear attenuation coefficient.
Compartments are painted in order: a later one replaces an earlier one where they overlap,
and every compartment after the first is clipped to the first (the body outline).

Motion convention (docs/conventions.md): a rigid motion ``M`` maps a reference point ``x`` to
``M·x``. The phantom moved by ``M`` has, at world point ``y``, the value of the reference
phantom at ``M⁻¹·y``: :func:`evaluate` maps every (sub-)sample point of the output grid back
through ``M⁻¹`` and evaluates the shape functions there. Nothing is resampled from a voxel
image, so a moved phantom is as exact as an unmoved one.

Partial volume: each voxel is split into ``K × K × K`` sub-samples (``supersample=K``, at
offsets ``(k + ½)/K − ½`` voxel along each axis) and a compartment's **fraction** in the voxel
is the share of the sub-samples it owns. Only voxels whose 3×3×3 neighbourhood of voxel
centres holds more than one compartment are sub-sampled (``adaptive=True``); the others are
uniform. This is exact for structures at least two voxels thick (all of ours at ≤ 12.5 mm
voxels); ``adaptive=False`` sub-samples every voxel.

Values and units
----------------
* ``activity`` — the mean activity concentration in the voxel, in the phantom's
  ``activity_unit``: relative (myocardium = 1) for ``mcat`` and ``gated``, MBq/mL for
  ``anthropomorphic`` (from the paper's mCi and the compartment volumes).
* ``mu`` — linear attenuation coefficient at 140 keV in **cm⁻¹**: soft tissue (and water,
  blood, liver, myocardium) 0.15, lung 0.05, bone 0.25, air 0.
* ``labels`` — the compartment that holds the largest fraction of the voxel, as the integer of
  :data:`LABELS` (the same number for the same compartment in every phantom; 0 = air).

Grids are ``gcomreg.geometry.image_affine(shape, voxel_mm)`` (cubic voxels centred on the
rotation axis, world mm RAS+: +x patient's right, +y anterior, +z superior), the grid the
reconstruction uses. Numbers, motions and the gated model: docs/phantoms.md.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import Progress, progress_or_noop
from gcomreg.errors import InputError
from gcomreg.geometry import image_affine
from gcomreg.motion import RigidMotion
from gcomreg.volume import Volume

__all__ = [
    "BONE_MU_CM",
    "DEFAULT_FOV_MM",
    "LABELS",
    "LUNG_MU_CM",
    "MCI_TO_MBQ",
    "PAPER_ORBITS",
    "PAPER_SCHEDULES",
    "PHANTOM_NAMES",
    "SOFT_TISSUE_MU_CM",
    "Capsule",
    "Compartment",
    "Ellipsoid",
    "EllipticCylinder",
    "PhantomImages",
    "PhantomModel",
    "anthropomorphic",
    "anthropomorphic_model",
    "compartment_volumes_ml",
    "evaluate",
    "gated",
    "gated_model",
    "heart_center_mm",
    "make_phantom",
    "mcat",
    "mcat_model",
    "paper_states",
]

#: Linear attenuation coefficients at 140 keV (cm⁻¹).
SOFT_TISSUE_MU_CM = 0.15
LUNG_MU_CM = 0.05
BONE_MU_CM = 0.25

#: 1 mCi in MBq.
MCI_TO_MBQ = 37.0

#: Label value of each compartment name, shared by all phantoms (0 = air, outside the body).
LABELS: dict[str, int] = {
    "air": 0,
    "body": 1,
    "lung_right": 2,
    "lung_left": 3,
    "spine": 4,
    "liver": 5,
    "rv_cavity": 6,
    "rv_wall": 7,
    "lv_cavity": 8,
    "lv_wall": 9,
}

PHANTOM_NAMES = ("mcat", "anthropomorphic", "gated")

#: The paper's orbits (per head: views, arc in degrees; heads; first gantry angle). MCAT: 60
#: views over 180°; anthropomorphic: two heads, 34 steps of 3° each over 102° (204° in total).
#: The arcs are the usual cardiac ones, centred on LAO 45° (gantry angle 315° in gcomreg's
#: convention, docs/conventions.md): 180° from LPO 45° (225°) to RAO 45°, and 204° from 213°.
#: The paper's acquisition schedule per phantom: every state at every view (MCAT, gated), or a
#: state per time step (the anthropomorphic phantom's periodic motion).
PAPER_SCHEDULES: dict[str, str] = {"mcat": "alternating", "gated": "alternating", "anthropomorphic": "periodic"}

#: Field of view of a phantom grid whose voxel size is not given (mm): N voxels of 400/N mm.
DEFAULT_FOV_MM = 400.0

PAPER_ORBITS: dict[str, dict[str, int | float]] = {
    "mcat": {"n_views": 60, "arc_deg": 180.0, "heads": 1, "start_deg": 225.0},
    "gated": {"n_views": 60, "arc_deg": 180.0, "heads": 1, "start_deg": 225.0},
    "anthropomorphic": {"n_views": 34, "arc_deg": 102.0, "heads": 2, "start_deg": 213.0},
}

Vec3 = tuple[float, float, float]
Axes = tuple[Vec3, Vec3, Vec3]  # the three local unit axes, in world coordinates
_WORLD_AXES: Axes = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


# --------------------------------------------------------------------------- shapes
def _local(points_mm: NDArray[np.float64], center: Vec3, axes: Axes) -> list[NDArray[np.float64]]:
    """Local coordinates of ``(3, n)`` points: the components of ``p − c`` along the three
    local axes (three contiguous ``(n,)`` arrays; axis-aligned axes cost no multiplication)."""
    d = [points_mm[i] - center[i] for i in range(3)]
    out = []
    for ax in axes:
        nz = [(i, a) for i, a in enumerate(ax) if a != 0.0]
        if len(nz) == 1 and nz[0][1] == 1.0:
            out.append(d[nz[0][0]])
            continue
        acc = d[nz[0][0]] * nz[0][1]
        for i, a in nz[1:]:
            acc += d[i] * a
        out.append(acc)
    return out


def _box(center: Vec3, axes: Axes, half_local: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World box of a local box ``|q_j| ≤ half_local_j`` (conservative for the solids in it)."""
    a = np.asarray(axes)  # rows: local axes in world coordinates
    half = np.abs(a.T) @ half_local
    c = np.asarray(center)
    return c - half, c + half


@dataclass(frozen=True)
class Ellipsoid:
    """``Σ (q_j / s_j)² ≤ 1`` in local coordinates ``q``, optionally cut by ``q_3 ≥ min_w_mm``.

    ``axes`` are the local x, y, w unit axes in world coordinates; the optional cut is a plane
    perpendicular to the third (w) axis: with ``min_w_mm = 0`` only the half towards +w is kept.
    """

    center_mm: Vec3
    semi_axes_mm: Vec3
    axes: Axes = _WORLD_AXES
    min_w_mm: float = -math.inf

    def contains(self, points_mm: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which of the ``(3, n)`` points (world mm, x/y/z rows) lie inside."""
        q = _local(points_mm, self.center_mm, self.axes)
        a, b, c = self.semi_axes_mm
        r = (q[0] / a) ** 2
        r += (q[1] / b) ** 2
        r += (q[2] / c) ** 2
        inside = r <= 1.0
        if self.min_w_mm > -math.inf:
            inside &= q[2] >= self.min_w_mm
        return inside

    def bounds_mm(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a = np.asarray(self.axes)
        s = np.asarray(self.semi_axes_mm)
        half = np.sqrt(np.square(a.T * s).sum(axis=1))  # exact extent of the full ellipsoid
        c = np.asarray(self.center_mm)
        return c - half, c + half

    def volume_ml(self) -> float:
        a, b, c = self.semi_axes_mm
        full = 4.0 / 3.0 * math.pi * a * b * c / 1000.0
        if self.min_w_mm == -math.inf:
            return full
        h = min(max(self.min_w_mm / c, -1.0), 1.0)  # kept: h ≤ w/c ≤ 1
        return math.pi * a * b * c * (2.0 / 3.0 - h + h**3 / 3.0) / 1000.0


@dataclass(frozen=True)
class EllipticCylinder:
    """``(q_1/a)² + (q_2/b)² ≤ 1`` and ``|q_3| ≤ half_length_mm`` (axis: the third local axis)."""

    center_mm: Vec3
    semi_axes_mm: tuple[float, float]
    half_length_mm: float
    axes: Axes = _WORLD_AXES

    def contains(self, points_mm: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which of the ``(3, n)`` points (world mm, x/y/z rows) lie inside."""
        q = _local(points_mm, self.center_mm, self.axes)
        a, b = self.semi_axes_mm
        return ((q[0] / a) ** 2 + (q[1] / b) ** 2 <= 1.0) & (np.abs(q[2]) <= self.half_length_mm)

    def bounds_mm(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a, b = self.semi_axes_mm
        return _box(self.center_mm, self.axes, np.array([a, b, self.half_length_mm]))

    def volume_ml(self) -> float:
        a, b = self.semi_axes_mm
        return math.pi * a * b * 2.0 * self.half_length_mm / 1000.0


@dataclass(frozen=True)
class Capsule:
    """A "bullet": a cylinder of ``radius_mm`` for ``−length_mm ≤ q_3 ≤ 0`` closed by a
    hemisphere for ``q_3 > 0`` (centre at ``center_mm``); open (flat) at ``q_3 = −length_mm``.

    The shape of the Data Spectrum cardiac insert's shells, apex towards +w.
    """

    center_mm: Vec3
    radius_mm: float
    length_mm: float
    axes: Axes = _WORLD_AXES

    def contains(self, points_mm: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which of the ``(3, n)`` points (world mm, x/y/z rows) lie inside."""
        q = _local(points_mm, self.center_mm, self.axes)
        rho2 = q[0] ** 2 + q[1] ** 2
        w = q[2]
        r2 = self.radius_mm**2
        cyl = (w >= -self.length_mm) & (w <= 0.0) & (rho2 <= r2)
        cap = (w > 0.0) & (rho2 + w * w <= r2)
        return cyl | cap

    def bounds_mm(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r, length = self.radius_mm, self.length_mm
        centre = np.asarray(self.center_mm) + np.asarray(self.axes[2]) * (r - length) / 2.0
        cen: Vec3 = (float(centre[0]), float(centre[1]), float(centre[2]))
        return _box(cen, self.axes, np.array([r, r, (r + length) / 2.0]))

    def volume_ml(self) -> float:
        r = self.radius_mm
        return (math.pi * r * r * self.length_mm + 2.0 / 3.0 * math.pi * r**3) / 1000.0


ShapeT = Ellipsoid | EllipticCylinder | Capsule


@dataclass(frozen=True)
class Compartment:
    """One painted region: its name (a key of :data:`LABELS`), organ group, solid and values.

    ``organ`` groups compartments: ``body``, ``lung``, ``bone``, ``liver``, ``heart`` (walls and
    cavities). ``activity`` is the concentration in the phantom's unit; ``mu_cm`` in cm⁻¹.
    """

    name: str
    organ: str
    shape: ShapeT
    activity: float
    mu_cm: float

    @property
    def label(self) -> int:
        return LABELS[self.name]


@dataclass(frozen=True)
class PhantomModel:
    """An analytic phantom in its reference pose: compartments in painting order.

    The first compartment is the body outline; every later one is clipped to it and replaces
    earlier ones where they overlap. ``heart_center_mm`` is the midpoint of the end-diastolic
    LV long axis (reference pose), the centre of the gated study's rotation.
    """

    name: str
    compartments: tuple[Compartment, ...]
    activity_unit: str
    heart_center_mm: Vec3
    cardiac_state: Literal["ed", "es"] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.compartments:
            raise InputError("a phantom needs at least one compartment")
        names = [c.name for c in self.compartments]
        if len(set(names)) != len(names):
            raise InputError(f"compartment names repeat: {names}")
        for n in names:
            if n not in LABELS or n == "air":
                raise InputError(f"unknown compartment name {n!r} (known: {', '.join(LABELS)})")

    def index_at(self, points_mm: NDArray[np.float64]) -> NDArray[np.int16]:
        """For ``(3, n)`` reference points (world mm, x/y/z rows): 0 outside the body, else
        1 + the index of the compartment that owns the point."""
        n = points_mm.shape[1]
        out = np.zeros(n, dtype=np.int16)
        if n == 0:
            return out
        lo = points_mm.min(axis=1)
        hi = points_mm.max(axis=1)
        for c, comp in enumerate(self.compartments):
            blo, bhi = comp.shape.bounds_mm()
            if np.any(bhi < lo) or np.any(blo > hi):
                continue
            inside = comp.shape.contains(points_mm)
            if c > 0:
                inside &= out > 0
            out[inside] = c + 1
        return out

    def with_activity(self, activity: Mapping[str, float]) -> PhantomModel:
        """The same phantom with other concentrations for the named compartments."""
        unknown = set(activity) - {c.name for c in self.compartments}
        if unknown:
            raise InputError(f"no compartment {', '.join(sorted(unknown))} in the {self.name} phantom")
        for k, v in activity.items():
            if not (math.isfinite(float(v)) and float(v) >= 0.0):
                raise InputError(f"activity of {k} must be finite and >= 0, got {v!r}")
        comps = tuple(replace(c, activity=float(activity.get(c.name, c.activity))) for c in self.compartments)
        return replace(self, compartments=comps)


# --------------------------------------------------------------------------- images
@dataclass(frozen=True)
class PhantomImages:
    """A phantom evaluated on a grid at one pose.

    ``activity`` (concentration, ``activity_unit``), ``mu_map_cm`` (cm⁻¹) and ``labels`` (integers of
    :data:`LABELS`, stored as float32) share one grid. ``motion`` maps reference points to this
    pose (world mm). ``occupancy[c]`` counts the sub-samples of each voxel owned by
    ``compartments[c]`` (out of ``supersample³``).
    """

    name: str
    model: PhantomModel
    activity: Volume
    mu_map_cm: Volume
    labels: Volume
    motion: RigidMotion
    supersample: int
    occupancy: NDArray[np.uint8] = field(repr=False)

    @property
    def compartments(self) -> tuple[Compartment, ...]:
        return self.model.compartments

    @property
    def activity_unit(self) -> str:
        return self.model.activity_unit

    @property
    def cardiac_state(self) -> str | None:
        return self.model.cardiac_state

    def _index(self, name: str) -> int:
        for i, c in enumerate(self.compartments):
            if c.name == name:
                return i
        raise InputError(
            f"no compartment {name!r} in the {self.name} phantom (have {', '.join(c.name for c in self.compartments)})"
        )

    def fraction(self, name: str) -> NDArray[np.float32]:
        """Fraction (0..1) of each voxel that compartment ``name`` fills."""
        return self.occupancy[self._index(name)].astype(np.float32) / np.float32(self.supersample**3)

    def mask(self, *names: str, min_fraction: float = 0.5) -> NDArray[np.bool_]:
        """Voxels at least ``min_fraction`` filled by the named compartments together."""
        if not names:
            raise InputError("name at least one compartment")
        total = np.zeros(self.activity.shape, dtype=np.float32)
        for n in names:
            total += self.fraction(n)
        return np.asarray(total >= min_fraction - 1e-6)

    def activity_of(self, *, organs: Sequence[str] = ("heart",)) -> Volume:
        """The part of ``activity`` that lies in compartments of the given organ groups."""
        k3 = np.float32(self.supersample**3)
        out = np.zeros(self.activity.shape, dtype=np.float32)
        for i, c in enumerate(self.compartments):
            if c.organ in organs and c.activity != 0.0:
                out += np.float32(c.activity) / k3 * self.occupancy[i]
        return self.activity.with_data(out)

    def label_table(self) -> list[dict[str, object]]:
        """One entry per label of the phantom: value, name, organ, concentration (in
        ``activity_unit``), μ (cm⁻¹) and the painted volume (mL, reference pose)."""
        vols = compartment_volumes_ml(self.model)
        rows: list[dict[str, object]] = [
            {"value": 0, "name": "air", "organ": "air", "concentration": 0.0, "mu_cm": 0.0}
        ]
        for c in self.compartments:
            rows.append(
                {
                    "value": c.label,
                    "name": c.name,
                    "organ": c.organ,
                    "concentration": c.activity,
                    "mu_cm": c.mu_cm,
                    "volume_ml": vols[c.name],
                }
            )
        return rows


def _offsets(k: int) -> NDArray[np.float64]:
    """``(k³, 3)`` sub-sample offsets in voxel units: ``(j + ½)/k − ½`` along each axis."""
    o = (np.arange(k) + 0.5) / k - 0.5
    g = np.stack(np.meshgrid(o, o, o, indexing="ij"), axis=-1)
    return g.reshape(-1, 3)


def _rasterise(
    model: PhantomModel,
    *,
    shape: tuple[int, int, int],
    index_to_reference: NDArray[np.float64],
    supersample: int,
    adaptive: bool,
    chunk_points: int,
    progress: Progress | None,
) -> NDArray[np.uint8]:
    """Occupancy counts ``(1 + n_compartments, *shape)`` (row 0: air) of each voxel."""
    a = index_to_reference[:3, :3]
    t = index_to_reference[:3, 3]
    n_c = len(model.compartments) + 1
    nx, ny, nz = shape
    n_vox = nx * ny * nz
    k3 = supersample**3
    report = progress_or_noop(progress)

    def world(i: NDArray[np.float64], j: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([a[r, 0] * i + a[r, 1] * j + a[r, 2] * k + t[r] for r in range(3)])

    # 1. the owner of every voxel centre, slab by slab
    centre_idx = np.empty(shape, dtype=np.int16)
    rows = max(1, chunk_points // max(ny * nz, 1))
    jj, kk = (g.reshape(-1) for g in np.indices((ny, nz), dtype=np.float64))
    for i0 in range(0, nx, rows):
        i1 = min(nx, i0 + rows)
        ii = np.repeat(np.arange(i0, i1, dtype=np.float64), ny * nz)
        pts = world(ii, np.tile(jj, i1 - i0), np.tile(kk, i1 - i0))
        centre_idx[i0:i1] = model.index_at(pts).reshape(i1 - i0, ny, nz)
        report("phantom", 0.3 * i1 / nx)

    occ = np.zeros((n_c, n_vox), dtype=np.uint8)
    flat_idx = centre_idx.reshape(-1)
    if supersample == 1:
        occ[flat_idx, np.arange(n_vox)] = 1
        report("phantom", 1.0)
        return occ.reshape(n_c, *shape)

    # 2. voxels next to a change of owner are sub-sampled; the others are uniform
    if adaptive:
        edge = ndi.maximum_filter(centre_idx, size=3, mode="nearest") != ndi.minimum_filter(
            centre_idx, size=3, mode="nearest"
        )
        # the outer layer has no neighbour beyond the grid to reveal a change there
        edge[[0, -1], :, :] = edge[:, [0, -1], :] = edge[:, :, [0, -1]] = True
        uniform = np.flatnonzero(~edge.reshape(-1))
        occ[flat_idx[uniform], uniform] = k3
        todo = np.flatnonzero(edge.reshape(-1))
    else:
        todo = np.arange(n_vox)

    # 3. sub-samples of the mixed voxels, in chunks of about chunk_points points
    offs = _offsets(supersample)
    per_chunk = max(1, chunk_points // k3)
    for s0 in range(0, todo.size, per_chunk):
        ids = todo[s0 : s0 + per_chunk]
        vi, vj, vk = (np.asarray(v, dtype=np.float64)[:, None] for v in np.unravel_index(ids, shape))
        pts = world(
            (vi + offs[:, 0]).reshape(-1),
            (vj + offs[:, 1]).reshape(-1),
            (vk + offs[:, 2]).reshape(-1),
        )
        owner = model.index_at(pts).reshape(ids.size, k3)
        counts = np.bincount(
            (np.arange(ids.size)[:, None] * n_c + owner).reshape(-1), minlength=ids.size * n_c
        ).reshape(ids.size, n_c)
        occ[:, ids] = counts.T.astype(np.uint8)
        report("phantom", 0.3 + 0.7 * min(1.0, (s0 + ids.size) / max(todo.size, 1)))
    report("phantom", 1.0)
    return occ.reshape(n_c, *shape)


def _grid_shape(size: int | Sequence[int]) -> tuple[int, int, int]:
    s = (int(size),) * 3 if isinstance(size, int | np.integer) else tuple(int(v) for v in size)
    if len(s) != 3 or min(s) < 1:
        raise InputError(f"the grid size must be one or three positive integers, got {size!r}")
    return (s[0], s[1], s[2])


def evaluate(
    model: PhantomModel,
    *,
    size: int | Sequence[int] = 64,
    voxel_mm: float | None = None,
    motion: RigidMotion | None = None,
    supersample: int = 3,
    adaptive: bool = True,
    chunk_points: int = 1 << 16,
    progress: Progress | None = None,
) -> PhantomImages:
    """Evaluate ``model`` moved by ``motion`` on ``image_affine(shape, voxel_mm)``.

    ``size`` is ``n`` (an ``n³`` grid) or ``(nx, ny, nz)``; ``voxel_mm`` defaults to
    ``400 / nx`` (a 400 mm field of view: 64 → 6.25 mm, 128 → 3.125 mm). ``supersample`` is
    the number of sub-samples per axis and voxel (1–6). ``chunk_points`` bounds the number of
    points evaluated at once (memory about 60 bytes per point; small chunks let whole
    compartments be skipped by their bounding boxes). ``progress(stage, fraction)``
    is called as the work proceeds.
    """
    shape = _grid_shape(size)
    vox = DEFAULT_FOV_MM / shape[0] if voxel_mm is None else float(voxel_mm)
    if not (math.isfinite(vox) and vox > 0):
        raise InputError(f"the voxel size must be a positive number of mm, got {voxel_mm!r}")
    if not 1 <= int(supersample) <= 6:
        raise InputError(f"supersample must be 1 to 6 sub-samples per axis, got {supersample}")
    k = int(supersample)
    m = RigidMotion.identity() if motion is None else motion
    affine = image_affine(shape, vox)
    occ = _rasterise(
        model,
        shape=shape,
        index_to_reference=m.inverse().matrix @ affine,
        supersample=k,
        adaptive=adaptive,
        chunk_points=int(chunk_points),
        progress=progress,
    )
    k3 = np.float32(k**3)
    act = np.zeros(shape, dtype=np.float32)
    mu = np.zeros(shape, dtype=np.float32)
    for c, comp in enumerate(model.compartments, start=1):
        if comp.activity:
            act += np.float32(comp.activity) / k3 * occ[c]
        if comp.mu_cm:
            mu += np.float32(comp.mu_cm) / k3 * occ[c]
    lut = np.array([0] + [c.label for c in model.compartments], dtype=np.float32)
    labels = lut[np.argmax(occ, axis=0)]
    return PhantomImages(
        name=model.name,
        model=model,
        activity=Volume(act, affine),
        mu_map_cm=Volume(mu, affine),
        labels=Volume(labels, affine),
        motion=m,
        supersample=k,
        occupancy=occ[1:],
    )


def compartment_volumes_ml(model: PhantomModel, *, step_mm: float = 2.5) -> dict[str, float]:
    """Volume (mL) of each compartment as painted (overlaps resolved, clipped to the body).

    Computed by the same rasterisation as the images, in the reference pose, on a grid of
    ``step_mm`` covering the body with 3³ sub-samples in mixed voxels (an effective 0.8 mm):
    accurate to about 0.5 % for the heart wall and better for larger compartments. The
    result depends on the geometry only (not on the activities) and is cached.
    """
    geometry = tuple((c.name, c.shape) for c in model.compartments)
    return dict(_volumes_ml(geometry, float(step_mm)))


@functools.lru_cache(maxsize=16)
def _volumes_ml(geometry: tuple[tuple[str, ShapeT], ...], step_mm: float) -> tuple[tuple[str, float], ...]:
    model = PhantomModel(
        "volumes",
        tuple(Compartment(n, "body", s, 0.0, 0.0) for n, s in geometry),
        "",
        (0.0, 0.0, 0.0),
    )
    lo, hi = model.compartments[0].shape.bounds_mm()
    # Voxel faces on the faces of the body's box: flat faces there (the body's ends) fall on
    # planes between sub-samples, where the sub-sample count is exact.
    n = [max(1, int(np.ceil((h - l) / step_mm))) for l, h in zip(lo, hi, strict=True)]
    steps = (hi - lo) / np.asarray(n)
    shape = (n[0], n[1], n[2])
    affine = np.diag([*steps, 1.0])
    affine[:3, 3] = lo + steps / 2.0
    occ = _rasterise(
        model,
        shape=shape,
        index_to_reference=affine,
        supersample=3,
        adaptive=True,
        chunk_points=1 << 16,
        progress=None,
    )
    per_sub = float(np.prod(steps)) / 27.0 / 1000.0
    sums = occ.reshape(occ.shape[0], -1).sum(axis=1, dtype=np.int64)
    return tuple((c.name, float(sums[i + 1] * per_sub)) for i, c in enumerate(model.compartments))


# --------------------------------------------------------------------------- the heart
def _unit(v: Sequence[float] | NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def _heart_axes() -> Axes:
    """Local axes of the heart: e1 towards the RV (right-anterior), e2, and the LV long axis w
    from the base towards the apex: anterior-left-inferior, 45° from +y towards the patient's
    left in the transverse plane and 30° below it."""
    w = _unit(
        (
            -math.sin(math.radians(45)) * math.cos(math.radians(30)),
            math.cos(math.radians(45)) * math.cos(math.radians(30)),
            -math.sin(math.radians(30)),
        )
    )
    r0 = np.array([1.0, 0.3, 0.0])
    e1 = _unit(r0 - (r0 @ w) * w)
    e2 = np.cross(w, e1)

    def vec(a: NDArray[np.float64]) -> Vec3:
        return (float(a[0]), float(a[1]), float(a[2]))

    return (vec(e1), vec(e2), vec(w))


HEART_AXES: Axes = _heart_axes()

#: End-diastolic heart of the MCAT-like phantoms (mm). The LV is a thick-walled half
#: ellipsoid (cut through its centre, at the base plane, open at the base); the RV wall a
#: thinner one beside it, on the same long axis, cut at the same base plane.
LV_BASE_CENTER_MM: Vec3 = (-25.0, 20.0, 30.0)
LV_OUTER_MM: Vec3 = (30.0, 30.0, 80.0)  # semi-axes along e1, e2, w
LV_INNER_MM: Vec3 = (20.0, 20.0, 70.0)  # wall 10 mm, apex 10 mm
RV_OFFSET_MM = 20.0  # RV centre from the LV base centre, along e1
RV_OUTER_MM: Vec3 = (30.0, 45.0, 65.0)
RV_INNER_MM: Vec3 = (24.0, 39.0, 59.0)  # wall 6 mm

#: End-systole: long-axis shortening of the outer surfaces (fraction) and wall thickening
#: (factor on the wall thickness), with the short axes solved so each shell keeps its volume.
ES_SHORTENING = 0.10
ES_THICKENING = 1.40


def heart_center_mm() -> Vec3:
    """Midpoint of the end-diastolic LV long axis (base centre to apex), reference pose, mm."""
    c = np.asarray(LV_BASE_CENTER_MM) + np.asarray(HEART_AXES[2]) * LV_OUTER_MM[2] / 2.0
    return (float(c[0]), float(c[1]), float(c[2]))


def _es_shell(outer: Vec3, inner: Vec3, *, shortening: float, thickening: float) -> tuple[Vec3, Vec3]:
    """End-systolic semi-axes of a half-ellipsoidal shell (cut through its centre).

    The outer long semi-axis shortens by ``shortening``; every wall thickness (outer minus
    inner semi-axis) grows by ``thickening``; the outer short semi-axes scale by the one λ
    that keeps ``a_o b_o c_o − a_i b_i c_i`` (the shell volume over 2π/3) unchanged.
    """
    ao, bo, co = outer
    ai, bi, ci = inner
    ta, tb, tc = thickening * (ao - ai), thickening * (bo - bi), thickening * (co - ci)
    co2 = co * (1.0 - shortening)
    ci2 = co2 - tc
    p = ao * bo * co - ai * bi * ci
    qa = ao * bo * (co2 - ci2)
    qb = ci2 * (ao * tb + bo * ta)
    qc = -(ta * tb * ci2 + p)
    lam = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    ao2, bo2 = lam * ao, lam * bo
    ai2, bi2 = ao2 - ta, bo2 - tb
    if min(ai2, bi2, ci2) <= 0.0:
        raise InputError(
            f"end-systole with shortening {shortening} and thickening {thickening} "
            "closes the cavity; use smaller values"
        )
    return (ao2, bo2, co2), (ai2, bi2, ci2)


def _heart(
    state: Literal["ed", "es"], *, shortening: float, thickening: float, wall_activity: float
) -> tuple[Compartment, ...]:
    if not (0.0 <= shortening < 0.5) or not (0.5 <= thickening <= 3.0):
        raise InputError("shortening must be in [0, 0.5) and thickening in [0.5, 3]")
    lv_o, lv_i, rv_o, rv_i = LV_OUTER_MM, LV_INNER_MM, RV_OUTER_MM, RV_INNER_MM
    if state == "es":
        lv_o, lv_i = _es_shell(lv_o, lv_i, shortening=shortening, thickening=thickening)
        rv_o, rv_i = _es_shell(rv_o, rv_i, shortening=shortening, thickening=thickening)
    base = np.asarray(LV_BASE_CENTER_MM)
    rvc = base + RV_OFFSET_MM * np.asarray(HEART_AXES[0])
    lvc3: Vec3 = LV_BASE_CENTER_MM
    rvc3: Vec3 = (float(rvc[0]), float(rvc[1]), float(rvc[2]))
    ax = HEART_AXES
    return (
        Compartment("rv_wall", "heart", Ellipsoid(rvc3, rv_o, ax, 0.0), wall_activity, SOFT_TISSUE_MU_CM),
        Compartment("rv_cavity", "heart", Ellipsoid(rvc3, rv_i, ax, 0.0), 0.0, SOFT_TISSUE_MU_CM),
        Compartment("lv_wall", "heart", Ellipsoid(lvc3, lv_o, ax, 0.0), wall_activity, SOFT_TISSUE_MU_CM),
        Compartment("lv_cavity", "heart", Ellipsoid(lvc3, lv_i, ax, 0.0), 0.0, SOFT_TISSUE_MU_CM),
    )


def _torso(
    semi_axes_mm: tuple[float, float], half_length_mm: float, lung_right: Ellipsoid, lung_left: Ellipsoid
) -> tuple[Compartment, ...]:
    """A torso's body (an elliptical cylinder about the world origin, soft tissue) and lungs
    (no activity: ``with_activity`` fills it in)."""
    return (
        Compartment(
            "body", "body", EllipticCylinder((0.0, 0.0, 0.0), semi_axes_mm, half_length_mm), 0.0, SOFT_TISSUE_MU_CM
        ),
        Compartment("lung_right", "lung", lung_right, 0.0, LUNG_MU_CM),
        Compartment("lung_left", "lung", lung_left, 0.0, LUNG_MU_CM),
    )


def _mcat_torso() -> tuple[Compartment, ...]:
    """Body (elliptical cylinder 320 × 210 × 260 mm) and lungs of the MCAT-like torso."""
    right = Ellipsoid((85.0, -5.0, 45.0), (55.0, 75.0, 95.0))
    return _torso((160.0, 105.0), 130.0, right, Ellipsoid((-85.0, -5.0, 45.0), (50.0, 70.0, 95.0)))


_SPINE_MCAT = Compartment("spine", "bone", EllipticCylinder((0.0, -70.0, 0.0), (20.0, 18.0), 130.0), 0.0, BONE_MU_CM)
_LIVER_MCAT = Ellipsoid((65.0, 10.0, -45.0), (85.0, 70.0, 60.0))

#: Default MCAT concentrations (relative): myocardium 1, liver 0.75 (our choice; the paper
#: gives none), everything else 0 (sources in heart and liver only, as in the paper).
MCAT_ACTIVITY = {"lv_wall": 1.0, "rv_wall": 1.0, "liver": 0.75}


def mcat_model(*, activity: Mapping[str, float] | None = None) -> PhantomModel:
    """The MCAT-like torso: sources in the LV and RV walls and the liver only."""
    comps = (
        *_mcat_torso(),
        Compartment("liver", "liver", _LIVER_MCAT, MCAT_ACTIVITY["liver"], SOFT_TISSUE_MU_CM),
        _SPINE_MCAT,
        *_heart("ed", shortening=0.0, thickening=1.0, wall_activity=MCAT_ACTIVITY["lv_wall"]),
    )
    model = PhantomModel(
        "mcat",
        comps,
        "relative (myocardium = 1)",
        heart_center_mm(),
        description="MCAT-like torso, sources in heart and liver",
    )
    return model.with_activity(activity) if activity else model


def gated_model(
    cardiac_state: Literal["ed", "es"] = "ed",
    *,
    shortening: float = ES_SHORTENING,
    thickening: float = ES_THICKENING,
    activity: Mapping[str, float] | None = None,
) -> PhantomModel:
    """The heart alone (LV and RV walls hold the activity) at end-diastole or end-systole,
    inside the MCAT-like torso's attenuation (body, lungs, spine)."""
    if cardiac_state not in ("ed", "es"):
        raise InputError(f"the cardiac state is 'ed' or 'es', got {cardiac_state!r}")
    comps = (
        *_mcat_torso(),
        _SPINE_MCAT,
        *_heart(cardiac_state, shortening=shortening, thickening=thickening, wall_activity=1.0),
    )
    model = PhantomModel(
        "gated",
        comps,
        "relative (myocardium = 1)",
        heart_center_mm(),
        cardiac_state=cardiac_state,
        description=f"gated MCAT-like heart at {cardiac_state.upper()}",
    )
    return model.with_activity(activity) if activity else model


#: The paper's activities (mCi of Tc-99m) in the anthropomorphic phantom.
ANTHRO_ACTIVITY_MCI = {"heart": 1.0, "liver": 10.2, "body": 6.3}

# Cardiac insert: two coaxial capsules (cylinder + hemispherical apex), open at the base.
_INSERT_CAP_MM: Vec3 = (-45.0, 50.0, -5.0)  # centre of the apical hemispheres
_INSERT_OUTER_R, _INSERT_INNER_R, _INSERT_LENGTH = 30.0, 20.0, 45.0


def _anthro_geometry() -> tuple[Compartment, ...]:
    ax = HEART_AXES
    right = Ellipsoid((80.0, -5.0, 25.0), (55.0, 75.0, 64.0))
    return (
        *_torso((155.0, 110.0), 100.0, right, Ellipsoid((-85.0, -5.0, 25.0), (50.0, 70.0, 61.4))),
        Compartment(
            "liver",
            "liver",
            Ellipsoid((60.0, 10.0, -48.0), (85.0, 70.0, 50.0)),
            0.0,
            SOFT_TISSUE_MU_CM,
        ),
        Compartment(
            "spine",
            "bone",
            EllipticCylinder((0.0, -80.0, 0.0), (19.0, 19.0), 100.0),
            0.0,
            BONE_MU_CM,
        ),
        Compartment(
            "lv_wall",
            "heart",
            Capsule(_INSERT_CAP_MM, _INSERT_OUTER_R, _INSERT_LENGTH, ax),
            0.0,
            SOFT_TISSUE_MU_CM,
        ),
        Compartment(
            "lv_cavity",
            "heart",
            Capsule(_INSERT_CAP_MM, _INSERT_INNER_R, _INSERT_LENGTH, ax),
            0.0,
            SOFT_TISSUE_MU_CM,
        ),
    )


def anthropomorphic_model(*, activity_mci: Mapping[str, float] | None = None) -> PhantomModel:
    """Torso phantom with cardiac insert (Data Spectrum-like).

    Concentrations (MBq/mL) are the paper's activities — 1 mCi in the heart wall, 10.2 mCi in
    the liver, 6.3 mCi in the body background (``activity_mci`` overrides them) — divided by
    the compartment volumes of :func:`compartment_volumes_ml`. The LV chamber, lungs and spine
    hold no activity.
    """
    mci = dict(ANTHRO_ACTIVITY_MCI)
    if activity_mci:
        unknown = set(activity_mci) - set(mci)
        if unknown:
            raise InputError(f"activities are given for heart, liver and body, not {', '.join(sorted(unknown))}")
        mci.update({k: float(v) for k, v in activity_mci.items()})
    geom = PhantomModel("anthropomorphic", _anthro_geometry(), "MBq/mL", heart_center_mm())
    vols = compartment_volumes_ml(geom)
    conc = {
        "lv_wall": mci["heart"] * MCI_TO_MBQ / vols["lv_wall"],
        "liver": mci["liver"] * MCI_TO_MBQ / vols["liver"],
        "body": mci["body"] * MCI_TO_MBQ / vols["body"],
    }
    return replace(
        geom.with_activity(conc),
        description="torso phantom with cardiac insert (Data Spectrum-like)",
    )


# --------------------------------------------------------------------------- front doors
# Every front door hands its grid keywords on to :func:`evaluate` (meaning there): ``size``
# (N or (nx, ny, nz) voxels), ``voxel_mm`` (mm; default 400/N), ``motion`` (the rigid motion the
# phantom is moved by), ``supersample`` (sub-samples per axis and voxel) and ``progress``.
def mcat(
    *,
    activity: Mapping[str, float] | None = None,
    size: int | Sequence[int] = 64,
    voxel_mm: float | None = None,
    motion: RigidMotion | None = None,
    supersample: int = 3,
    progress: Progress | None = None,
) -> PhantomImages:
    """The MCAT-like torso moved by ``motion`` (see :func:`evaluate` for the grid options)."""
    return evaluate(
        mcat_model(activity=activity),
        size=size,
        voxel_mm=voxel_mm,
        motion=motion,
        supersample=supersample,
        progress=progress,
    )


def anthropomorphic(
    *,
    activity_mci: Mapping[str, float] | None = None,
    size: int | Sequence[int] = 64,
    voxel_mm: float | None = None,
    motion: RigidMotion | None = None,
    supersample: int = 3,
    progress: Progress | None = None,
) -> PhantomImages:
    """The anthropomorphic torso with cardiac insert moved by ``motion`` (MBq/mL; grid options as
    :func:`evaluate`)."""
    return evaluate(
        anthropomorphic_model(activity_mci=activity_mci),
        size=size,
        voxel_mm=voxel_mm,
        motion=motion,
        supersample=supersample,
        progress=progress,
    )


def gated(
    *,
    cardiac_state: Literal["ed", "es"] = "ed",
    shortening: float = ES_SHORTENING,
    thickening: float = ES_THICKENING,
    size: int | Sequence[int] = 64,
    voxel_mm: float | None = None,
    motion: RigidMotion | None = None,
    supersample: int = 3,
    progress: Progress | None = None,
) -> PhantomImages:
    """The gated heart at ``cardiac_state`` (``"ed"`` end-diastole, ``"es"`` end-systole: the
    non-rigid ED → ES change), then moved rigidly by ``motion`` (grid options as :func:`evaluate`)."""
    return evaluate(
        gated_model(cardiac_state, shortening=shortening, thickening=thickening),
        size=size,
        voxel_mm=voxel_mm,
        motion=motion,
        supersample=supersample,
        progress=progress,
    )


def make_phantom(
    name: str,
    *,
    cardiac_state: Literal["ed", "es"] | None = None,
    size: int | Sequence[int] = 64,
    voxel_mm: float | None = None,
    motion: RigidMotion | None = None,
    supersample: int = 3,
    progress: Progress | None = None,
) -> PhantomImages:
    """Any phantom by name (:data:`PHANTOM_NAMES`); ``cardiac_state`` applies to ``gated`` only
    (grid options as :func:`evaluate`)."""
    if name not in PHANTOM_NAMES:
        raise InputError(f"unknown phantom {name!r}; choose from {', '.join(PHANTOM_NAMES)}")
    if cardiac_state is not None and name != "gated":
        raise InputError(f"a cardiac state (ED/ES) applies to the gated phantom only, not {name}")
    if name == "gated":
        model = gated_model(cardiac_state or "ed")
    else:
        model = mcat_model() if name == "mcat" else anthropomorphic_model()
    return evaluate(
        model,
        size=size,
        voxel_mm=voxel_mm,
        motion=motion,
        supersample=supersample,
        progress=progress,
    )


# --------------------------------------------------------------------------- the paper's motions
#: MCAT (sec. II.B): 15° about the vertical y axis through the grid centre (the rotation axis
#: of the camera, world origin), then a translation. The paper's translation did not survive
#: the text extraction; ours moves by several mm on every axis, not a multiple of a voxel.
MCAT_MOTION = RigidMotion.from_euler((0.0, 15.0, 0.0), translation_mm=(8.0, -6.0, 10.0))

#: Gated (sec. II.D): the ES image moved by an exaggerated 15° about y through the ED heart
#: centre plus (25, 30, 20) mm (the paper's GCOM estimate was 24.7, 29.3, 19.9 mm, 11.6°).
GATED_MOTION = RigidMotion.from_euler((0.0, 15.0, 0.0), translation_mm=(25.0, 30.0, 20.0), center_mm=heart_center_mm())

#: Anthropomorphic (sec. II.C): four positions, translated and/or rotated between acquisitions
#: (about the phantom centre, world origin). The paper's Table IV values did not survive the
#: text extraction; these are of the same kind (a few cm, several degrees).
ANTHRO_POSITIONS: tuple[tuple[str, RigidMotion], ...] = (
    ("position1", RigidMotion.identity()),
    ("position2", RigidMotion.from_euler((0.0, 0.0, 0.0), translation_mm=(15.0, -10.0, 20.0))),
    ("position3", RigidMotion.from_euler((0.0, 0.0, 10.0), translation_mm=(0.0, 10.0, -15.0))),
    ("position4", RigidMotion.from_euler((6.0, 0.0, -8.0), translation_mm=(-15.0, 5.0, 25.0))),
)


def paper_states(name: str) -> tuple[tuple[str, RigidMotion], ...]:
    """The paper's motion states of a phantom: ``(name, reference → state motion)``, the
    reference first."""
    if name == "mcat":
        return (("config1", RigidMotion.identity()), ("config2", MCAT_MOTION))
    if name == "gated":
        return (("unmoved", RigidMotion.identity()), ("moved", GATED_MOTION))
    if name == "anthropomorphic":
        return ANTHRO_POSITIONS
    raise InputError(f"unknown phantom {name!r}; choose from {', '.join(PHANTOM_NAMES)}")
