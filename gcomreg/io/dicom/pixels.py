"""Pixel plumbing shared by the NM and PET writers: uint16 quantisation, a volume's planes as
DICOM frames, the Image Pixel module and the NM/PET sequences copied from a template.

Counts are stored as 16-bit unsigned integers with one Rescale Slope per file (intercept 0), so
a stored value ``q`` means ``q · slope`` and no voxel is off by more than ``slope / 2``.
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydicom.dataset import Dataset
from pydicom.encaps import parse_basic_offsets, parse_fragments
from pydicom.sequence import Sequence as DicomSequence

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.dicom.common import ds_str, get_int, lps_ras
from gcomreg.volume import Volume, spacing_mm

__all__ = [
    "Quantized",
    "VolumePlanes",
    "check_frames",
    "memory_bytes",
    "nm_common_modules",
    "pixel_module",
    "quantize_uint16",
    "volume_planes",
]

UINT16_MAX = 65535


def memory_bytes() -> int | None:
    """This machine's physical memory in bytes (None where the system does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _gb(n: int) -> str:
    return f"{n / 1e9:.3g} GB"


def check_frames(ds: Dataset, source: str) -> None:
    """Check the frames a header claims before any pixel is decoded.

    Number of Frames × Rows × Columns sizes the decoded array; a corrupt or hostile header can
    claim far more than the file holds. Uncompressed Pixel Data are checked against their byte
    count by the reader; encapsulated (compressed) Pixel Data must hold at least one fragment per
    frame (DICOM PS3.5 A.4: a frame is one or more fragments). And the decoded array (float64)
    must fit in this machine's memory. A failure is a :class:`FileFormatError` naming the file.
    """
    rows = get_int(ds, "Rows", 0, source=source)
    cols = get_int(ds, "Columns", 0, source=source)
    frames = get_int(ds, "NumberOfFrames", 1, source=source) or 1
    if rows <= 0 or cols <= 0 or frames <= 0:
        raise FileFormatError(
            f"{source}: impossible image size in the header (Rows {rows}, Columns {cols}, Number of Frames {frames})"
        )
    ts = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
    if "PixelData" in ds and ts is not None and getattr(ts, "is_encapsulated", False):
        buf = io.BytesIO(ds.PixelData)
        try:
            parse_basic_offsets(buf)
            fragments, _ = parse_fragments(buf)
        except (ValueError, KeyError, EOFError) as exc:
            raise FileFormatError(f"{source}: malformed encapsulated pixel data ({exc})") from exc
        if fragments < frames:
            raise FileFormatError(
                f"{source}: the header claims {frames} frames but the compressed pixel data hold {fragments} "
                "fragment(s), at least one per frame is needed (a truncated file or a wrong Number of Frames)"
            )
    need = rows * cols * frames * 8  # decoded as float64
    have = memory_bytes()
    if have is not None and need > have:
        raise FileFormatError(
            f"{source}: {frames} frame(s) of {rows}x{cols} pixels need {_gb(need)} in memory, more than this "
            f"machine has ({_gb(have)})"
        )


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
    di, dj, dk = spacing_mm(a)
    row, col, kdir = cols[:, 0] / di, cols[:, 1] / dj, cols[:, 2] / dk
    if abs(float(row @ col)) > 1e-6:
        raise InputError("the image's i and j axes are not orthogonal (a sheared affine); DICOM images cannot store it")
    normal = np.cross(row, col)
    c = float(kdir @ normal)
    if abs(c) < 1 - 1e-6:
        raise InputError(
            "the image's slice axis is not perpendicular to its planes (a sheared affine); DICOM images cannot store it"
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


def nm_common_modules(ds: Dataset, like: Dataset | None, *, like_modality: str = "NM") -> None:
    """NM/PET Patient Orientation and Isotope (radiopharmaceutical) sequences, copied from a
    ``like`` of modality ``like_modality`` (empty otherwise)."""
    same = like is not None and str(like.get("Modality", "")) == like_modality
    for key in (
        "PatientOrientationCodeSequence",
        "PatientGantryRelationshipCodeSequence",
        "RadiopharmaceuticalInformationSequence",
    ):
        value = like.get(key) if same and like is not None else None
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
