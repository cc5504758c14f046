"""Writing volumes as NM Image Storage, multi-frame RECON TOMO (docs/dicom.md).

One volume is one file: its slices are the frames (Frame Increment Pointer = Slice Vector),
placed by the Detector Information Sequence's Image Position / Orientation (Patient) (LPS+)
and a positive Spacing Between Slices. Counts are stored as 16-bit unsigned integers with one
Rescale Slope per file (intercept 0), so a stored value ``q`` means ``q · slope`` and no voxel
is off by more than ``slope / 2`` (:mod:`gcomreg.io.dicom.pixels`, shared with the PET writer).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydicom.dataset import Dataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.tag import Tag
from pydicom.uid import NuclearMedicineImageStorage

from gcomreg.errors import InputError, MethodWarning
from gcomreg.io.atomic import atomic_path
from gcomreg.io.dicom.common import (
    Series,
    as_like,
    atomic_dicom_folder,
    base_dataset,
    check_dicom_output,
    ds_str,
    is_folder_target,
    new_series,
    save_dataset,
)
from gcomreg.io.dicom.fov import fov_to_dicom
from gcomreg.io.dicom.pet import pet_datasets
from gcomreg.io.dicom.pixels import (
    Quantized,
    VolumePlanes,
    nm_common_modules,
    pixel_module,
    quantize_uint16,
    volume_planes,
)
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["Quantized", "VolumePlanes", "quantize_uint16", "volume_planes", "write_datasets", "write_dicom_image"]

#: Modalities :func:`write_dicom_image` writes: NM Image Storage, PET Image Storage.
MODALITIES = ("NM", "PT")


def nm_recon_dataset(
    volume: Volume,
    *,
    like: Dataset | None,
    series: Series,
    instance_number: int,
) -> Dataset:
    """One NM Image Storage dataset (RECON TOMO) holding ``volume``."""
    planes = volume_planes(volume)
    ds = base_dataset(
        NuclearMedicineImageStorage, like=like, modality="NM", series=series, instance_number=instance_number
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
    det.CollimatorGridName = str(like_det.get("CollimatorGridName", "")) if like_det is not None else ""
    det.CollimatorType = str(like_det.get("CollimatorType", "UNKN")) if like_det is not None else "UNKN"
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
    fov_to_dicom(ds, volume.fov)
    return ds


def _volumes_list(volumes: Volume | Sequence[Volume]) -> list[Volume]:
    vols = [volumes] if isinstance(volumes, Volume) else list(volumes)
    if not vols:
        raise InputError("nothing to write")
    return vols


def write_datasets(path: str | os.PathLike[str], datasets: list[Dataset], *, overwrite: bool = False) -> Path:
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
            f"{out}: a .dcm file holds one volume; write {len(datasets)} volumes to a folder (a path without suffix)"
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
    times: FrameTimes | None = None,
    metadata: Mapping[str, Any] | None = None,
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
        raise InputError(f"cannot write DICOM modality {modality!r} (use {' or '.join(MODALITIES)})")
    tmpl = as_like(like)
    series = new_series(tmpl, description=series_description, number=series_number)
    if modality == "PT":
        n_slices = sum(v.shape[2] for v in vols)
        if not is_folder_target(path) and n_slices > 1:
            raise InputError(f"{path}: PET images are one file per slice; give a folder (a path without suffix)")
        datasets = pet_datasets(vols, like=tmpl, series=series, times=times, metadata=metadata)
        return write_datasets(path, datasets, overwrite=overwrite)
    if times is not None:
        warnings.warn(
            "NM Image Storage does not carry PET frame times; write modality PT to keep them",
            MethodWarning,
            stacklevel=2,
        )
    datasets = [nm_recon_dataset(v, like=tmpl, series=series, instance_number=k + 1) for k, v in enumerate(vols)]
    return write_datasets(path, datasets, overwrite=overwrite)
