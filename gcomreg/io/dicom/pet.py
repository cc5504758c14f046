"""Writing volumes as PET Image Storage: one single-frame file per slice (docs/dicom.md).

PET images are single-frame (the PET Image IOD has no multi-frame form), so a volume is a
folder of slices: Image Plane module per slice (Image Position / Orientation (Patient), LPS+),
Units ``PROPCNTS`` (proportional to counts: gcomreg does not know the calibration), 16-bit
unsigned pixels with one Rescale Slope per slice file (intercept 0, error ≤ slope / 2). A
series of volumes is written as a DYNAMIC series (Image Index = time slice · slices + slice).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydicom.dataset import Dataset
from pydicom.uid import PositronEmissionTomographyImageStorage

from gcomreg.errors import MethodWarning
from gcomreg.io.dicom.common import Series, base_dataset, ds_str
from gcomreg.io.dicom.pixels import nm_common_modules, pixel_module, quantize_uint16, volume_planes
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["pet_datasets"]


def pet_datasets(
    volumes: Sequence[Volume],
    *,
    like: Dataset | None,
    series: Series,
    times: FrameTimes | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> list[Dataset]:
    """One PET Image Storage dataset per slice of every volume (volume-major order)."""
    n_vol = len(volumes)
    out: list[Dataset] = []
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
        for k in range(n_slices):
            index = t * n_slices + k + 1
            ds = base_dataset(
                PositronEmissionTomographyImageStorage, like=like, modality="PT", series=series, instance_number=index
            )
            nm_common_modules(ds, like, like_modality="PT")
            # PET Series
            ds.Units = "PROPCNTS"
            ds.CountsSource = "EMISSION"
            ds.SeriesType = ["DYNAMIC" if n_vol > 1 else "STATIC", "IMAGE"]
            ds.CorrectedImage = ""
            ds.DecayCorrection = "NONE"
            ds.CollimatorType = "NONE"
            ds.NumberOfSlices = n_slices
            if n_vol > 1:
                ds.NumberOfTimeSlices = n_vol
            # Image Plane
            position = planes.position_lps + k * planes.slice_spacing_mm * normal
            ds.ImagePositionPatient = [ds_str(v) for v in position]
            ds.ImageOrientationPatient = [ds_str(v) for v in (*planes.row_dir_lps, *planes.col_dir_lps)]
            ds.SliceThickness = ds_str(planes.slice_spacing_mm)
            ds.SliceLocation = ds_str(float(position @ normal))
            # PET Image
            ds.ImageType = ["DERIVED", "PRIMARY"]
            ds.FrameReferenceTime = "0"
            ds.ImageIndex = index
            ds.AcquisitionDate = ds.ContentDate
            ds.AcquisitionTime = ds.ContentTime
            ds.ActualFrameDuration = ""
            q = quantize_uint16(frames[k])
            pixel_module(ds, q, rows, columns, 1, planes.pixel_spacing_mm)
            del ds.NumberOfFrames  # PET images are single-frame
            out.append(ds)
    return out
