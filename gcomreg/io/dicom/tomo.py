"""SPECT projections as NM Image Storage multi-frame TOMO (docs/dicom.md).

Angles. DICOM (PS3.3 C.8.4.12, Start Angle): zero degrees is the detector normal pointing to
the patient's back (detector anterior); seen from the patient's feet the angle increases
counter-clockwise (normal turning from the back to the patient's left, detector moving to the
patient's right); Rotation Direction CC = increasing angle, CW = decreasing angle. gcomreg's θ
(docs/conventions.md) puts the detector at ``d(θ) = (sin θ, cos θ, 0)`` RAS: anterior at 0,
the patient's right at 90, counter-clockwise seen from the feet. The two are the same angle:
``θ = DICOM angle``; view ``k`` (0-based) of detector ``h`` in rotation ``r`` is at
``θ = StartAngle_h,r + s·k·AngularStep_r`` with ``s = +1`` for CC and ``−1`` for CW, where
``StartAngle_h,r = StartAngle_r + (StartAngle_h − StartAngle_1)`` (the rotation's start angle
is detector 1's, the detector items give the heads' offsets).

Pixels. A frame shows the patient as seen from the detector face, head at the top: the column
index runs along ``−u(θ)`` and the row index along ``−z`` (inferior), so at θ = 0 (anterior
view) the patient's right is on the left of the image. In LPS the detector item's Image
Orientation (Patient) is ``(cos θ₀, −sin θ₀, 0, 0, 0, −1)`` for the head's first view θ₀.
Bin ``(a, b)`` of gcomreg's ``(n_u, n_v)`` array is frame pixel ``(row n_v−1−b, column n_u−1−a)``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.tag import Tag
from pydicom.uid import NuclearMedicineImageStorage

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import (
    AcquisitionGeometry,
    Collimator,
    EnergyWindow,
    ProjectionData,
    check_counts,
    check_number,
)
from gcomreg.io.dicom.common import (
    Series,
    as_like,
    base_dataset,
    check_dicom_output,
    dicom_errors,
    dicom_files,
    ds_str,
    get_float,
    get_int,
    int_values,
    lps_ras,
    new_series,
    read_header,
)
from gcomreg.io.dicom.pixels import nm_common_modules, pixel_module, quantize_uint16
from gcomreg.io.dicom.reading import NM_STORAGE, decode_pixels
from gcomreg.io.dicom.writing import write_datasets
from gcomreg.io.motionfile import _jsonable

__all__ = ["detector_orientation_lps", "read_dicom_projections", "write_dicom_projections"]

#: ImageComments prefix carrying gcomreg's collimator model and provenance through DICOM.
COMMENT_PREFIX = "gcomreg-projections/1 "
_FRAME_VECTORS = ("EnergyWindowVector", "DetectorVector", "RotationVector", "AngularViewVector")


def detector_orientation_lps(theta_deg: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Row and column directions (LPS) of a projection frame taken at gantry angle θ (degrees).

    Row direction (increasing column index) ``−u(θ)``, column direction (increasing row index)
    ``−z``, both converted from RAS.

    >>> [round(float(v), 6) + 0.0 for v in detector_orientation_lps(0.0)[0]]
    [1.0, 0.0, 0.0]
    """
    t = np.deg2rad(theta_deg)
    minus_u_ras = np.array([-np.cos(t), np.sin(t), 0.0])
    return lps_ras(minus_u_ras), lps_ras(np.array([0.0, 0.0, -1.0]))


def _frames_from_bins(proj: NDArray[np.floating]) -> NDArray[np.floating]:
    """``(views, n_u, n_v)`` → frames ``(views, rows = n_v, columns = n_u)``, both reversed."""
    return np.transpose(proj, (0, 2, 1))[:, ::-1, ::-1]


def _bins_from_frames(frames: NDArray[np.floating]) -> NDArray[np.floating]:
    """Inverse of :func:`_frames_from_bins`."""
    return np.transpose(frames[:, ::-1, ::-1], (0, 2, 1))


# ----------------------------------------------------------------------------- writing
def _head_orbits(g: AcquisitionGeometry) -> tuple[list[int], list[list[int]], float]:
    """Heads, each head's view indices (in order) and the common signed angular step (deg)."""
    heads = sorted(set(g.head))
    views = [[i for i in range(g.n_views) if g.head[i] == h] for h in heads]
    counts = {len(v) for v in views}
    if len(counts) != 1:
        raise InputError(
            "NM TOMO needs the same number of views on every head; got "
            + ", ".join(f"head {h}: {len(v)}" for h, v in zip(heads, views, strict=True))
        )
    m = counts.pop()
    if m < 2:
        raise InputError("NM TOMO needs at least two views per head")
    steps = []
    for h, idx in zip(heads, views, strict=True):
        a = np.asarray([g.angles_deg[i] for i in idx])
        d = (np.diff(a) + 180.0) % 360.0 - 180.0
        if np.max(np.abs(d - d[0])) > 1e-4 or abs(d[0]) < 1e-6:
            raise InputError(
                f"head {h}: the view angles are not equally spaced; NM TOMO stores a "
                "start angle and one angular step per head"
            )
        steps.append(float(d[0]))
    if max(steps) - min(steps) > 1e-4:
        raise InputError(f"the heads have different angular steps ({', '.join(f'{s:g}' for s in steps)} deg)")
    return heads, views, steps[0]


def projections_dataset(
    data: ProjectionData,
    *,
    like: Dataset | None,
    series: Series,
) -> Dataset:
    """One NM Image Storage dataset (TOMO) holding all windows, heads and views."""
    g = data.geometry
    heads, views, step = _head_orbits(g)
    m = len(views[0])
    ds = base_dataset(NuclearMedicineImageStorage, like=like, modality="NM", series=series, instance_number=1)
    nm_common_modules(ds, like)
    ds.ImageType = ["ORIGINAL", "PRIMARY", "TOMO", "EMISSION"]
    ds.PatientOrientation = ""
    blocks = []
    for w in g.windows:
        arr = data.windows[w.name]
        for idx in views:
            blocks.append(_frames_from_bins(arr[idx]))
    frames = np.concatenate(blocks, axis=0)
    q = quantize_uint16(frames, what="projections")
    n = frames.shape[0]
    pixel_module(ds, q, g.n_v, g.n_u, n, (g.bin_mm, g.bin_mm))
    ds.CountsAccumulated = round(float(np.sum(q.values, dtype=np.float64)) * q.slope)
    # NM Multi-frame: frames ordered by energy window, detector, rotation, angular view
    ds.FrameIncrementPointer = [Tag(k) for k in _FRAME_VECTORS]
    nw, nd = len(g.windows), len(heads)
    iw, idet, iview = np.meshgrid(np.arange(nw), np.arange(nd), np.arange(m), indexing="ij")
    ds.EnergyWindowVector = [int(v) + 1 for v in iw.ravel()]
    ds.DetectorVector = [int(v) + 1 for v in idet.ravel()]
    ds.RotationVector = [1] * n
    ds.AngularViewVector = [int(v) + 1 for v in iview.ravel()]
    ds.NumberOfEnergyWindows = nw
    ds.NumberOfDetectors = nd
    ds.NumberOfRotations = 1
    # NM Isotope: the energy windows
    items = []
    for w in g.windows:
        item, rng = Dataset(), Dataset()
        rng.EnergyWindowLowerLimit = ds_str(w.center_kev - w.width_kev / 2)
        rng.EnergyWindowUpperLimit = ds_str(w.center_kev + w.width_kev / 2)
        item.EnergyWindowRangeSequence = DicomSequence([rng])
        item.EnergyWindowName = w.name[:64]
        items.append(item)
    ds.EnergyWindowInformationSequence = DicomSequence(items)
    # NM Detector: one item per head, with its start angle, radii and first-view plane
    dets = []
    half_u, half_v = (g.n_u - 1) / 2 * g.bin_mm, (g.n_v - 1) / 2 * g.bin_mm
    for idx in views:
        t0 = g.angles_deg[idx[0]]
        row, col = detector_orientation_lps(t0)
        th = np.deg2rad(t0)
        d_ras = np.array([np.sin(th), np.cos(th), 0.0])
        u_ras = np.array([np.cos(th), -np.sin(th), 0.0])
        first_pixel_ras = g.radius_mm[idx[0]] * d_ras + half_u * u_ras + np.array([0.0, 0.0, half_v])
        det = Dataset()
        det.CollimatorGridName = g.collimator.name[:64]
        det.CollimatorType = "PARA"
        det.FocalDistance = "0"
        det.ImagePositionPatient = [ds_str(v) for v in lps_ras(first_pixel_ras)]
        det.ImageOrientationPatient = [ds_str(v) for v in (*row, *col)]
        det.StartAngle = ds_str(t0 % 360.0)
        det.RadialPosition = [ds_str(g.radius_mm[i]) for i in idx]
        dets.append(det)
    ds.DetectorInformationSequence = DicomSequence(dets)
    # NM TOMO Acquisition
    rot = Dataset()
    rot.StartAngle = ds_str(g.angles_deg[views[0][0]] % 360.0)
    rot.AngularStep = ds_str(abs(step))
    rot.RotationDirection = "CC" if step > 0 else "CW"
    rot.ScanArc = ds_str(abs(step) * m)
    duration = data.metadata.get("frame_duration_ms", 0)
    rot.ActualFrameDuration = int(duration) if isinstance(duration, int | float) else 0
    rot.NumberOfFramesInRotation = m
    ds.RotationInformationSequence = DicomSequence([rot])
    ds.TypeOfDetectorMotion = "STEP AND SHOOT"
    extra = {
        "collimator": {
            "name": g.collimator.name,
            "fwhm_at_face_mm": g.collimator.fwhm_at_face_mm,
            "fwhm_slope": g.collimator.fwhm_slope,
        },
        "metadata": _jsonable(data.metadata),
    }
    comment = COMMENT_PREFIX + json.dumps(extra, separators=(",", ":"))
    if len(comment) <= 10240:
        ds.ImageComments = comment
    return ds


def write_dicom_projections(
    path: str | os.PathLike[str],
    data: ProjectionData,
    *,
    like: Dataset | str | os.PathLike[str] | None = None,
    series_description: str = "gcomreg projections",
    series_number: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Write projections as one NM Image Storage multi-frame TOMO file (``.dcm`` or a folder).

    Frames are ordered by energy window, detector (head), rotation and angular view (the
    Frame Increment Pointer); every head must have equally spaced views with one common step.
    Counts are quantised to uint16 with one Rescale Slope (exact for integer counts ≤ 65535).
    The collimator model and the metadata travel in Image Comments as JSON. An existing
    ``path`` is replaced only if gcomreg wrote it, or with ``overwrite``.
    """
    check_dicom_output(path, overwrite=overwrite)
    tmpl = as_like(like)
    series = new_series(tmpl, description=series_description, number=series_number)
    ds = projections_dataset(data, like=tmpl, series=series)
    return write_datasets(path, [ds], overwrite=overwrite)


# ----------------------------------------------------------------------------- reading
def _values(item: Dataset, keyword: str) -> list[float]:
    v = item.get(keyword)
    if v is None or v == "":
        return []
    if isinstance(v, str | int | float):
        return [float(v)]
    return [float(x) for x in v]


def _radius(items: list[tuple[Dataset, str]], r: int, k: int, m: int, n_rot: int, src: str) -> float | None:
    """The radius of view ``k`` of rotation ``r`` from the first item with a Radial Position, checked
    against its range (``items``: the items with the names messages give them)."""
    for item, name in items:
        rp = _values(item, "RadialPosition")
        if len(rp) in (1, m, m * n_rot):
            i = 0 if len(rp) == 1 else (k if len(rp) == m else r * m + k)
            where = f"{src}: {name}.RadialPosition" + (f"[{i}]" if len(rp) > 1 else "")
            return _checked(rp[i], "radius_mm", where)
    return None


def _checked(value: float | None, quantity: str, where: str) -> float:
    """A number of the file checked against its physical range; the message names file and attribute."""
    try:
        return check_number(value, quantity, where=where)
    except InputError as exc:
        raise FileFormatError(str(exc)) from exc


def _rescaled(stored: NDArray[np.float64], slope: float, intercept: float, src: str) -> NDArray[np.float32]:
    """Counts = stored × Rescale Slope + Intercept, as float32: a slope or intercept that makes them
    overflow float32, or turns stored counts into values too small for float32 (0 after the
    conversion: a silent zero image), is refused naming both."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        wide = stored * slope + intercept
        counts = wide.astype(np.float32)
    how = f"stored values x Rescale Slope {slope:g} + Rescale Intercept {intercept:g}"
    if not np.all(np.isfinite(counts)):
        raise FileFormatError(f"{src}: the counts ({how}) overflow float32 (beyond 3.4e38): a wrong Rescale Slope?")
    lost = (wide != 0) & (np.abs(wide) < np.finfo(np.float32).tiny)
    if np.any(lost):
        raise FileFormatError(
            f"{src}: the counts ({how}) fall below float32's smallest normal number (1.2e-38) for "
            f"{int(lost.sum())} pixel(s): a wrong Rescale Slope?"
        )
    return counts


def _nth(values: Any, i: int) -> float | None:
    try:
        return float(values[i])
    except (TypeError, ValueError, IndexError, OverflowError):
        return None


def _float(ds: Dataset, keyword: str, where: str) -> float | None:
    """A numeric attribute, or None when absent; present but not a number is an error naming it."""
    v = ds.get(keyword)
    if v is None or v == "":
        return None
    got = get_float(ds, keyword)
    if got is None:
        raise FileFormatError(f"{where}.{keyword} = {str(v)[:40]!r} is not a number")
    return got


def _tomo_file(path: str | os.PathLike[str]) -> Path:
    files = dicom_files(path)
    if len(files) == 1:
        return files[0]
    tomo = [f for f in files if [str(v).upper() for v in read_header(f).get("ImageType", [])][2:3] == ["TOMO"]]
    if len(tomo) != 1:
        raise FileFormatError(f"{path}: holds {len(tomo)} NM TOMO files; give one")
    return tomo[0]


def _window_names(items: list[Dataset]) -> list[str]:
    names = [str(it.get("EnergyWindowName", "") or "").strip() for it in items]
    if "photopeak" in names and len(set(names)) == len(names):
        return names
    out = ["photopeak"]
    for i, name in enumerate(names[1:], start=2):
        out.append(name if name and name not in out else f"window{i}")
    return out


@dicom_errors
def read_dicom_projections(path: str | os.PathLike[str], *, radius_mm: float | None = None) -> ProjectionData:
    """Read an NM TOMO file (or the one in a folder) as :class:`ProjectionData`.

    Angles follow the mapping in the module docstring (θ = DICOM angle). The radius per view
    comes from Radial Position (Detector Information, else Rotation Information Sequence);
    ``radius_mm`` is used only when the file has none. Views are ordered by head, rotation and
    angular view; windows by the energy window vector, the photopeak first.
    """
    f = _tomo_file(path)
    src = str(f)
    ds = read_header(f, pixels=True)
    if str(ds.get("SOPClassUID", "")) != NM_STORAGE:
        raise FileFormatError(f"{src}: not an NM image (SOP class {ds.get('SOPClassUID', '?')})")
    itype = [str(v).upper() for v in ds.get("ImageType", [])]
    kind = itype[2] if len(itype) > 2 else ""
    if kind != "TOMO":
        raise FileFormatError(f"{src}: NM Image Type {kind or '(none)'}, not TOMO projections")
    slope = get_float(ds, "RescaleSlope", 1.0) or 1.0
    intercept = get_float(ds, "RescaleIntercept", 0.0) or 0.0
    if not (math.isfinite(slope) and math.isfinite(intercept) and slope > 0):
        raise FileFormatError(
            f"{src}: Rescale Slope {slope:g} and Rescale Intercept {intercept:g}: counts need a finite positive "
            "slope and a finite intercept"
        )
    pix = _rescaled(decode_pixels(ds, src), slope, intercept, src)
    n = pix.shape[0]
    vec: dict[str, list[int]] = {}
    for kw in _FRAME_VECTORS[:3]:
        vals = int_values(ds, kw, source=src) or [1] * n
        if len(vals) != n:
            raise FileFormatError(f"{src}: {kw} has {len(vals)} values for {n} frames")
        vec[kw] = vals
    given_views = int_values(ds, "AngularViewVector", source=src)
    if given_views is not None:
        views = given_views
        if len(views) != n:
            raise FileFormatError(f"{src}: AngularViewVector has {len(views)} values for {n} frames")
    else:  # frames of one (window, detector, rotation) follow each other in view order
        seen: dict[tuple[int, int, int], int] = {}
        views = []
        for i in range(n):
            key = (vec["EnergyWindowVector"][i], vec["DetectorVector"][i], vec["RotationVector"][i])
            seen[key] = seen.get(key, 0) + 1
            views.append(seen[key])
    rots = list(ds.get("RotationInformationSequence") or [])
    dets = list(ds.get("DetectorInformationSequence") or [])
    if not rots:
        raise FileFormatError(
            f"{src}: missing geometry: no Rotation Information Sequence (start angle, angular step, direction)"
        )
    tilt = [get_float(d, "GantryDetectorTilt", 0.0) or 0.0 for d in dets]
    if any(not abs(t) <= 1e-3 for t in tilt):  # NaN too
        tilted = next(t for t in tilt if not abs(t) <= 1e-3)
        raise FileFormatError(
            f"{src}: detector tilt {tilted:g} deg is not supported "
            "(the rotation axis must be parallel to the detector's v axis)"
        )
    cor = [get_float(d, "CenterOfRotationOffset", 0.0) or 0.0 for d in dets]
    if any(abs(c) > 1e-3 for c in cor):
        warnings.warn(
            f"{src}: a centre-of-rotation offset of {max(cor, key=abs):g} mm is ignored",
            MethodWarning,
            stacklevel=2,
        )
    for kw, limit in (("DetectorVector", 64), ("RotationVector", len(rots)), ("EnergyWindowVector", n)):
        outside = [v for v in vec[kw] if not 1 <= v <= limit]
        if outside:
            raise FileFormatError(f"{src}: {kw} holds {outside[0]}; its values run from 1 to {limit} here")
    if any(not 1 <= v <= n for v in views):
        raise FileFormatError(f"{src}: AngularViewVector holds {max(views, key=lambda v: abs(v))}; views run from 1")
    det0_start = _float(dets[0], "StartAngle", f"{src}: DetectorInformationSequence[1]") if dets else None
    if det0_start is not None:
        _checked(det0_start, "angle_deg", f"{src}: DetectorInformationSequence[1].StartAngle")
    keys = sorted({(vec["DetectorVector"][i], vec["RotationVector"][i], views[i]) for i in range(n)})
    _checked(len(keys), "n_views", f"{src}: the number of views (detector, rotation, angular view)")
    angles, radii, heads = [], [], []
    missing_radius = False
    for d, r, k in keys:
        ri = rots[r - 1]
        rot = f"{src}: RotationInformationSequence[{r}]"
        start, step = _float(ri, "StartAngle", rot), _float(ri, "AngularStep", rot)
        direction = str(ri.get("RotationDirection", "")).upper()
        if start is None or step is None or direction not in ("CW", "CC"):
            raise FileFormatError(
                f"{src}: missing geometry: rotation {r} lacks Start Angle, Angular Step or Rotation Direction (CW/CC)"
            )
        start = _checked(start, "angle_deg", f"{rot}.StartAngle")
        step = _checked(step, "step_deg", f"{rot}.AngularStep")
        det = dets[d - 1] if 1 <= d <= len(dets) else Dataset()
        det_start = _float(det, "StartAngle", f"{src}: DetectorInformationSequence[{d}]")
        if det_start is not None:
            det_start = _checked(det_start, "angle_deg", f"{src}: DetectorInformationSequence[{d}].StartAngle")
        head_start = start + (det_start - det0_start) if det_start is not None and det0_start is not None else start
        sign = 1.0 if direction == "CC" else -1.0
        angles.append((head_start + sign * (k - 1) * step) % 360.0)
        per_rot = get_int(ri, "NumberOfFramesInRotation", 0, source=src) or max(kk for _, rr, kk in keys if rr == r)
        items = [(det, f"DetectorInformationSequence[{d}]"), (ri, f"RotationInformationSequence[{r}]")]
        rad = _radius(items, r - 1, k - 1, per_rot, len(rots), src)
        if rad is None:
            missing_radius = True
            rad = radius_mm if radius_mm is not None else 0.0
        radii.append(rad)
        heads.append(d - 1)
    if missing_radius and radius_mm is None:
        raise FileFormatError(
            f"{src}: missing geometry: no Radial Position (radius of rotation); give the radius explicitly"
        )
    if missing_radius:
        _checked(radius_mm, "radius_mm", f"{src}: the radius given for a file without Radial Position")
    sp = ds.get("PixelSpacing")
    if sp is None or len(sp) != 2:
        raise FileFormatError(f"{src}: missing geometry: no Pixel Spacing")
    spacing = [_checked(_nth(sp, i), "bin_mm", f"{src}: PixelSpacing[{i}]") for i in (0, 1)]
    if abs(spacing[0] - spacing[1]) > 1e-4 * spacing[0]:
        raise FileFormatError(f"{src}: non-square detector bins ({spacing[0]:g} x {spacing[1]:g} mm)")
    # the frames' orientation: gcomreg's convention unless the detector item says otherwise
    flip_cols = flip_rows = False
    if dets and dets[0].get("ImageOrientationPatient") not in (None, ""):
        iop = np.array([float(x) for x in dets[0].ImageOrientationPatient])
        if iop.size != 6 or not np.all(np.isfinite(iop)):
            raise FileFormatError(
                f"{src}: DetectorInformationSequence[1].ImageOrientationPatient = {iop.tolist()}: "
                "six finite direction cosines are needed"
            )
        row, col = detector_orientation_lps(angles[0])
        cr, cc = float(iop[:3] @ row), float(iop[3:] @ col)
        if abs(abs(cr) - 1) > 1e-3 or abs(abs(cc) - 1) > 1e-3:
            raise FileFormatError(
                f"{src}: the detector orientation {iop.tolist()} is not a view of "
                "the patient with the rotation axis along the columns"
            )
        flip_cols, flip_rows = cr < 0, cc < 0
    ew_items = list(ds.get("EnergyWindowInformationSequence") or [])
    n_windows = max(vec["EnergyWindowVector"])
    unused = sorted(set(range(1, n_windows + 1)) - set(vec["EnergyWindowVector"]))
    if unused:
        raise FileFormatError(f"{src}: EnergyWindowVector never names window {unused[0]} of 1 to {n_windows}")
    while len(ew_items) < n_windows:
        ew_items.append(Dataset())
    names = _window_names(ew_items[:n_windows])
    windows_def = []
    for i, (item, name) in enumerate(zip(ew_items[:n_windows], names, strict=True), start=1):
        rng = item.EnergyWindowRangeSequence[0] if item.get("EnergyWindowRangeSequence") else Dataset()
        where = f"{src}: EnergyWindowInformationSequence[{i}].EnergyWindowRangeSequence[1]"
        lo, hi = (_float(rng, kw, where) for kw in ("EnergyWindowLowerLimit", "EnergyWindowUpperLimit"))
        lo = _checked(lo, "energy_kev", f"{where}.EnergyWindowLowerLimit") if lo is not None else 0.0
        hi = _checked(hi, "energy_kev", f"{where}.EnergyWindowUpperLimit") if hi is not None else 0.0
        if hi < lo:
            if hi == 0.0:
                hi = lo  # an upper limit missing: a window of unknown width
            else:
                raise FileFormatError(f"{where}: the energy window's upper limit {hi:g} keV is below its lower {lo:g}")
        windows_def.append(EnergyWindow(name, (lo + hi) / 2, hi - lo))
    extra: dict[str, Any] = {}
    comment = str(ds.get("ImageComments", "") or "")
    if comment.startswith(COMMENT_PREFIX):
        try:
            extra = json.loads(comment[len(COMMENT_PREFIX) :])
        except json.JSONDecodeError:
            extra = {}
    col_d = extra.get("collimator", {}) if isinstance(extra.get("collimator"), dict) else {}
    where = f"{src}: ImageComments ({COMMENT_PREFIX.strip()}) collimator"
    collimator = Collimator(
        fwhm_at_face_mm=_checked(
            col_d.get("fwhm_at_face_mm", Collimator.fwhm_at_face_mm), "fwhm_at_face_mm", f"{where}.fwhm_at_face_mm"
        ),
        fwhm_slope=_checked(col_d.get("fwhm_slope", Collimator.fwhm_slope), "fwhm_slope", f"{where}.fwhm_slope"),
        name=str(col_d.get("name", (dets[0].get("CollimatorGridName") if dets else None) or Collimator.name)),
    )
    order = sorted(range(n_windows), key=lambda i: names[i] != "photopeak")
    n_u = int(_checked(get_int(ds, "Columns", 0, source=src), "n_bins", f"{src}: Columns"))
    n_v = int(_checked(get_int(ds, "Rows", 0, source=src), "n_bins", f"{src}: Rows"))
    try:
        geometry = AcquisitionGeometry(
            angles_deg=tuple(angles),
            radius_mm=tuple(radii),
            head=tuple(heads),
            n_u=n_u,
            n_v=n_v,
            bin_mm=spacing[0],
            collimator=collimator,
            windows=tuple(windows_def[i] for i in order),
        )
    except InputError as exc:
        raise FileFormatError(f"{src}: bad acquisition geometry ({exc})") from exc
    # every (window, view) exactly once, checked before the windows' arrays are made
    view_of = {key: i for i, key in enumerate(keys)}
    slot: dict[tuple[int, int], int] = {}
    for i in range(n):
        w, j = vec["EnergyWindowVector"][i], view_of[(vec["DetectorVector"][i], vec["RotationVector"][i], views[i])]
        if (w, j) in slot:
            d, r, k = keys[j]
            raise FileFormatError(
                f"{src}: frames {slot[(w, j)] + 1} and {i + 1} are both energy window {w}, detector {d}, "
                f"rotation {r}, view {k}"
            )
        slot[(w, j)] = i
    for w in range(1, n_windows + 1):
        have = sum(1 for ww, _ in slot if ww == w)
        if have < len(keys):
            raise FileFormatError(f"{src}: window {names[w - 1]!r} lacks {len(keys) - have} of the {len(keys)} views")
    stacks = {w.name: np.zeros((len(keys), pix.shape[1], pix.shape[2]), dtype=np.float32) for w in windows_def}
    for (w, j), i in slot.items():
        stacks[names[w - 1]][j] = pix[i]
    out: dict[str, NDArray[np.float32]] = {}
    for name, frames in stacks.items():
        try:
            check_counts(frames, where=f"{src}: the {name} window (stored values x Rescale Slope + Intercept)")
        except InputError as exc:
            raise FileFormatError(str(exc)) from exc
        if flip_cols:
            frames = frames[:, :, ::-1]
        if flip_rows:
            frames = frames[:, ::-1, :]
        out[name] = np.ascontiguousarray(_bins_from_frames(frames), dtype=np.float32)
    metadata = dict(extra.get("metadata", {})) if isinstance(extra.get("metadata"), dict) else {}
    return ProjectionData(geometry=geometry, windows=out, metadata=metadata)
