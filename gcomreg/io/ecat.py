"""ECAT 7 images (CTI / Siemens ``.v``), read with nibabel: frames, frame times and metadata.

What is read (docs/formats.md, "ECAT 7"):

* the frames of the matrix list, in time order (by ``frame_start_time``; equal starts are an
  error naming both frames), each a 3-D volume; voxel values as nibabel gives them, raw ×
  ``scale_factor`` (per frame) × ``ecat_calibration_factor`` (main header), as PET2BIDS's
  ``ecat2nii`` and the Turku tools scale them;
* the affine nibabel builds from the pixel sizes and offsets (ECAT 7 defines no patient
  frame; nibabel's is the convention peers use); frames whose affines or shapes differ are an
  error naming the frame;
* frame times from each subheader's ``frame_start_time`` and ``frame_duration`` (ms → s),
  relative to the main header's ``scan_start_time``, which becomes ``TimeZero``
  (``ScanStart`` 0); ``InjectionStart`` from ``dose_start_time``;
* ``Units`` from ``data_units`` (``Bq/cc`` → ``Bq/mL``, ``ECAT counts/sec`` → ``counts/s``; an
  empty or unknown one is left out, so the series' units are unknown), ``TracerName``
  (``radiopharmaceutical``), ``TracerRadionuclide`` (``isotope_name``, ``F-18`` → ``F18``),
  ``ImageDecayCorrected`` (a ``decay_corr_fctr`` other than 1 in any frame; corrected to the
  scan start, ``ImageDecayCorrectionTime`` 0), ``Manufacturer`` (``"Siemens"``) and
  ``ManufacturersModelName`` (``system_type``), ``InstitutionName`` (``facility_name``).
"""

from __future__ import annotations

import datetime
import itertools
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.errors import FileFormatError, InputError
from gcomreg.io.bidspet import canonical_radionuclide, format_clock, unit_info
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["EcatSeries", "read_ecat"]


def _text(value: Any) -> str:
    raw = value.item() if hasattr(value, "item") else value
    if isinstance(raw, bytes):
        raw = raw.split(b"\x00", 1)[0].decode("latin-1", errors="replace")
    return str(raw).strip()


def _number(value: Any) -> float:
    return float(value.item() if hasattr(value, "item") else value)


@dataclass(frozen=True)
class EcatSeries:
    """The frames of an ECAT 7 file in time order (3-D volumes on one grid), their times (s,
    relative to ``metadata["TimeZero"]``) and the BIDS-PET metadata read from the headers."""

    volumes: list[Volume]
    times: FrameTimes
    metadata: dict[str, Any]


def read_ecat(path: str | os.PathLike[str]) -> EcatSeries:
    """The frames, times and metadata of an ECAT 7 image file (see the module docstring); a
    file nibabel cannot read, or whose frames are inconsistent, is a
    :class:`~gcomreg.errors.FileFormatError` naming the file and frame."""
    p = Path(path)
    try:
        from nibabel import ecat

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "frames stored out of order": sorted below
            img = ecat.load(str(p))
            hdr = img.header
            sub = img.get_subheaders()
            n = int(sub.get_nframes())
            if n < 1:
                raise FileFormatError(f"{p}: the ECAT matrix list holds no frame")
            shapes = [tuple(int(v) for v in sub.get_shape(k)) for k in range(n)]
            affines = [np.asarray(sub.get_frame_affine(k), dtype=float) for k in range(n)]
            for k in range(n):
                if any(s <= 0 for s in shapes[k]) or int(np.prod(shapes[k])) > 2**31:
                    raise FileFormatError(f"{p}: frame {k} has an impossible size {shapes[k]}")
            starts_ms = [_number(sub.subheaders[k]["frame_start_time"]) for k in range(n)]
            durs_ms = [_number(sub.subheaders[k]["frame_duration"]) for k in range(n)]
            decay = [_number(sub.subheaders[k]["decay_corr_fctr"]) for k in range(n)]
            for k in range(1, n):
                if shapes[k] != shapes[0]:
                    raise FileFormatError(
                        f"{p}: frame {k} has shape {shapes[k]}, frame 0 {shapes[0]}: frames of unequal grids"
                    )
                if not np.allclose(affines[k], affines[0], rtol=0, atol=1e-3):
                    raise FileFormatError(
                        f"{p}: frame {k}'s voxel grid differs from frame 0's: frames of unequal grids"
                    )
            data = [np.asarray(img.get_frame(k), dtype=np.float32) for k in range(n)]
    except FileFormatError:
        raise
    except MemoryError as exc:
        raise FileFormatError(f"{p}: the ECAT image does not fit in memory") from exc
    except Exception as exc:  # nibabel raises many types for malformed ECAT files
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{p}: cannot read as ECAT 7 ({text})") from exc
    for k, d in enumerate(data):
        if d.shape != shapes[k]:
            raise FileFormatError(f"{p}: frame {k} holds data of shape {d.shape}, its subheader says {shapes[k]}")
        if not np.all(np.isfinite(d)):
            raise FileFormatError(f"{p}: frame {k} holds NaN or Inf voxels (check the scale and calibration factors)")
    order = sorted(range(n), key=lambda k: starts_ms[k])
    for a, b in itertools.pairwise(order):
        if starts_ms[a] == starts_ms[b]:
            raise FileFormatError(f"{p}: frames {a} and {b} both start at {starts_ms[a] / 1000:g} s")
    metadata = _metadata(hdr, [decay[k] for k in order])
    try:
        times = FrameTimes.from_lists([starts_ms[k] / 1000.0 for k in order], [durs_ms[k] / 1000.0 for k in order])
    except InputError as exc:
        raise FileFormatError(f"{p}: {exc} (ECAT frame_start_time / frame_duration)") from exc
    return EcatSeries([Volume(data[k], affines[0]) for k in order], times, metadata)


def _metadata(hdr: Any, decay: list[float]) -> dict[str, Any]:
    meta: dict[str, Any] = {"Manufacturer": "Siemens"}
    system = _number(hdr["system_type"])
    if system > 0:
        meta["ManufacturersModelName"] = f"ECAT {int(system)}"
    units = _text(hdr["data_units"])
    info = unit_info(units) if units else None
    if info is not None:
        meta["Units"] = info.name
    tracer = _text(hdr["radiopharmaceutical"])
    if tracer:
        meta["TracerName"] = tracer
    nuclide = canonical_radionuclide(_text(hdr["isotope_name"]))
    if nuclide:
        meta["TracerRadionuclide"] = nuclide
    facility = _text(hdr["facility_name"])
    if facility:
        meta["InstitutionName"] = facility
    scan = _number(hdr["scan_start_time"])
    if scan > 0:
        when = datetime.datetime.fromtimestamp(scan, tz=datetime.timezone.utc)
        meta["TimeZero"] = format_clock(when.hour * 3600 + when.minute * 60 + when.second)
        meta["ScanStart"] = 0.0
        dose = _number(hdr["dose_start_time"])
        if dose > 0:
            meta["InjectionStart"] = float(dose - scan)
    corrected = any(abs(f - 1.0) > 1e-6 for f in decay if f > 0)
    meta["ImageDecayCorrected"] = corrected
    if corrected:
        meta["ImageDecayCorrectionTime"] = 0.0
        meta["DecayCorrectionFactor"] = [float(f) for f in decay]
    return meta
