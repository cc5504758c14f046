"""Dynamic PET DICOM series built by hand (pydicom, not gcomreg's writers), tag by tag, so that the
series assembly is tested against timing stated here.

:func:`pt_series` gives one single-frame PET Image Storage dataset per slice and frame, with the
attributes a scanner fills for a DYNAMIC series (Image Index, Number of Slices / Time Slices,
Acquisition Date/Time = frame start, Actual Frame Duration, Frame Reference Time = start after
the series time plus the decay-weighted mean time); tests then drop or change attributes to
play a vendor's variant.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import ExplicitVRLittleEndian, PositronEmissionTomographyImageStorage, generate_uid

AXIAL = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
F18_HALF_LIFE_S = 6586.2
SERIES_DATE = "20250314"
SERIES_SECONDS = 10 * 3600 + 15 * 60  # 10:15:00


def hms(seconds: float) -> str:
    """DICOM TM of seconds after midnight, with microseconds."""
    us = round(seconds * 1e6)
    h, r = divmod(us, 3600 * 10**6)
    m, r = divmod(r, 60 * 10**6)
    s, f = divmod(r, 10**6)
    return f"{h:02d}{m:02d}{s:02d}.{f:06d}"


def mean_time_offset_s(duration_s: float, half_life_s: float = F18_HALF_LIFE_S) -> float:
    lam = math.log(2.0) / half_life_s
    x = lam * duration_s
    return math.log(x / (1.0 - math.exp(-x))) / lam


def pt_series(
    stored: list[np.ndarray],
    starts_s: list[float],
    durations_s: list[float],
    *,
    spacing_mm: float = 3.0,
    pixel_mm: float = 2.0,
    series_seconds: float = SERIES_SECONDS,
    series_type: str = "DYNAMIC",
    units: str = "BQML",
    slope: float = 0.5,
) -> list[list[Dataset]]:
    """``stored[t]`` is frame t's uint16 pixels ``(slices, rows, columns)``; returns the datasets
    as ``[frame][slice]``. Frame starts are seconds after the Series Time."""
    n_slices = stored[0].shape[0]
    series_uid, study_uid, for_uid = generate_uid(), generate_uid(), generate_uid()
    rp = Dataset()
    rp.Radiopharmaceutical = "FDG"
    rp.RadionuclideTotalDose = "185000000"
    rp.RadionuclideHalfLife = str(F18_HALF_LIFE_S)
    rp.RadiopharmaceuticalStartTime = hms(series_seconds - 40.0)
    code = Dataset()
    code.CodeValue, code.CodingSchemeDesignator, code.CodeMeaning = "C-111A1", "SRT", "^18^Fluorine"
    rp.RadionuclideCodeSequence = Sequence([code])
    out: list[list[Dataset]] = []
    for t, frame in enumerate(stored):
        row = []
        for k in range(n_slices):
            ds = Dataset()
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID = PositronEmissionTomographyImageStorage
            meta.MediaStorageSOPInstanceUID = generate_uid()
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds.file_meta = meta
            ds.SOPClassUID = PositronEmissionTomographyImageStorage
            ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
            ds.Modality = "PT"
            ds.Manufacturer = "SIEMENS"
            ds.ManufacturerModelName = "Biograph128"
            ds.PatientName, ds.PatientID = "Dynamic^Phantom", "PET1"
            ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study_uid, series_uid, for_uid
            ds.SeriesNumber = 7
            ds.SeriesDate = ds.AcquisitionDate = ds.ContentDate = SERIES_DATE
            ds.SeriesTime = hms(series_seconds)
            ds.AcquisitionTime = hms(series_seconds + starts_s[t])
            ds.ContentTime = hms(series_seconds + starts_s[t] + durations_s[t] + 5.0)
            ds.SeriesType = [series_type, "IMAGE"]
            ds.Units = units
            ds.DecayCorrection = "START"
            ds.CorrectedImage = ["DECY", "ATTN"]
            ds.NumberOfSlices = n_slices
            ds.NumberOfTimeSlices = len(stored)
            ds.ImageIndex = t * n_slices + k + 1
            ds.InstanceNumber = t * n_slices + k + 1
            ds.ActualFrameDuration = round(durations_s[t] * 1000)
            ref_ms = (starts_s[t] + mean_time_offset_s(durations_s[t])) * 1000.0
            ds.FrameReferenceTime = f"{ref_ms:.3f}"
            ds.DecayFactor = "1.0"
            ds.RadiopharmaceuticalInformationSequence = Sequence([rp])
            ds.ImagePositionPatient = ["-20.0", "-18.0", f"{k * spacing_mm:.4f}"]
            ds.ImageOrientationPatient = [str(v) for v in AXIAL]
            ds.PixelSpacing = [str(pixel_mm), str(pixel_mm)]
            ds.SliceThickness = str(spacing_mm)
            ds.RescaleSlope, ds.RescaleIntercept = str(slope), "0"
            px = np.asarray(frame[k], dtype=np.uint16)
            ds.Rows, ds.Columns = px.shape
            ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
            ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
            ds.PixelData = px.tobytes()
            row.append(ds)
        out.append(row)
    return out


def stored_frames(n_frames: int, shape=(4, 6, 5), *, seed: int = 0) -> list[np.ndarray]:
    """Distinct uint16 pixels per frame, ``(slices, rows, columns)``: frame t's values are
    ``1000·(t+1) + noise``, so a frame put in the wrong place is seen."""
    rng = np.random.default_rng(seed)
    return [(1000 * (t + 1) + rng.integers(0, 500, shape)).astype(np.uint16) for t in range(n_frames)]


def save_series(series: list[list[Dataset]], folder: Path, *, name=None) -> list[Path]:
    """Save ``[frame][slice]`` datasets into ``folder`` (``name(t, k)`` or ``f{t}_s{k}.dcm``)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for t, row in enumerate(series):
        for k, ds in enumerate(row):
            p = folder / (name(t, k) if name is not None else f"f{t}_s{k}.dcm")
            ds.save_as(str(p), enforce_file_format=True)
            paths.append(p)
    return paths
