"""Helpers for the DICOM tests: external tools, and DICOM files built by hand with pydicom.

The hand-built files deliberately do not use gcomreg's writers, so that reading them tests
gcomreg's readers against geometry stated here, tag by tag.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import (
    ExplicitVRLittleEndian,
    MRImageStorage,
    NuclearMedicineImageStorage,
    generate_uid,
)

from tests.helpers.tools import require_tool

#: LPS <-> RAS for affines, written out here rather than imported (an independent check).
FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])


def dciodvfy(path: Path) -> tuple[list[str], list[str]]:
    """Run dciodvfy on a file: (error lines, warning lines)."""
    exe = require_tool("dciodvfy")
    res = subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=60)
    lines = (res.stdout + res.stderr).splitlines()
    return [x for x in lines if x.startswith("Error")], [x for x in lines if x.startswith("Warning")]


def affine_from_tags(ipp, iop, pixel_spacing, step_lps) -> np.ndarray:
    """RAS affine of voxel (column, row, slice) from the DICOM tags, written out longhand."""
    row = np.asarray(iop[:3], float)
    col = np.asarray(iop[3:], float)
    a = np.eye(4)
    a[:3, 0] = row * float(pixel_spacing[1])  # along a row: the column spacing
    a[:3, 1] = col * float(pixel_spacing[0])  # down a column: the row spacing
    a[:3, 2] = np.asarray(step_lps, float)
    a[:3, 3] = np.asarray(ipp, float)
    return FLIP @ a


def _meta(sop_class: str) -> FileMetaDataset:
    m = FileMetaDataset()
    m.MediaStorageSOPClassUID = sop_class
    m.MediaStorageSOPInstanceUID = generate_uid()
    m.TransferSyntaxUID = ExplicitVRLittleEndian
    return m


def mr_slice(
    pixels,
    *,
    ipp,
    iop,
    spacing=(2.0, 1.5),
    series_uid,
    slope=1.0,
    intercept=0.0,
    instance=1,
    series_number=1,
    description="test series",
    thickness=None,
) -> Dataset:
    """One single-frame MR slice (uint16 pixels) with the given geometry."""
    ds = Dataset()
    ds.file_meta = _meta(MRImageStorage)
    ds.SOPClassUID = MRImageStorage
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID
    ds.Modality = "MR"
    ds.PatientName, ds.PatientID = "Test^Series", "T1"
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.1"
    ds.SeriesInstanceUID = series_uid
    ds.SeriesNumber = series_number
    ds.SeriesDescription = description
    ds.FrameOfReferenceUID = "1.2.826.0.1.3680043.8.498.2"
    ds.InstanceNumber = instance
    ds.ImagePositionPatient = [f"{v:.6f}" for v in ipp]
    ds.ImageOrientationPatient = [f"{v:.10f}" for v in iop]
    ds.PixelSpacing = [str(spacing[0]), str(spacing[1])]
    if thickness is not None:
        ds.SliceThickness = str(thickness)
    ds.RescaleSlope, ds.RescaleIntercept = str(slope), str(intercept)
    px = np.asarray(pixels, dtype=np.uint16)
    ds.Rows, ds.Columns = px.shape
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelData = px.tobytes()
    return ds


def write_mr_series(folder: Path, stored, *, positions_lps, iop, names=None, **kw) -> str:
    """Write stored pixels ``(slices, rows, cols)`` as single-frame slices at the positions;
    files are named ``names[k]`` (default ``slice_k.dcm``). Returns the series UID."""
    folder.mkdir(parents=True, exist_ok=True)
    uid = kw.pop("series_uid", None) or generate_uid()
    for k, pos in enumerate(positions_lps):
        ds = mr_slice(stored[k], ipp=pos, iop=iop, series_uid=uid, instance=k + 1, **kw)
        name = names[k] if names is not None else f"slice_{k}.dcm"
        ds.save_as(str(folder / name), enforce_file_format=True)
    return uid


def nm_multiframe(stored, *, image_type, spacing=(4.0, 4.0), **attrs) -> Dataset:
    """A bare NM Image Storage multi-frame dataset; ``attrs`` are set as given (keywords)."""
    ds = Dataset()
    ds.file_meta = _meta(NuclearMedicineImageStorage)
    ds.SOPClassUID = NuclearMedicineImageStorage
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID
    ds.Modality = "NM"
    ds.StudyInstanceUID = generate_uid()
    ds.SeriesInstanceUID = generate_uid()
    ds.ImageType = ["ORIGINAL", "PRIMARY", image_type, "EMISSION"]
    px = np.asarray(stored, dtype=np.uint16)
    ds.NumberOfFrames = px.shape[0]
    ds.Rows, ds.Columns = px.shape[1:]
    ds.PixelSpacing = [str(spacing[0]), str(spacing[1])]
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    for key, value in attrs.items():
        setattr(ds, key, value)
    ds.PixelData = px.tobytes()
    return ds


def item(**attrs) -> Dataset:
    d = Dataset()
    for key, value in attrs.items():
        setattr(d, key, value)
    return d


def seq(*items: Dataset) -> Sequence:
    return Sequence(list(items))


def save(ds: Dataset, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.save_as(str(path), enforce_file_format=True)
    return path


def read(path: Path) -> Dataset:
    return pydicom.dcmread(str(path))
