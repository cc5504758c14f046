"""PET Image Storage: writing volumes (static or dynamic series) and the PET attributes ↔ BIDS-PET
keys (docs/dicom.md, "PET").

PET images are single-frame (the PET Image IOD has no multi-frame form), so a volume is a
folder of slices: Image Plane module per slice (Image Position / Orientation (Patient), LPS+),
16-bit unsigned pixels with one Rescale Slope per slice file (intercept 0, error ≤ slope / 2). A
series of volumes is a DYNAMIC series, Image Index = time slice · slices + slice. With frame
times (:class:`~gcomreg.timing.FrameTimes`) every slice of frame ``k`` carries:

* Series Date/Time = ``TimeZero + ScanStart`` (the series' reference time; BIDS TimeZero and
  ScanStart from the metadata, else the time of writing);
* Acquisition Date/Time = ``TimeZero + FrameTimesStart[k]`` (the frame's start, as the PET Image
  module defines it for DYNAMIC series);
* Actual Frame Duration = ``FrameDuration[k]`` (ms);
* Frame Reference Time = the frame's start after the series reference plus its decay-weighted
  mean time (ms; :func:`~gcomreg.io.bidspet.decay_weighted_offset_s`), the standard's definition.

So reading it back (:mod:`gcomreg.io.dicom.assembly`) gives the same frames and times. Units
come from the metadata's ``Units`` (Bq/mL and its multiples are written as BQML, the values
scaled to Bq/mL; counts as CNTS; unknown: PROPCNTS, proportional to counts), the decay
correction from ``ImageDecayCorrected`` / ``ImageDecayCorrectionTime`` (START or ADMIN), the
radiopharmaceutical from ``TracerName``, ``TracerRadionuclide``, ``InjectedRadioactivity`` and
``InjectionStart`` (or from ``like``), Reconstruction Diameter from the metadata or ``like``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.uid import PositronEmissionTomographyImageStorage

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.bidspet import (
    HALF_LIFE_S,
    RADIONUCLIDE_CODES,
    canonical_radionuclide,
    decay_weighted_offset_s,
    format_clock,
    half_life_s,
    parse_clock,
    unit_info,
)
from gcomreg.io.dicom.common import Series, base_dataset, ds_str, get_float
from gcomreg.io.dicom.dicomtime import dicom_date_time, epoch_to_da_tm, parse_dt, series_time
from gcomreg.io.dicom.fov import fov_to_dicom
from gcomreg.io.dicom.pixels import nm_common_modules, pixel_module, quantize_uint16, volume_planes
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["pet_datasets", "pet_metadata", "radionuclide_half_life_s"]

#: Tolerance (s) for matching the decay correction time to the scan or injection start.
DECAY_TIME_TOLERANCE_S = 0.5

#: Injected radioactivity units and their factor to Bq.
ACTIVITY_TO_BQ = {"Bq": 1.0, "kBq": 1e3, "MBq": 1e6, "GBq": 1e9, "mCi": 3.7e7, "uCi": 3.7e4}


# ----------------------------------------------------------------------------- reading
def _radiopharmaceutical(ds: Dataset) -> Dataset | None:
    seq = ds.get("RadiopharmaceuticalInformationSequence")
    return seq[0] if seq else None


def radionuclide_half_life_s(ds: Dataset) -> float | None:
    """The half-life (s): Radionuclide Half Life of the Radiopharmaceutical Information Sequence,
    else that of the radionuclide its code names, else ``None``."""
    rp = _radiopharmaceutical(ds)
    if rp is None:
        return None
    h = get_float(rp, "RadionuclideHalfLife")
    if h is not None and math.isfinite(h) and h > 0:
        return h
    code = rp.get("RadionuclideCodeSequence")
    if code:
        return half_life_s(str(code[0].get("CodeMeaning", "")))
    return None


def pet_metadata(ds: Dataset, *, reference_s: float | None, source: str) -> dict[str, Any]:
    """BIDS-PET keys from the PET attributes of a series' first file.

    ``reference_s`` (DICOM epoch seconds, :mod:`gcomreg.io.dicom.dicomtime`) is the time the
    frame starts are relative to: it becomes ``TimeZero`` (``ScanStart`` 0), and the injection
    and decay times are given relative to it. A Units value gcomreg does not know is a
    :class:`FileFormatError` naming it.
    """
    meta: dict[str, Any] = {}
    for bids, keyword in (
        ("Manufacturer", "Manufacturer"),
        ("ManufacturersModelName", "ManufacturerModelName"),
        ("InstitutionName", "InstitutionName"),
        ("BodyPart", "BodyPartExamined"),
        ("AttenuationCorrection", "AttenuationCorrectionMethod"),
        ("ReconMethodName", "ReconstructionMethod"),
    ):
        v = str(ds.get(keyword, "") or "").strip()
        if v:
            meta[bids] = v
    units = str(ds.get("Units", "") or "").strip()
    if units:
        info = unit_info(units)
        if info is None:
            raise FileFormatError(
                f"{source}: Units (0054,1001) {units!r} is not a unit of PET images gcomreg knows "
                "(BQML, CNTS, CPS, PROPCNTS, PROPCPS, GML)"
            )
        meta["Units"] = info.name
    diameter = get_float(ds, "ReconstructionDiameter")
    if diameter is not None and math.isfinite(diameter) and diameter > 0:
        meta["ReconstructionDiameter"] = diameter
    rp = _radiopharmaceutical(ds)
    injection: float | None = None
    if rp is not None:
        name = str(rp.get("Radiopharmaceutical", "") or "").strip()
        if name:
            meta["TracerName"] = name
        code = rp.get("RadionuclideCodeSequence")
        nuclide = canonical_radionuclide(str(code[0].get("CodeMeaning", ""))) if code else None
        if nuclide:
            meta["TracerRadionuclide"] = nuclide
        dose = get_float(rp, "RadionuclideTotalDose")
        if dose is not None and math.isfinite(dose) and dose > 0:
            meta["InjectedRadioactivity"] = dose / 1e6
            meta["InjectedRadioactivityUnits"] = "MBq"
        injection = parse_dt(rp.get("RadiopharmaceuticalStartDateTime"))
        if injection is None:
            injection = dicom_date_time(rp, "", "RadiopharmaceuticalStartTime", fallback_date=ds.get("SeriesDate"))
    if reference_s is not None:
        meta["TimeZero"] = format_clock(reference_s % 86400.0)
        meta["ScanStart"] = 0.0
        if injection is not None:
            meta["InjectionStart"] = round(injection - reference_s, 6)
    decay = str(ds.get("DecayCorrection", "") or "").strip().upper()
    if decay == "NONE":
        meta["ImageDecayCorrected"] = False
    elif decay in ("START", "ADMIN"):
        meta["ImageDecayCorrected"] = True
        if decay == "ADMIN" and "InjectionStart" in meta:
            meta["ImageDecayCorrectionTime"] = meta["InjectionStart"]
        elif decay == "START" and reference_s is not None:
            ref = series_time(ds)
            meta["ImageDecayCorrectionTime"] = round((ref - reference_s) if ref is not None else 0.0, 6)
    return meta


# ----------------------------------------------------------------------------- writing
def _units_for_dicom(metadata: Mapping[str, Any]) -> tuple[str, float]:
    """(DICOM Units, factor the values are multiplied by) for the metadata's Units."""
    u = metadata.get("Units")
    if not isinstance(u, str):
        return "PROPCNTS", 1.0
    info = unit_info(u)
    if info is None:
        raise InputError(f"Units {u!r} is not a unit of PET images gcomreg knows")
    return info.dicom, info.to_bq_per_ml or 1.0


def _reference(metadata: Mapping[str, Any], now: tuple[str, str]) -> tuple[float, float]:
    """(epoch seconds of TimeZero, ScanStart s): TimeZero on the date of writing when given,
    else the time of writing with ScanStart 0."""
    date = float(dicom_date_time(_date_only(now[0]), "SeriesDate", "SeriesTime") or 0.0)
    scan_start = float(metadata.get("ScanStart", 0.0) or 0.0)
    tz = metadata.get("TimeZero")
    if isinstance(tz, str):
        return date + parse_clock(tz, what="TimeZero"), scan_start
    t = now[1]
    clock = int(t[:2]) * 3600 + int(t[2:4]) * 60 + int(t[4:6])
    return date + clock, 0.0


def _date_only(da: str) -> Dataset:
    ds = Dataset()
    ds.SeriesDate, ds.SeriesTime = da, "000000"
    return ds


def _decay_correction(metadata: Mapping[str, Any], scan_start: float) -> str:
    if not metadata.get("ImageDecayCorrected"):
        return "NONE"
    when = metadata.get("ImageDecayCorrectionTime")
    injection = metadata.get("InjectionStart")
    if isinstance(when, int | float) and isinstance(injection, int | float):
        if abs(when - injection) <= DECAY_TIME_TOLERANCE_S and abs(when - scan_start) > DECAY_TIME_TOLERANCE_S:
            return "ADMIN"
    if isinstance(when, int | float) and abs(when - scan_start) > DECAY_TIME_TOLERANCE_S:
        warnings.warn(
            f"the images are decay-corrected to {when:g} s, neither the scan start ({scan_start:g} s) nor the "
            "injection; DICOM can say only START or ADMIN: written as START",
            MethodWarning,
            stacklevel=4,
        )
    return "START"


def _radiopharmaceutical_item(metadata: Mapping[str, Any], zero_s: float) -> Dataset | None:
    """A Radiopharmaceutical Information item from the BIDS keys, or ``None`` without them."""
    name = metadata.get("TracerName")
    nuclide = canonical_radionuclide(str(metadata.get("TracerRadionuclide", "")))
    if not isinstance(name, str) and nuclide is None:
        return None
    item = Dataset()
    if isinstance(name, str):
        item.Radiopharmaceutical = name[:64]
    injection = metadata.get("InjectionStart")
    if isinstance(injection, int | float):
        da, tm = epoch_to_da_tm(zero_s + float(injection))
        item.RadiopharmaceuticalStartTime = tm
        item.RadiopharmaceuticalStartDateTime = da + tm
    dose = metadata.get("InjectedRadioactivity")
    factor = ACTIVITY_TO_BQ.get(str(metadata.get("InjectedRadioactivityUnits", "")))
    if isinstance(dose, int | float) and not isinstance(dose, bool) and factor is not None and dose > 0:
        item.RadionuclideTotalDose = ds_str(float(dose) * factor)
    if nuclide is not None and nuclide in HALF_LIFE_S:
        item.RadionuclideHalfLife = ds_str(HALF_LIFE_S[nuclide])
    if nuclide is not None and nuclide in RADIONUCLIDE_CODES:
        value, meaning = RADIONUCLIDE_CODES[nuclide]
        code = Dataset()
        code.CodeValue, code.CodingSchemeDesignator, code.CodeMeaning = value, "SCT", meaning
        item.RadionuclideCodeSequence = DicomSequence([code])
    return item


def pet_datasets(
    volumes: Sequence[Volume],
    *,
    like: Dataset | None,
    series: Series,
    times: FrameTimes | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> list[Dataset]:
    """One PET Image Storage dataset per slice of every volume (volume-major order); with
    ``times`` a DYNAMIC series whose timing attributes give those times back (module docstring)."""
    meta = dict(metadata or {})
    n_vol = len(volumes)
    if times is not None and len(times) != n_vol:
        raise InputError(f"{len(times)} frame times for {n_vol} volumes")
    units, scale = _units_for_dicom(meta)
    half = half_life_s(str(meta.get("TracerRadionuclide", ""))) or (_like_half_life(like) if like is not None else None)
    rp_item = None
    out: list[Dataset] = []
    zero_s = scan_start = 0.0
    decay = _decay_correction(meta, float(meta.get("ScanStart", 0.0) or 0.0))
    diameter = meta.get("ReconstructionDiameter")
    if not isinstance(diameter, int | float) and like is not None:
        diameter = get_float(like, "ReconstructionDiameter")
    for t, vol in enumerate(volumes):
        planes = volume_planes(vol)
        n_slices, rows, columns = planes.frames.shape
        normal = np.cross(planes.row_dir_lps, planes.col_dir_lps)
        frames = planes.frames
        if float(frames.min()) < 0:
            warnings.warn(
                f"volume {t + 1} has negative values (down to {float(frames.min()):.4g}); they are stored as 0",
                MethodWarning,
                stacklevel=3,
            )
            frames = np.maximum(frames, 0.0)
        if scale != 1.0:
            frames = frames * scale
        for k in range(n_slices):
            index = t * n_slices + k + 1
            ds = base_dataset(
                PositronEmissionTomographyImageStorage, like=like, modality="PT", series=series, instance_number=index
            )
            if t == 0 and k == 0:
                zero_s, scan_start = _reference(meta, (ds.SeriesDate, ds.SeriesTime))
                rp_item = _radiopharmaceutical_item(meta, zero_s)
            nm_common_modules(ds, like, like_modality="PT")
            if rp_item is not None:
                ds.RadiopharmaceuticalInformationSequence = DicomSequence([rp_item])
            # PET Series
            ds.Units = units
            ds.CountsSource = "EMISSION"
            ds.SeriesType = ["DYNAMIC" if n_vol > 1 else "STATIC", "IMAGE"]
            ds.CorrectedImage = ["DECY"] if decay != "NONE" else ""
            ds.DecayCorrection = decay
            ds.CollimatorType = "NONE"
            ds.NumberOfSlices = n_slices
            if n_vol > 1:
                ds.NumberOfTimeSlices = n_vol
            if isinstance(diameter, int | float) and math.isfinite(diameter) and diameter > 0:
                ds.ReconstructionDiameter = ds_str(float(diameter))
            fov_to_dicom(ds, vol.fov)  # the frames' own field of view, where they have one
            # Image Plane
            position = planes.position_lps + k * planes.slice_spacing_mm * normal
            ds.ImagePositionPatient = [ds_str(v) for v in position]
            ds.ImageOrientationPatient = [ds_str(v) for v in (*planes.row_dir_lps, *planes.col_dir_lps)]
            ds.SliceThickness = ds_str(planes.slice_spacing_mm)
            ds.SliceLocation = ds_str(float(position @ normal))
            # PET Image
            ds.ImageType = ["DERIVED", "PRIMARY"]
            ds.ImageIndex = index
            if times is None:
                ds.FrameReferenceTime = "0"
                ds.AcquisitionDate = ds.ContentDate
                ds.AcquisitionTime = ds.ContentTime
                ds.ActualFrameDuration = ""
            else:
                start, dur = float(times.start_s[t]), float(times.duration_s[t])
                ds.SeriesDate, ds.SeriesTime = epoch_to_da_tm(zero_s + scan_start)
                ds.AcquisitionDate, ds.AcquisitionTime = epoch_to_da_tm(zero_s + start)
                ds.ActualFrameDuration = round(dur * 1000.0)
                reference_ms = (start - scan_start + decay_weighted_offset_s(dur, half)) * 1000.0
                ds.FrameReferenceTime = ds_str(round(reference_ms, 3))
                if decay != "NONE":
                    ds.DecayFactor = ds_str(_decay_factor(meta, t, start, dur, half, decay, scan_start))
            q = quantize_uint16(frames[k])
            pixel_module(ds, q, rows, columns, 1, planes.pixel_spacing_mm)
            del ds.NumberOfFrames  # PET images are single-frame
            out.append(ds)
    if times is not None:
        _check_durations(times)
    return out


def _like_half_life(like: Dataset) -> float | None:
    try:
        return radionuclide_half_life_s(like)
    except (TypeError, ValueError, AttributeError):
        return None


def _decay_factor(
    meta: Mapping[str, Any], t: int, start: float, dur: float, half: float | None, decay: str, scan_start: float
) -> float:
    """Decay Factor (0054,1321) of frame ``t``: the metadata's ``DecayCorrectionFactor[t]`` when
    given, else ``2^((t_ref − t_corr) / half-life)`` with ``t_ref`` the frame's decay-weighted
    mean time and ``t_corr`` the time corrected to (1 without a half-life)."""
    given = meta.get("DecayCorrectionFactor")
    if isinstance(given, list) and t < len(given) and isinstance(given[t], int | float) and given[t] > 0:
        return float(given[t])
    if half is None:
        return 1.0
    corrected_to = scan_start
    if decay == "ADMIN" and isinstance(meta.get("InjectionStart"), int | float):
        corrected_to = float(meta["InjectionStart"])
    return float(2.0 ** ((start + decay_weighted_offset_s(dur, half) - corrected_to) / half))


def _check_durations(times: FrameTimes) -> None:
    """Actual Frame Duration is whole milliseconds: say so when the times have finer durations."""
    ms = times.duration_s * 1000.0
    off = float(np.max(np.abs(ms - np.round(ms))))
    if off > 1e-6:
        warnings.warn(
            f"frame durations are stored in whole milliseconds (DICOM Actual Frame Duration); rounded by up to "
            f"{off:.3g} ms",
            MethodWarning,
            stacklevel=4,
        )
