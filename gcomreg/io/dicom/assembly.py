"""DICOM series assembly: which instances make which frame, in which order, with which times.

(First version: the frames of :func:`gcomreg.io.dicom.reading.read_dicom_series`, without
times; the timing rules of docs/dicom.md follow.)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from gcomreg.io.dicom.reading import read_dicom_series
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["DicomDynamic", "read_dicom_dynamic"]


@dataclass(frozen=True)
class DicomDynamic:
    """The volumes of one DICOM series, their frame times (or ``None`` and why), and the
    BIDS-PET metadata read from the attributes."""

    volumes: list[Volume]
    times: FrameTimes | None
    metadata: dict[str, Any] = field(default_factory=dict)
    no_times_reason: str = ""
    source: str = ""


def read_dicom_dynamic(path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> DicomDynamic:
    vols = read_dicom_series(path)
    src = str(path) if isinstance(path, str | os.PathLike) else "DICOM files"
    return DicomDynamic(vols, None, {}, "the DICOM frame timing is not read yet", src)
