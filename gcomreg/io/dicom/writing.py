"""Writing volumes as NM Image Storage, multi-frame RECON TOMO (docs/dicom.md).

One volume is one file: its slices are the frames (Frame Increment Pointer = Slice Vector),
placed by the Detector Information Sequence's Image Position / Orientation (Patient) (LPS+)
and a positive Spacing Between Slices. Counts are stored as 16-bit unsigned integers with one
Rescale Slope per file (intercept 0), so a stored value ``q`` means ``q · slope`` and no voxel
is off by more than ``slope / 2``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.tag import Tag
from pydicom.uid import NuclearMedicineImageStorage, generate_uid

from gcomreg.errors import InputError, MethodWarning
from gcomreg.io.atomic import atomic_path
from gcomreg.io.dicom.common import (
    as_like,
    atomic_dicom_folder,
    base_dataset,
    check_dicom_output,
    ds_str,
    frame_of_reference_for,
    is_folder_target,
    lps_ras,
    save_dataset,
)
from gcomreg.volume import Volume

__all__ = ["Quantized", "VolumePlanes", "quantize_uint16", "volume_planes", "write_dicom_image"]

UINT16_MAX = 65535
#: Modalities :func:`write_dicom_image` writes: NM Image Storage, PET Image Storage.
MODALITIES = ("NM", "PT")


@dataclass(frozen=True)
class Quantized:
    """Counts stored as uint16 ``values`` meaning ``values · slope_text`` (intercept 0)."""

    values: NDArray[np.uint16]
    slope: float
    slope_text: str  # the Decimal String written; ``slope == float(slope_text)``


def quantize_uint16(data: NDArray[np.floating], *, what: str = "image") -> Quantized:
    """Quantise non-negative values to uint16 with one slope: error at most ``slope / 2``.

    Integer data in [0, 65535] are stored exactly (slope 1). Negative values are clipped to 0
    with a warning (an NM image holds counts); NaN or Inf are refused.
    """
    d = np.asarray(data, dtype=np.float64)
    if not np.all(np.isfinite(d)):
        raise InputError(f"the {what} holds NaN or Inf; DICOM stores finite counts")
    lo = float(d.min()) if d.size else 0.0
    if lo < 0:
        warnings.warn(
            f"the {what} has negative values (down to {lo:.4g}); they are stored as 0",
            MethodWarning,
            stacklevel=3,
        )
        d = np.maximum(d, 0.0)
    hi = float(d.max()) if d.size else 0.0
    if hi == 0.0 or (hi <= UINT16_MAX and np.array_equal(d, np.round(d))):
        text = "1"
    else:
        text = ds_str(hi / UINT16_MAX)
    slope = float(text)
    q = np.clip(np.rint(d / slope), 0, UINT16_MAX).astype(np.uint16)
    return Quantized(q, slope, text)


@dataclass(frozen=True)
class VolumePlanes:
    """A volume's grid as DICOM frames: ``frames`` is ``(slices, rows, columns)``.

    ``position_lps`` is the first frame's first pixel centre, ``row_dir_lps`` / ``col_dir_lps``
    the Image Orientation (Patient) cosines, ``pixel_spacing_mm`` = (between rows, between
    columns), ``slice_spacing_mm`` > 0 along ``row × column``. ``flipped_rows`` tells that the
    volume's j axis was reversed to make the stack right-handed.
    """

    frames: NDArray[np.float32]
    position_lps: NDArray[np.float64]
    row_dir_lps: NDArray[np.float64]
    col_dir_lps: NDArray[np.float64]
    pixel_spacing_mm: tuple[float, float]
    slice_spacing_mm: float
    flipped_rows: bool


def volume_planes(volume: Volume) -> VolumePlanes:
    """How a volume is stored as DICOM frames (column = i, row = j, frame = k).

    DICOM stacks frames along ``row × column`` with a positive spacing; a left-handed grid
    (negative determinant) is stored with its j axis (rows) reversed, so the same voxels sit
    at the same world positions. Sheared grids cannot be stored and are refused.
    """
    a = lps_ras(volume.affine)
    cols = a[:3, :3]
    di, dj, dk = np.linalg.norm(cols, axis=0)
    row, col, kdir = cols[:, 0] / di, cols[:, 1] / dj, cols[:, 2] / dk
    if abs(float(row @ col)) > 1e-6:
        raise InputError(
            "the image's i and j axes are not orthogonal (a sheared affine); "
            "DICOM images cannot store it"
        )
    normal = np.cross(row, col)
    c = float(kdir @ normal)
    if abs(c) < 1 - 1e-6:
        raise InputError(
            "the image's slice axis is not perpendicular to its planes (a sheared "
            "affine); DICOM images cannot store it"
        )
    data = volume.data
    origin = a[:3, 3].copy()
    flipped = c < 0
    if flipped:
        origin = origin + (volume.shape[1] - 1) * cols[:, 1]
        col = -col
        data = data[:, ::-1, :]
    frames = np.ascontiguousarray(np.transpose(data, (2, 1, 0)))
    return VolumePlanes(frames, origin, row, col, (float(dj), float(di)), float(dk), flipped)


def nm_common_modules(ds: Dataset, like: Dataset | None) -> None:
    """NM/PET Patient Orientation and NM Isotope modules, copied from an NM ``like``."""
    nm_like = like is not None and str(like.get("Modality", "")) == "NM"
    for key in (
        "PatientOrientationCodeSequence",
        "PatientGantryRelationshipCodeSequence",
        "RadiopharmaceuticalInformationSequence",
    ):
        value = like.get(key) if nm_like and like is not None else None
        setattr(ds, key, DicomSequence(list(value) if value else []))


def pixel_module(
    ds: Dataset,
    q: Quantized,
    rows: int,
    columns: int,
    n_frames: int,
    pixel_spacing_mm: tuple[float, float],
) -> None:
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.Rows = rows
    ds.Columns = columns
    ds.BitsAllocated = 16
    ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 0
    ds.PixelSpacing = [ds_str(pixel_spacing_mm[0]), ds_str(pixel_spacing_mm[1])]
    ds.NumberOfFrames = n_frames
    ds.RescaleSlope = q.slope_text
    ds.RescaleIntercept = "0"
    ds.PixelData = np.ascontiguousarray(q.values, dtype="<u2").tobytes()


def nm_recon_dataset(
    volume: Volume,
    *,
    like: Dataset | None,
    series_uid: str,
    series_number: int,
    series_description: str,
    instance_number: int,
    frame_of_reference_uid: str,
) -> Dataset:
    """One NM Image Storage dataset (RECON TOMO) holding ``volume``."""
    planes = volume_planes(volume)
    ds = base_dataset(
        NuclearMedicineImageStorage,
        like=like,
        modality="NM",
        series_uid=series_uid,
        series_number=series_number,
        series_description=series_description,
        instance_number=instance_number,
        frame_of_reference_uid=frame_of_reference_uid,
    )
    nm_common_modules(ds, like)
    nm_like = like is not None and str(like.get("Modality", "")) == "NM"
    ds.ImageType = ["DERIVED", "PRIMARY", "RECON TOMO", "EMISSION"]
    ds.PatientOrientation = ""
    ds.CountsAccumulated = ""
    n, rows, columns = planes.frames.shape
    q = quantize_uint16(planes.frames)
    pixel_module(ds, q, rows, columns, n, planes.pixel_spacing_mm)
    # NM Multi-frame
    ds.FrameIncrementPointer = Tag("SliceVector")
    ds.SliceVector = list(range(1, n + 1))
    ds.NumberOfSlices = n
    windows = like.get("EnergyWindowInformationSequence") if nm_like and like is not None else None
    ds.EnergyWindowInformationSequence = DicomSequence(list(windows)[:1] if windows else [])
    ds.NumberOfEnergyWindows = 1
    ds.NumberOfDetectors = 1
    # NM Detector: the geometry of the first frame
    det = Dataset()
    like_det = (
        like.DetectorInformationSequence[0]
        if nm_like and like is not None and like.get("DetectorInformationSequence")
        else None
    )
    det.CollimatorGridName = (
        str(like_det.get("CollimatorGridName", "")) if like_det is not None else ""
    )
    det.CollimatorType = (
        str(like_det.get("CollimatorType", "UNKN")) if like_det is not None else "UNKN"
    )
    det.FocalDistance = like_det.get("FocalDistance", "") if like_det is not None else ""
    det.ImagePositionPatient = [ds_str(v) for v in planes.position_lps]
    det.ImageOrientationPatient = [ds_str(v) for v in (*planes.row_dir_lps, *planes.col_dir_lps)]
    ds.DetectorInformationSequence = DicomSequence([det])
    # NM TOMO Acquisition: the acquisition's rotations when the template tells them
    rotations = like.get("RotationInformationSequence") if nm_like and like is not None else None
    ds.RotationInformationSequence = DicomSequence(list(rotations) if rotations else [])
    ds.NumberOfRotations = max(1, len(ds.RotationInformationSequence))
    # NM Reconstruction
    ds.SpacingBetweenSlices = ds_str(planes.slice_spacing_mm)
    ds.SliceThickness = ds_str(planes.slice_spacing_mm)
    return ds


def _volumes_list(volumes: Volume | Sequence[Volume]) -> list[Volume]:
    vols = [volumes] if isinstance(volumes, Volume) else list(volumes)
    if not vols:
        raise InputError("nothing to write")
    return vols


def write_datasets(
    path: str | os.PathLike[str], datasets: list[Dataset], *, overwrite: bool = False
) -> Path:
    """Write one dataset to a ``.dcm`` path, or datasets to a folder (``0001.dcm``, ...),
    atomically (temporary file or folder renamed into place).

    An existing target is replaced only if gcomreg wrote it, or with ``overwrite``
    (:func:`~gcomreg.io.dicom.common.check_dicom_output`).
    """
    out = Path(path)
    if is_folder_target(out):
        with atomic_dicom_folder(out, overwrite=overwrite) as tmp:
            for k, ds in enumerate(datasets):
                save_dataset(ds, tmp / f"{k + 1:04d}.dcm")
        return out
    if len(datasets) != 1:
        raise InputError(
            f"{out}: a .dcm file holds one volume; write {len(datasets)} volumes "
            "to a folder (a path without suffix)"
        )
    check_dicom_output(out, overwrite=overwrite)
    with atomic_path(out) as tmp:
        save_dataset(datasets[0], tmp)
    return out


def write_dicom_image(
    path: str | os.PathLike[str],
    volumes: Volume | Sequence[Volume],
    *,
    like: Dataset | str | os.PathLike[str] | None = None,
    series_description: str = "gcomreg",
    series_number: int | None = None,
    modality: str = "NM",
    overwrite: bool = False,
) -> Path:
    """Write volumes as DICOM images of one new series.

    ``modality="NM"`` (default): NM Image Storage, multi-frame RECON TOMO, one file per volume;
    ``path`` is a ``.dcm`` file (one volume) or a folder (``NNNN.dcm`` per volume, Instance
    Number = position in the series). ``modality="PT"``: PET Image Storage, one file per
    slice, into a folder. ``like`` (a dataset, or a DICOM file or folder) gives the patient,
    study and frame of reference; otherwise new UIDs are generated. Counts are quantised to
    uint16 with a Rescale Slope per file (error ≤ slope/2). An existing ``path`` is replaced
    only if it is gcomreg's own earlier output, or with ``overwrite``.
    """
    vols = _volumes_list(volumes)
    check_dicom_output(path, overwrite=overwrite)
    if modality not in MODALITIES:
        raise InputError(
            f"cannot write DICOM modality {modality!r} (use {' or '.join(MODALITIES)})"
        )
    tmpl = as_like(like)
    series_uid = generate_uid()
    number = (
        series_number
        if series_number is not None
        else (
            int(tmpl.SeriesNumber) + 1000
            if tmpl is not None and tmpl.get("SeriesNumber") not in (None, "")
            else 1
        )
    )
    for_uid = frame_of_reference_for(tmpl)
    if modality == "PT":
        from gcomreg.io.dicom.pet import pet_datasets

        n_slices = sum(v.shape[2] for v in vols)
        if not is_folder_target(path) and n_slices > 1:
            raise InputError(
                f"{path}: PET images are one file per slice; give a folder (a path without suffix)"
            )
        pet = pet_datasets(
            vols,
            like=tmpl,
            series_uid=series_uid,
            series_number=number,
            series_description=series_description,
            frame_of_reference_uid=for_uid,
        )
        return write_datasets(path, pet, overwrite=overwrite)
    datasets = [
        nm_recon_dataset(
            v,
            like=tmpl,
            series_uid=series_uid,
            series_number=number,
            series_description=series_description,
            instance_number=k + 1,
            frame_of_reference_uid=for_uid,
        )
        for k, v in enumerate(vols)
    ]
    return write_datasets(path, datasets, overwrite=overwrite)
