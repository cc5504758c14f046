"""Reading DICOM frames and stacking them into :class:`~gcomreg.volume.Volume` objects.

Which files of a series make which volume, in which order and with which times, is the series
assembly of :mod:`gcomreg.io.dicom.assembly` (:func:`~gcomreg.io.dicom.assembly.read_dicom_series`);
this module places each file's frames in patient space and stacks the frames of one volume.
What is read (docs/dicom.md):

* single-frame slices (CT, MR, NM, PT, ...): one series, stacked by position along the slice
  normal (``row × column`` direction cosines · Image Position (Patient)), never by file name
  or instance number; the spacing comes from the positions;
* NM Image Storage multi-frame RECON TOMO / RECON GATED TOMO (geometry from the Detector
  Information Sequence, Spacing Between Slices with its sign, Slice Thickness as fallback);
* enhanced multi-frame images (Per-frame / Shared Functional Groups);
* RT Dose multi-frame grids (Image Position (Patient) + Grid Frame Offset Vector).

Rescale Slope / Intercept (and Dose Grid Scaling) are applied; data come out as float32 with
``data[i, j, k]`` = column i, row j, slice k and an affine to world mm RAS+ (converted from
DICOM's LPS+ by :func:`gcomreg.io.dicom.common.lps_ras`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydicom.dataset import Dataset

from gcomreg.errors import FileFormatError, MethodWarning
from gcomreg.io.dicom.common import (
    get_float,
    get_int,
    int_values,
    lps_ras,
)
from gcomreg.io.dicom.dicomtime import parse_dt
from gcomreg.volume import Volume

__all__ = ["Frame", "decode_pixels", "group_order", "stack_frames"]

#: Positions closer than this along the normal (mm) are the same slice.
SAME_POSITION_MM = 0.01
#: Relative spacing deviation accepted silently / with a warning.
SPACING_RTOL_QUIET = 1e-3
SPACING_RTOL_WARN = 0.05

NM_STORAGE = "1.2.840.10008.5.1.4.1.1.20"
RT_DOSE_STORAGE = "1.2.840.10008.5.1.4.1.1.481.2"


@dataclass(frozen=True)
class Frame:
    """One 2-D frame placed in DICOM patient space (LPS+, mm).

    ``pixels`` is ``(rows, columns)`` float32, already rescaled. ``position_lps`` is the centre
    of the first transmitted pixel; ``row_dir_lps`` points along a row (increasing column
    index), ``col_dir_lps`` down a column (increasing row index). ``pixel_spacing_mm`` is in
    Pixel Spacing order: (between rows, between columns). Frames with different ``group``
    keys belong to different volumes (energy window, time slot, stack, ...).
    """

    pixels: NDArray[np.float32]
    position_lps: NDArray[np.float64]
    row_dir_lps: NDArray[np.float64]
    col_dir_lps: NDArray[np.float64]
    pixel_spacing_mm: tuple[float, float]
    group: tuple[Any, ...] = ()
    start_s: float | None = None  # Frame Acquisition DateTime (epoch s, gcomreg.io.dicom.dicomtime)
    duration_s: float | None = None  # Frame Acquisition Duration (s)


def _vec(ds: Dataset, keyword: str, n: int, source: str) -> NDArray[np.float64] | None:
    v = ds.get(keyword)
    if v is None or v == "" or (hasattr(v, "__len__") and len(v) == 0):
        return None
    try:
        a = np.array([float(x) for x in v], dtype=float)
    except (TypeError, ValueError) as exc:
        raise FileFormatError(f"{source}: {keyword} is not numeric ({v!r})") from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise FileFormatError(f"{source}: {keyword} must hold {n} finite numbers, got {list(v)!r}")
    return a


def _image_plane(ds: Dataset, source: str, *, missing: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Image Position, row cosines, column cosines)`` (LPS) of a dataset, each taken from the
    dataset or else from its first Detector Information Sequence item (NM); ``missing`` says what
    is absent when neither has them."""
    seq = ds.get("DetectorInformationSequence")
    det = seq[0] if seq else Dataset()
    ipp = _vec(ds, "ImagePositionPatient", 3, source)
    iop = _vec(ds, "ImageOrientationPatient", 6, source)
    ipp = ipp if ipp is not None else _vec(det, "ImagePositionPatient", 3, source)
    iop = iop if iop is not None else _vec(det, "ImageOrientationPatient", 6, source)
    if ipp is None or iop is None:
        raise FileFormatError(f"{source}: missing geometry: {missing}")
    row, col = _orientation(iop, source)
    return ipp, row, col


def _orientation(iop: NDArray[np.float64], source: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    row, col = iop[:3], iop[3:]
    nr, nc = np.linalg.norm(row), np.linalg.norm(col)
    if abs(nr - 1) > 1e-3 or abs(nc - 1) > 1e-3 or abs(float(row @ col)) > 1e-3:
        raise FileFormatError(
            f"{source}: Image Orientation (Patient) {iop.tolist()} is not two orthogonal unit vectors"
        )
    return row / nr, col / nc


def _spacing(ds: Dataset, source: str) -> tuple[float, float]:
    sp = _vec(ds, "PixelSpacing", 2, source)
    if sp is None:
        raise FileFormatError(f"{source}: missing geometry: no Pixel Spacing")
    if min(sp) <= 0:
        raise FileFormatError(f"{source}: Pixel Spacing {sp.tolist()} must be positive")
    return float(sp[0]), float(sp[1])


def _check_native_pixel_length(ds: Dataset, ts: Any, source: str) -> None:
    """For uncompressed pixel data, the length the header implies must be there: a truncated
    file or an inconsistent header is named as such (not as a codec problem), and nothing is
    allocated for frames the file does not hold."""
    if ts is not None and getattr(ts, "is_compressed", False):
        return
    if "PixelData" not in ds:
        return
    rows = get_int(ds, "Rows", 0, source=source)
    cols = get_int(ds, "Columns", 0, source=source)
    bits = get_int(ds, "BitsAllocated", 0, source=source)
    frames = get_int(ds, "NumberOfFrames", 1, source=source) or 1
    if rows <= 0 or cols <= 0 or bits <= 0 or frames <= 0:
        raise FileFormatError(
            f"{source}: impossible image size in the header (Rows {rows}, Columns {cols}, "
            f"Bits Allocated {bits}, Number of Frames {frames})"
        )
    if bits not in (1, 8, 16, 32, 64):
        raise FileFormatError(f"{source}: Bits Allocated {bits} is not supported")
    need = (rows * cols * frames * bits + 7) // 8
    have = len(ds.PixelData)
    if have < need:
        raise FileFormatError(
            f"{source}: the pixel data hold {have} bytes but the header's {frames} frame(s) of "
            f"{rows}x{cols} pixels at {bits} bits need {need} (a truncated file or a wrong header)"
        )


def decode_pixels(ds: Dataset, source: str) -> NDArray[np.float64]:
    """The stored pixel values as ``(frames, rows, columns)`` float64 (not yet rescaled).

    Compressed pixel data that the installed pydicom decoders cannot decode raise a
    :class:`FileFormatError` naming the transfer syntax.
    """
    if "PixelData" not in ds and "FloatPixelData" not in ds and "DoubleFloatPixelData" not in ds:
        raise FileFormatError(f"{source}: holds no pixel data")
    if get_int(ds, "SamplesPerPixel", 1, source=source) != 1:
        raise FileFormatError(
            f"{source}: colour images (Samples per Pixel {ds.SamplesPerPixel}) are not volumes of counts"
        )
    ts = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
    _check_native_pixel_length(ds, ts, source)
    try:
        arr = np.asarray(ds.pixel_array, dtype=float)
    except Exception as exc:  # pydicom raises RuntimeError, NotImplementedError, ValueError...
        name = f"{ts.name} ({ts})" if ts is not None else "unknown transfer syntax"
        first = str(exc).strip().splitlines()[0].rstrip(":") if str(exc).strip() else type(exc).__name__
        raise FileFormatError(
            f"{source}: cannot decode the pixel data, transfer syntax {name}: {first}; "
            "install a pydicom decoder for it (pylibjpeg, pyjpegls or gdcm) or decompress "
            "the file (e.g. dcmdjpeg, dcmdjpls, gdcmconv --raw)"
        ) from exc
    if not np.all(np.isfinite(arr)):
        raise FileFormatError(f"{source}: the pixel data hold NaN or Inf")
    n = get_int(ds, "NumberOfFrames", 1, source=source) or 1
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[0] != n:
        raise FileFormatError(f"{source}: pixel data of shape {arr.shape} for {n} frame(s)")
    return arr


def _rescale(ds: Dataset) -> tuple[float, float]:
    slope = get_float(ds, "RescaleSlope", 1.0) or 1.0
    intercept = get_float(ds, "RescaleIntercept", 0.0) or 0.0
    if str(ds.get("Modality", "")) == "RTDOSE" or str(ds.get("SOPClassUID", "")) == RT_DOSE_STORAGE:
        slope *= get_float(ds, "DoseGridScaling", 1.0) or 1.0
    return float(slope), float(intercept)


def _single_frames(ds: Dataset, source: str) -> list[Frame]:
    """The frame of a single-frame slice (the slices of a Siemens mosaic)."""
    ipp, row, col = _image_plane(
        ds, source, missing="no Image Position / Image Orientation (Patient), so the slice cannot be placed"
    )
    slope, intercept = _rescale(ds)
    pix = decode_pixels(ds, source)[0] * slope + intercept
    spacing = _spacing(ds, source)
    if "MOSAIC" in [str(v).upper() for v in ds.get("ImageType", [])]:
        return _mosaic_frames(ds, pix, ipp, row, col, spacing, source)
    return [Frame(pix.astype(np.float32), ipp, row, col, spacing)]


def _mosaic_frames(
    ds: Dataset,
    pix: NDArray[np.float64],
    ipp: NDArray[np.float64],
    row: NDArray[np.float64],
    col: NDArray[np.float64],
    spacing: tuple[float, float],
    source: str,
) -> list[Frame]:
    """The slices of a Siemens mosaic: ``n`` tiles (NumberOfImagesInMosaic) of a
    ``ceil(√n)``-square grid, in row-major order. Image Position (Patient) is that of the
    whole mosaic's first pixel, so the first tile's lies ``(Columns − tile columns)/2`` pixels
    along the rows and ``(Rows − tile rows)/2`` down the columns from it; slice ``s`` is then
    ``s · Spacing Between Slices`` along the CSA header's SliceNormalVector."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # nibabel.nicom warns on import
        from nibabel.nicom import csareader

    try:
        csa = csareader.get_csa_header(ds, "image")
    except Exception as exc:  # nibabel raises several types for a malformed CSA header
        raise FileFormatError(f"{source}: a Siemens mosaic with an unreadable CSA header ({exc})") from exc
    n = csareader.get_n_mosaic(csa) if csa is not None else None
    if n is None and (0x0019, 0x100A) in ds:
        n = int(ds[0x0019, 0x100A].value)  # a malformed value: FileFormatError (dicom_errors)
    normal = csareader.get_slice_normal(csa) if csa is not None else None
    if not n:
        raise FileFormatError(f"{source}: a Siemens mosaic without NumberOfImagesInMosaic")
    n_normal = np.cross(row, col)
    normal_v = n_normal if normal is None else np.asarray(normal, dtype=float)
    normal_v = normal_v / np.linalg.norm(normal_v)
    if abs(abs(float(normal_v @ n_normal)) - 1) > 1e-3:
        raise FileFormatError(f"{source}: the mosaic's slice normal is not perpendicular to its rows")
    side = int(np.ceil(np.sqrt(n)))
    rows, cols = pix.shape
    if rows % side or cols % side:
        raise FileFormatError(f"{source}: a {rows}x{cols} mosaic does not tile into {side}x{side}")
    tr, tc = rows // side, cols // side
    tiles = pix.reshape(side, tr, side, tc).transpose(0, 2, 1, 3).reshape(side * side, tr, tc)
    step = get_float(ds, "SpacingBetweenSlices") or get_float(ds, "SliceThickness")
    if not step:
        raise FileFormatError(f"{source}: missing geometry: the mosaic has no slice spacing")
    rs, cs = spacing
    first = ipp + row * cs * (cols - tc) / 2 + col * rs * (rows - tr) / 2
    return [Frame(tiles[s].astype(np.float32), first + s * abs(step) * normal_v, row, col, spacing) for s in range(n)]


def _fg_value(per: Dataset | None, shared: Dataset | None, seq: str, keyword: str) -> Any:
    for group in (per, shared):
        if group is not None and seq in group and len(group[seq].value) > 0:
            item = group[seq].value[0]
            if keyword in item and item[keyword].value not in (None, ""):
                return item[keyword].value
    return None


def _enhanced_frames(ds: Dataset, source: str) -> tuple[list[Frame], float | None]:
    """Frames of an enhanced multi-frame image (Per-frame / Shared Functional Groups)."""
    shared = ds.SharedFunctionalGroupsSequence[0] if ds.get("SharedFunctionalGroupsSequence") else None
    per_seq = ds.get("PerFrameFunctionalGroupsSequence") or []
    pix = decode_pixels(ds, source)
    if len(per_seq) not in (0, pix.shape[0]):
        raise FileFormatError(f"{source}: {len(per_seq)} per-frame groups for {pix.shape[0]} frames")
    frames: list[Frame] = []
    thickness = None
    for f in range(pix.shape[0]):
        per = per_seq[f] if per_seq else None
        ipp = _fg_value(per, shared, "PlanePositionSequence", "ImagePositionPatient")
        iop = _fg_value(per, shared, "PlaneOrientationSequence", "ImageOrientationPatient")
        sp = _fg_value(per, shared, "PixelMeasuresSequence", "PixelSpacing")
        if ipp is None or iop is None or sp is None:
            raise FileFormatError(
                f"{source}: missing geometry: frame {f + 1} has no Plane Position, "
                "Plane Orientation or Pixel Measures functional group"
            )
        tmp = Dataset()
        tmp.ImagePositionPatient, tmp.ImageOrientationPatient, tmp.PixelSpacing = ipp, iop, sp
        ipp_a = _vec(tmp, "ImagePositionPatient", 3, source)
        iop_a = _vec(tmp, "ImageOrientationPatient", 6, source)
        assert ipp_a is not None and iop_a is not None
        row, col = _orientation(iop_a, source)
        slope = _fg_value(per, shared, "PixelValueTransformationSequence", "RescaleSlope")
        intercept = _fg_value(per, shared, "PixelValueTransformationSequence", "RescaleIntercept")
        s = float(slope) if slope is not None else (get_float(ds, "RescaleSlope", 1.0) or 1.0)
        b = float(intercept) if intercept is not None else (get_float(ds, "RescaleIntercept", 0.0) or 0.0)
        thick = _fg_value(per, shared, "PixelMeasuresSequence", "SpacingBetweenSlices")
        thick = thick if thick is not None else _fg_value(per, shared, "PixelMeasuresSequence", "SliceThickness")
        if thick is not None and thickness is None:
            thickness = abs(float(thick))
        stack = _fg_value(per, None, "FrameContentSequence", "StackID")
        temporal = _fg_value(per, None, "FrameContentSequence", "TemporalPositionIndex")
        group = (
            str(stack) if stack is not None else "",
            int(temporal) if temporal is not None else 0,
        )
        start = parse_dt(_fg_value(per, None, "FrameContentSequence", "FrameAcquisitionDateTime"))
        duration = _fg_value(per, None, "FrameContentSequence", "FrameAcquisitionDuration")
        try:
            dur_s = float(duration) / 1000.0 if duration is not None else None
        except (TypeError, ValueError):
            dur_s = None
        frames.append(
            Frame(
                (pix[f] * s + b).astype(np.float32),
                ipp_a,
                row,
                col,
                _spacing(tmp, source),
                group,
                start,
                dur_s if dur_s is not None and np.isfinite(dur_s) else None,
            )
        )
    return frames, thickness


def _nm_vector(ds: Dataset, keyword: str, n: int, source: str) -> list[int] | None:
    vals = int_values(ds, keyword, source=source)
    if vals is None:
        return None
    if len(vals) != n:
        raise FileFormatError(f"{source}: {keyword} has {len(vals)} values for {n} frames")
    return vals


def _nm_recon_frames(ds: Dataset, source: str) -> tuple[list[Frame], float | None]:
    """Frames of an NM RECON TOMO / RECON GATED TOMO multi-frame image."""
    ipp, row, col = _image_plane(
        ds,
        source,
        missing="the NM reconstruction has no Image Position / Orientation (Patient) in its "
        "Detector Information Sequence",
    )
    spacing = get_float(ds, "SpacingBetweenSlices")
    if spacing is None or spacing == 0:
        thick = get_float(ds, "SliceThickness")
        n_frames = get_int(ds, "NumberOfFrames", 1, source=source) or 1
        if thick is None or thick <= 0:
            if n_frames > 1:
                raise FileFormatError(
                    f"{source}: missing geometry: neither Spacing Between Slices "
                    "nor Slice Thickness gives the distance between slices"
                )
            thick = None  # a single slice: the stacker assumes 1 mm, with a warning
        elif n_frames > 1:
            warnings.warn(
                f"{source}: no Spacing Between Slices; using Slice Thickness {thick:g} mm as the slice spacing",
                MethodWarning,
                stacklevel=3,
            )
        spacing = thick
    step = 0.0 if spacing is None else spacing
    slope, intercept = _rescale(ds)
    pix = decode_pixels(ds, source) * slope + intercept
    n = pix.shape[0]
    slices = _nm_vector(ds, "SliceVector", n, source)
    slice_index = [s - 1 for s in slices] if slices is not None else list(range(n))
    others = [
        kw
        for kw in (
            "EnergyWindowVector",
            "DetectorVector",
            "PhaseVector",
            "RotationVector",
            "RRIntervalVector",
            "TimeSlotVector",
            "TimeSliceVector",
        )
        if ds.get(kw) not in (None, "")
    ]
    vectors = [_nm_vector(ds, kw, n, source) or [1] * n for kw in others]
    normal = np.cross(row, col)
    pixel_spacing = _spacing(ds, source)
    frames = [
        Frame(
            pix[f].astype(np.float32),
            ipp + slice_index[f] * step * normal,
            row,
            col,
            pixel_spacing,
            tuple(v[f] for v in vectors),
        )
        for f in range(n)
    ]
    return frames, None if spacing is None else abs(spacing)


def _rtdose_frames(ds: Dataset, source: str) -> list[Frame]:
    ipp = _vec(ds, "ImagePositionPatient", 3, source)
    iop = _vec(ds, "ImageOrientationPatient", 6, source)
    if ipp is None or iop is None:
        raise FileFormatError(f"{source}: missing geometry: no Image Position / Orientation (Patient)")
    row, col = _orientation(iop, source)
    slope, intercept = _rescale(ds)
    pix = decode_pixels(ds, source) * slope + intercept
    offsets = ds.get("GridFrameOffsetVector")
    if offsets is None or len(offsets) != pix.shape[0]:
        raise FileFormatError(
            f"{source}: missing geometry: the Grid Frame Offset Vector must hold one offset per frame ({pix.shape[0]})"
        )
    o = np.array([float(x) for x in offsets])
    # Offsets are relative to the first frame (first value 0) or absolute along the normal with
    # the first frame at Image Position (Patient): both are (o - o[0]) from that position.
    normal = np.cross(row, col)
    sp = _spacing(ds, source)
    return [Frame(pix[f].astype(np.float32), ipp + (o[f] - o[0]) * normal, row, col, sp) for f in range(pix.shape[0])]


def _multiframe_frames(ds: Dataset, source: str) -> tuple[list[Frame], float | None]:
    sop = str(ds.get("SOPClassUID", ""))
    if ds.get("PerFrameFunctionalGroupsSequence") or ds.get("SharedFunctionalGroupsSequence"):
        return _enhanced_frames(ds, source)
    if sop == NM_STORAGE or str(ds.get("Modality", "")) == "NM":
        kind = str(ds.ImageType[2]).upper() if len(ds.get("ImageType", [])) > 2 else ""
        if kind in ("TOMO", "GATED TOMO"):
            raise FileFormatError(
                f"{source}: holds NM {kind} projections, not an image volume; "
                "read it as projections (gcomreg convert it to .nii.gz)"
            )
        if kind and "RECON" not in kind:
            raise FileFormatError(f"{source}: a planar NM image (Image Type {kind}), not a volume")
        return _nm_recon_frames(ds, source)
    if sop == RT_DOSE_STORAGE or ds.get("GridFrameOffsetVector") is not None:
        return _rtdose_frames(ds, source), None
    spacing = get_float(ds, "SpacingBetweenSlices")
    if spacing is None or _vec(ds, "ImagePositionPatient", 3, source) is None:
        raise FileFormatError(
            f"{source}: missing geometry: a multi-frame image without per-frame positions or Spacing Between Slices"
        )
    return _nm_recon_frames(ds, source)


def _is_multiframe(ds: Dataset) -> bool:
    return (
        get_int(ds, "NumberOfFrames", 1) > 1
        or str(ds.get("SOPClassUID", "")) == NM_STORAGE
        or bool(ds.get("PerFrameFunctionalGroupsSequence"))
    )


def _same_positions(s: NDArray[np.float64]) -> list[list[int]]:
    """Indices of frames grouped by equal position along the normal, ascending."""
    order = np.argsort(s, kind="stable")
    clusters: list[list[int]] = []
    last = -np.inf
    for i in order:
        if s[i] - last > SAME_POSITION_MM:
            clusters.append([])
        clusters[-1].append(int(i))
        last = s[i]
    return [sorted(c) for c in clusters]


def _assemble(frames: list[Frame], normal: NDArray[np.float64], *, source: str, thickness_mm: float | None) -> Volume:
    f0 = frames[0]
    s = np.array([f.position_lps @ normal for f in frames])
    order = np.argsort(s, kind="stable")
    frames = [frames[i] for i in order]
    s = s[order]
    n = len(frames)
    if n == 1:
        if thickness_mm is None or not thickness_mm > 0:
            warnings.warn(
                f"{source}: a single slice without Spacing Between Slices or Slice Thickness; 1 mm assumed",
                MethodWarning,
                stacklevel=3,
            )
            thickness_mm = 1.0
        step = normal * thickness_mm
    else:
        d = np.diff(s)
        med = float(np.median(d))
        dev = float(np.max(np.abs(d - med)))
        if dev > SPACING_RTOL_QUIET * med + 1e-4:
            ratio = d / med
            wide = np.flatnonzero(ratio > 1.5)
            if wide.size and np.all(np.abs(np.delete(ratio, wide) - 1.0) <= SPACING_RTOL_WARN):
                i = int(wide[0])
                raise FileFormatError(
                    f"{source}: missing slice(s): a gap of {d[i]:.4g} mm between the slices at "
                    f"{s[i]:.4g} and {s[i + 1]:.4g} mm along the normal, where the spacing is "
                    f"{med:.4g} mm ({wide.size} gap(s) in all)"
                )
            if dev > SPACING_RTOL_WARN * med:
                raise FileFormatError(
                    f"{source}: uneven slice spacing ({d.min():.4g} to {d.max():.4g} mm): not one regular volume"
                )
            warnings.warn(
                f"{source}: the slice spacing varies from {d.min():.4g} to {d.max():.4g} mm; using the mean",
                MethodWarning,
                stacklevel=3,
            )
        step = (frames[-1].position_lps - frames[0].position_lps) / (n - 1)
        inplane = step - (step @ normal) * normal
        if np.linalg.norm(inplane) > 1e-3 * np.linalg.norm(step) + 1e-3:
            warnings.warn(
                f"{source}: the slice positions drift in-plane by {np.linalg.norm(inplane):.3g} "
                "mm per slice (gantry tilt?); the affine is sheared to match",
                MethodWarning,
                stacklevel=3,
            )
    rs, cs = f0.pixel_spacing_mm
    a = np.eye(4)
    a[:3, 0] = f0.row_dir_lps * cs
    a[:3, 1] = f0.col_dir_lps * rs
    a[:3, 2] = step
    a[:3, 3] = frames[0].position_lps
    data = np.stack([f.pixels for f in frames], axis=-1)  # (rows, columns, slices)
    return Volume(np.ascontiguousarray(np.transpose(data, (1, 0, 2)), dtype=np.float32), lps_ras(a))


def group_order(group: tuple[Any, ...]) -> tuple[tuple[int, Any], ...]:
    """Sort key of a frame group: numbers as numbers (gate 10 after gate 9), text as text."""
    return tuple((0, float(v)) if isinstance(v, int | float) else (1, str(v)) for v in group)


def stack_frames(frames: Sequence[Frame], *, source: str, thickness_mm: float | None = None) -> list[Volume]:
    """Stack placed frames into volumes: one per group key (and per repeated position).

    Frames are sorted by their position along the slice normal ``n = row × column``; the
    spacing comes from the positions (uneven spacing and missing slices are refused).
    ``thickness_mm`` is the slice step used when a volume has a single slice.
    """
    if not frames:
        raise FileFormatError(f"{source}: no image frames")
    f0 = frames[0]
    for f in frames[1:]:
        if f.pixels.shape != f0.pixels.shape:
            raise FileFormatError(
                f"{source}: the slices differ in size ({f.pixels.shape} vs {f0.pixels.shape}); not one volume"
            )
        if np.abs(f.row_dir_lps - f0.row_dir_lps).max() > 1e-4 or np.abs(f.col_dir_lps - f0.col_dir_lps).max() > 1e-4:
            raise FileFormatError(f"{source}: the slices have different orientations; not one volume")
        if not np.allclose(f.pixel_spacing_mm, f0.pixel_spacing_mm, rtol=1e-4):
            raise FileFormatError(
                f"{source}: the slices have different pixel spacings ({f.pixel_spacing_mm} vs {f0.pixel_spacing_mm})"
            )
    normal = np.cross(f0.row_dir_lps, f0.col_dir_lps)
    normal /= np.linalg.norm(normal)
    volumes: list[Volume] = []
    for key in sorted({f.group for f in frames}, key=group_order):
        members = [f for f in frames if f.group == key]
        s = np.array([f.position_lps @ normal for f in members])
        clusters = _same_positions(s)
        repeats = {len(c) for c in clusters}
        if len(repeats) != 1:
            worst = max(clusters, key=len)
            raise FileFormatError(
                f"{source}: {len(worst)} slices at position {s[worst[0]]:.4g} mm "
                f"along the normal but {min(repeats)} at others; not a set of volumes"
            )
        for t in range(repeats.pop()):
            volumes.append(
                _assemble(
                    [members[c[t]] for c in clusters],
                    normal,
                    source=source,
                    thickness_mm=thickness_mm,
                )
            )
    return volumes
