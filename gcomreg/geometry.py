"""SPECT acquisition geometry: views, orbit, collimator, energy windows, image grid (pure).

Conventions (docs/conventions.md, "SPECT geometry")
---------------------------------------------------
* The rotation axis is the world z axis (superior), through world x = y = 0.
* View angle ``θ`` (degrees) is the gantry angle of the detector: the unit vector from the
  rotation axis towards the detector face is ``d(θ) = (sin θ, cos θ, 0)`` in world RAS.
  ``θ = 0`` puts the detector anterior (+y, above a supine patient); ``θ = 90`` on the
  patient's right (+x). Increasing θ is counter-clockwise when viewed from the feet.
* Detector coordinates: ``u(θ) = (cos θ, −sin θ, 0)`` (transaxial) and ``v = +z`` (axial).
  A projection array is ``(n_views, n_u, n_v)``; bin ``(a, b)`` is centred at
  ``u = (a − (n_u − 1)/2)·bin_mm`` and ``v = (b − (n_v − 1)/2)·bin_mm``.
* ``radius_mm`` is the distance from the rotation axis to the collimator face, per view.
* Collimator response: a Gaussian whose FWHM grows linearly with the distance ``d`` (mm)
  from the collimator face, ``FWHM(d) = fwhm_at_face_mm + fwhm_slope · d``. The defaults
  (4.0 mm + 0.035·d: 7.5 mm at 10 cm, 11 mm at 20 cm) are LEHR-like (low-energy
  high-resolution parallel hole, Tc-99m, intrinsic resolution about 3.8 mm included).
* The reconstruction / phantom grid (``image_affine``) is ``n_u × n_u × n_v`` cubic voxels of
  ``bin_mm``, centred on the rotation axis and on the axial centre of the detector.

Physical ranges (:data:`LIMITS`, docs/reliability.md "Acquisition geometry"): every number of an
acquisition geometry is finite and within the range of its kind, checked where it enters (each
reader calls :func:`check_number` with the file and the key, so the ``Error:`` line names both)
and again when an :class:`AcquisitionGeometry`, :class:`Collimator` or :class:`EnergyWindow` is
made (whoever makes it). Readers check projection counts with :func:`check_counts`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError, MethodWarning

__all__ = [
    "FWHM_PER_SIGMA",
    "LIMITS",
    "PHOTOPEAK",
    "AcquisitionGeometry",
    "Collimator",
    "EnergyWindow",
    "Limit",
    "ProjectionData",
    "check_counts",
    "check_mu_map_units",
    "check_number",
    "check_numbers",
    "fwhm_to_sigma",
    "image_affine",
    "orbit",
    "sigma_to_fwhm",
    "time_steps",
]

#: FWHM of a Gaussian in units of its standard deviation: ``2·sqrt(2·ln 2)`` ≈ 2.3548.
FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))


def fwhm_to_sigma(fwhm: ArrayLike) -> NDArray[np.float64]:
    """Standard deviation of a Gaussian of full width at half maximum ``fwhm`` (same unit).

    >>> round(float(fwhm_to_sigma(2.3548200450309493)), 12)
    1.0
    """
    return np.asarray(fwhm, dtype=float) / FWHM_PER_SIGMA


def sigma_to_fwhm(sigma: ArrayLike) -> NDArray[np.float64]:
    """Full width at half maximum of a Gaussian of standard deviation ``sigma`` (same unit)."""
    return np.asarray(sigma, dtype=float) * FWHM_PER_SIGMA


# --------------------------------------------------------------------------- physical ranges
@dataclass(frozen=True)
class Limit:
    """The physical range of one kind of number of an acquisition geometry.

    ``low`` ≤ value ≤ ``high`` (``low`` excluded when ``low_open``), finite; ``integer``: a whole
    number. ``what`` and ``unit`` name it in messages.
    """

    what: str
    unit: str
    low: float
    high: float
    low_open: bool = False
    integer: bool = False

    def contains(self, x: float) -> bool:
        if not math.isfinite(x) or x > self.high or x < self.low or (self.low_open and x == self.low):
            return False
        return not self.integer or x == round(x)

    def text(self) -> str:
        """``"a finite number of mm, above 0 and at most 100"`` and alike."""
        kind = "a whole number" if self.integer else "a finite number" + (f" of {self.unit}" if self.unit else "")
        if self.low_open:
            return f"{kind} above {self.low:g} and at most {self.high:g}"
        return f"{kind} from {self.low:g} to {self.high:g}"


#: The ranges every reader and constructor checks (docs/reliability.md, "Acquisition geometry").
#: They are wide: a clinical or small-animal camera is well inside them; a value outside is a
#: corrupt header, a wrong unit (m for mm, cm for mm) or a typo.
LIMITS: dict[str, Limit] = {
    "bin_mm": Limit("detector bin size", "mm", 0.01, 100.0),
    "radius_mm": Limit("radius of rotation", "mm", 1.0, 1000.0),
    "angle_deg": Limit("view angle", "degrees", -3600.0, 3600.0),
    "arc_deg": Limit("extent of rotation", "degrees", 1.0, 3600.0),
    "step_deg": Limit("angular step", "degrees", 0.01, 360.0),
    "n_bins": Limit("number of detector bins", "", 1, 1024, integer=True),
    "n_views": Limit("number of views", "", 1, 10_000, integer=True),
    "head": Limit("detector head index", "", 0, 63, integer=True),
    "fwhm_at_face_mm": Limit("collimator FWHM at the collimator face", "mm", 0.0, 100.0, low_open=True),
    "fwhm_slope": Limit("collimator FWHM slope (mm of FWHM per mm of distance)", "", 0.0, 1.0),
    "energy_kev": Limit("energy", "keV", 0.0, 2000.0),
    # image grids read from headers (Interfile volumes: μ-maps, reconstructions)
    "voxel_mm": Limit("voxel size", "mm", 0.001, 1000.0),
    "n_voxels": Limit("number of voxels along an axis", "", 1, 65535, integer=True),
    "position_mm": Limit("position", "mm", -1e6, 1e6),
}


def _shown(value: object) -> str:
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else f"{value:g}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check_number(value: object, quantity: str, *, where: str) -> float:
    """``value`` as a float, when it is a finite number within ``LIMITS[quantity]``; else an
    :class:`InputError` ``"{where} = {value}: the {what} must be ..."`` (``where`` names the file
    and the key, e.g. ``"proj.hs: 'Radius'"``).

    >>> check_number("12.5", "bin_mm", where="p.json: bin_mm")
    12.5
    >>> check_number(float("inf"), "radius_mm", where="p.hs: 'Radius'")
    Traceback (most recent call last):
    ...
    gcomreg.errors.InputError: p.hs: 'Radius' = inf: the radius of rotation must be a finite number of mm from 1 to 1000
    """
    lim = LIMITS[quantity]
    if isinstance(value, bool):
        raise InputError(f"{where} = {value}: the {lim.what} must be {lim.text()}, not true/false")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where} = {_shown(value)}: the {lim.what} must be {lim.text()}") from None
    if not lim.contains(x):
        raise InputError(f"{where} = {_shown(x)}: the {lim.what} must be {lim.text()}")
    return x


def check_numbers(values: ArrayLike, quantity: str, *, where: str) -> tuple[float, ...]:
    """Every value of a list checked as :func:`check_number`; the message names the first bad one
    by its index (``where[k]``, counted from 0)."""
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        items = list(values) if isinstance(values, list | tuple) else [values]
        for k, v in enumerate(items):
            check_number(v, quantity, where=f"{where}[{k}]")
        raise InputError(f"{where}: not a list of numbers") from None
    lim = LIMITS[quantity]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(arr) & (arr <= lim.high) & ((arr > lim.low) if lim.low_open else (arr >= lim.low))
        if lim.integer:
            ok &= arr == np.round(arr)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        check_number(float(arr[k]), quantity, where=f"{where}[{k}]")
    return tuple(float(v) for v in arr)


def check_counts(counts: NDArray[np.floating], *, where: str) -> None:
    """Projection counts must be finite and non-negative (``where`` names the file and window);
    projections without a single count are read with a :class:`~gcomreg.errors.MethodWarning`
    (every reconstruction of them is zero: say so rather than write a silent zero image)."""
    arr = np.asarray(counts)
    finite = np.isfinite(arr)
    if not finite.all():
        raise InputError(f"{where}: {int(arr.size - np.count_nonzero(finite))} count(s) are NaN or Inf")
    if arr.size and float(arr.min()) < 0:
        raise InputError(f"{where}: negative counts (down to {float(arr.min()):g}); projections hold counts >= 0")
    if arr.size and not np.any(arr):
        warnings.warn(
            f"{where}: holds no counts (every bin is 0); its reconstruction will be zero", MethodWarning, stacklevel=2
        )


@dataclass(frozen=True)
class Collimator:
    """Distance-dependent Gaussian response: ``FWHM(d) = fwhm_at_face_mm + fwhm_slope · d`` (mm)."""

    fwhm_at_face_mm: float = 4.0
    fwhm_slope: float = 0.035  # mm of FWHM per mm of distance from the collimator face
    name: str = "LEHR-like"

    def __post_init__(self) -> None:
        for key in ("fwhm_at_face_mm", "fwhm_slope"):
            object.__setattr__(self, key, check_number(getattr(self, key), key, where=f"collimator {key}"))

    def fwhm_mm(self, distance_mm: NDArray[np.floating] | float) -> NDArray[np.float64]:
        return self.fwhm_at_face_mm + self.fwhm_slope * np.maximum(np.asarray(distance_mm, dtype=float), 0.0)

    def sigma_mm(self, distance_mm: NDArray[np.floating] | float) -> NDArray[np.float64]:
        return fwhm_to_sigma(self.fwhm_mm(distance_mm))


@dataclass(frozen=True)
class EnergyWindow:
    """An energy window: name (``photopeak``, ``scatter_lower``, ``scatter_upper``), centre and width (keV)."""

    name: str
    center_kev: float
    width_kev: float

    def __post_init__(self) -> None:
        c = check_number(self.center_kev, "energy_kev", where=f"energy window {self.name!r}: center_kev")
        w = check_number(self.width_kev, "energy_kev", where=f"energy window {self.name!r}: width_kev")
        if w / 2.0 > c:
            raise InputError(
                f"energy window {self.name!r}: {c:g} keV ± {w / 2.0:g} keV reaches below 0 keV "
                "(its lower level is negative)"
            )
        object.__setattr__(self, "center_kev", c)
        object.__setattr__(self, "width_kev", w)


#: The Tc-99m photopeak window (20% wide at 140.5 keV).
PHOTOPEAK = EnergyWindow("photopeak", 140.5, 28.1)


@dataclass(frozen=True)
class AcquisitionGeometry:
    """Where the detector was for each view, and what it measured.

    ``angles_deg``, ``radius_mm`` and ``head`` have one entry per view. ``bin_mm`` is the
    (square) detector pixel size; ``n_u`` transaxial and ``n_v`` axial bins.
    """

    angles_deg: tuple[float, ...]
    radius_mm: tuple[float, ...]
    n_u: int
    n_v: int
    bin_mm: float
    head: tuple[int, ...] = ()
    collimator: Collimator = field(default_factory=Collimator)
    windows: tuple[EnergyWindow, ...] = (PHOTOPEAK,)

    def __post_init__(self) -> None:
        n = len(self.angles_deg)
        if n == 0:
            raise InputError("an acquisition needs at least one view")
        check_number(n, "n_views", where="the acquisition geometry's views")
        object.__setattr__(self, "angles_deg", check_numbers(self.angles_deg, "angle_deg", where="angles_deg"))
        r = check_numbers(self.radius_mm, "radius_mm", where="radius_mm")
        if len(r) == 1 and n > 1:
            r = r * n
        if len(r) != n:
            raise InputError(f"radius_mm has {len(r)} entries for {n} views")
        object.__setattr__(self, "radius_mm", r)
        h = tuple(int(x) for x in check_numbers(self.head, "head", where="head")) or (0,) * n
        if len(h) != n:
            raise InputError(f"head has {len(h)} entries for {n} views")
        object.__setattr__(self, "head", h)
        object.__setattr__(self, "n_u", int(check_number(self.n_u, "n_bins", where="n_u")))
        object.__setattr__(self, "n_v", int(check_number(self.n_v, "n_bins", where="n_v")))
        object.__setattr__(self, "bin_mm", check_number(self.bin_mm, "bin_mm", where="bin_mm"))
        if not isinstance(self.collimator, Collimator):
            raise InputError("collimator must be a Collimator")
        if not self.windows or self.windows[0].name != "photopeak":
            raise InputError("the first energy window must be the photopeak")
        names = [w.name for w in self.windows]
        if len(set(names)) != len(names):
            raise InputError(f"energy windows need distinct names, got {', '.join(names)}")

    @property
    def n_views(self) -> int:
        return len(self.angles_deg)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """Shape of the matching image grid: ``(n_u, n_u, n_v)`` (i = x, j = y, k = z)."""
        return (self.n_u, self.n_u, self.n_v)

    def image_affine(self) -> NDArray[np.float64]:
        return image_affine(self.image_shape, self.bin_mm)

    def detector_direction(self) -> NDArray[np.float64]:
        """``(n_views, 3)`` unit vectors from the rotation axis towards the detector (world RAS)."""
        t = np.deg2rad(np.asarray(self.angles_deg))
        return np.stack([np.sin(t), np.cos(t), np.zeros_like(t)], axis=1)

    def detector_u(self) -> NDArray[np.float64]:
        """``(n_views, 3)`` unit vectors of the transaxial detector axis u (world RAS)."""
        t = np.deg2rad(np.asarray(self.angles_deg))
        return np.stack([np.cos(t), -np.sin(t), np.zeros_like(t)], axis=1)

    def window(self, name: str) -> EnergyWindow:
        for w in self.windows:
            if w.name == name:
                return w
        raise InputError(f"no energy window {name!r} (have {', '.join(w.name for w in self.windows)})")

    def with_windows(self, windows: tuple[EnergyWindow, ...]) -> AcquisitionGeometry:
        return replace(self, windows=windows)

    def subset(self, views: NDArray[np.integer] | list[int]) -> AcquisitionGeometry:
        idx = [int(v) for v in views]
        return replace(
            self,
            angles_deg=tuple(self.angles_deg[i] for i in idx),
            radius_mm=tuple(self.radius_mm[i] for i in idx),
            head=tuple(self.head[i] for i in idx),
        )


#: The largest μ of a plausible μ-map at 140 keV (cm⁻¹): above it the map is not in cm⁻¹ (bone: 0.25).
MU_MAX_PLAUSIBLE_CM = 1.0
#: The smallest largest-μ of a plausible μ-map (cm⁻¹); below it (but above 0) the map looks like mm⁻¹.
MU_MIN_PLAUSIBLE_CM = 0.03


def check_mu_map_units(mu_map_cm: NDArray[np.floating], *, what: str) -> None:
    """Warn (:class:`~gcomreg.errors.MethodWarning`) when a μ-map does not look like cm⁻¹ at 140 keV:
    a largest value above 1 (water: 0.15 cm⁻¹), or between 0 and 0.03 (a map in mm⁻¹?).
    ``what`` names the map in the message (e.g. its file)."""
    mx = float(np.max(mu_map_cm)) if np.size(mu_map_cm) else 0.0
    if mx > MU_MAX_PLAUSIBLE_CM:
        warnings.warn(
            f"{what}: the largest attenuation coefficient is {mx:.3g}; μ-maps are in cm⁻¹ (water at 140 keV: 0.15)",
            MethodWarning,
            stacklevel=2,
        )
    elif 0.0 < mx < MU_MIN_PLAUSIBLE_CM:
        warnings.warn(
            f"{what}: the largest attenuation coefficient is {mx:.3g} cm⁻¹; is the μ-map in mm⁻¹? "
            "(water at 140 keV: 0.15 cm⁻¹)",
            MethodWarning,
            stacklevel=2,
        )


def image_affine(shape: tuple[int, int, int], voxel_mm: float) -> NDArray[np.float64]:
    """Axis-aligned affine of cubic voxels, grid centre at world (0, 0, 0) (on the rotation axis)."""
    a = np.diag([voxel_mm, voxel_mm, voxel_mm, 1.0])
    a[:3, 3] = -voxel_mm * (np.asarray(shape, dtype=float) - 1.0) / 2.0
    return a


def time_steps(geometry: AcquisitionGeometry) -> NDArray[np.intp]:
    """Time step of each view: its rank among the views of the same head (the heads of a
    multi-head camera acquire their k-th views at the same time)."""
    head = np.asarray(geometry.head)
    steps = np.zeros(head.size, dtype=np.intp)
    for h in np.unique(head):
        idx = np.flatnonzero(head == h)
        steps[idx] = np.arange(idx.size)
    return steps


def orbit(
    *,
    n_views: int,
    arc_deg: float,
    start_deg: float = 0.0,
    heads: int = 1,
    head_spacing_deg: float | None = None,
) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """View angles (degrees) and head indices of a step-and-shoot circular orbit.

    ``n_views`` steps per head over ``arc_deg`` per head (the step is ``arc_deg / n_views``),
    starting at ``start_deg``; head ``h`` is offset by ``h · head_spacing_deg`` (default
    ``arc_deg``, i.e. heads cover adjacent arcs). Examples: the paper's MCAT study,
    ``orbit(n_views=60, arc_deg=180)``; its anthropomorphic study (two heads, 204 degrees in
    total, 34 steps each), ``orbit(n_views=34, arc_deg=102, heads=2)``.
    """
    if n_views < 1 or heads < 1:
        raise InputError("need at least one view and one head")
    step = arc_deg / n_views
    spacing = arc_deg if head_spacing_deg is None else head_spacing_deg
    angles: list[float] = []
    head: list[int] = []
    for h in range(heads):
        for k in range(n_views):
            angles.append((start_deg + h * spacing + k * step) % 360.0)
            head.append(h)
    return tuple(angles), tuple(head)


@dataclass(frozen=True)
class ProjectionData:
    """Measured (or simulated) projections: one ``(n_views, n_u, n_v)`` float32 array per window.

    ``windows`` maps window names (those of ``geometry.windows``; ``photopeak`` first) to count
    arrays. ``metadata`` holds provenance (phantom, total counts, seed, ...), JSON-friendly.
    """

    geometry: AcquisitionGeometry
    windows: dict[str, NDArray[np.float32]]
    metadata: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = self.geometry
        shape = (g.n_views, g.n_u, g.n_v)
        names = [w.name for w in g.windows]
        if set(self.windows) != set(names):
            raise InputError(f"projection windows {sorted(self.windows)} do not match the geometry's {names}")
        for name, arr in self.windows.items():
            if arr.shape != shape:
                raise InputError(f"window {name!r} has shape {arr.shape}, expected {shape} (views, u, v)")

    @property
    def photopeak(self) -> NDArray[np.float32]:
        return self.windows["photopeak"]
