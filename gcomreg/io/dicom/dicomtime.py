"""DICOM dates and times (DA, TM, DT) as seconds, for frame timing.

Times are "epoch seconds": ``(date − 2000-01-01) in days · 86400 + seconds after midnight``, so
that differences are right across midnight (and float64 keeps sub-microsecond resolution); a
missing date counts as 2000-01-01 (differences within one day stay right). Time zone offsets of
DT values are ignored (the PET times of one series share one clock).
"""

from __future__ import annotations

import datetime
import re
from typing import Any

from pydicom.dataset import Dataset

__all__ = [
    "acquisition_time",
    "content_time",
    "dicom_date_time",
    "epoch_to_da_tm",
    "parse_dt",
    "parse_tm",
    "series_time",
]


#: 2000-01-01, day 0 of the epoch seconds.
EPOCH_ORDINAL = datetime.date(2000, 1, 1).toordinal()


def _da(value: Any) -> datetime.date | None:
    s = str(value or "").strip().replace(".", "").replace("-", "")
    if len(s) < 8 or not s[:8].isdigit():
        return None
    try:
        return datetime.date(int(s[:4]), int(s[4:6]), int(s[6:8]))
    except ValueError:
        return None


def parse_tm(value: Any) -> float | None:
    """Seconds after midnight of a DICOM TM (``HHMMSS.FFFFFF``, shorter forms, or the old
    ``HH:MM:SS``); ``None`` when absent or malformed."""
    s = str(value or "").strip().replace(":", "")
    m = re.fullmatch(r"(\d{2})(\d{2})?(\d{2})?(\.\d{1,6})?", s)
    if not m:
        return None
    h, mi, se = int(m.group(1)), int(m.group(2) or 0), int(m.group(3) or 0)
    if h > 23 or mi > 59 or se > 60:
        return None
    return h * 3600.0 + mi * 60.0 + se + (float(m.group(4)) if m.group(4) else 0.0)


def _epoch(date: datetime.date | None, seconds: float | None) -> float | None:
    """Epoch seconds of a date and a time of day (module docstring)."""
    if seconds is None:
        return None
    day = date.toordinal() - EPOCH_ORDINAL if date is not None else 0
    return day * 86400.0 + seconds


def parse_dt(value: Any) -> float | None:
    """A DICOM DT (``YYYYMMDDHHMMSS.FFFFFF[&ZZXX]``) as :func:`_epoch` seconds (offset ignored)."""
    s = str(value or "").strip()
    s = re.split(r"[+&-]", s, maxsplit=1)[0] if len(s) > 8 else s
    d = _da(s[:8])
    if d is None:
        return None
    return _epoch(d, parse_tm(s[8:]) if len(s) > 8 else 0.0)


def dicom_date_time(ds: Dataset, date_key: str, time_key: str, *, fallback_date: Any = None) -> float | None:
    """Epoch seconds of a date attribute (``date_key``; empty: none) and a time attribute, the
    date taken from ``fallback_date`` when the attribute is missing."""
    date = _da(ds.get(date_key)) if date_key else None
    return _epoch(date or _da(fallback_date), parse_tm(ds.get(time_key)))


def acquisition_time(ds: Dataset) -> float | None:
    """Acquisition DateTime, or Acquisition Date + Time (Series Date if the date is missing)."""
    t = parse_dt(ds.get("AcquisitionDateTime"))
    return (
        t
        if t is not None
        else dicom_date_time(ds, "AcquisitionDate", "AcquisitionTime", fallback_date=ds.get("SeriesDate"))
    )


def content_time(ds: Dataset) -> float | None:
    return dicom_date_time(ds, "ContentDate", "ContentTime", fallback_date=ds.get("SeriesDate"))


def series_time(ds: Dataset) -> float | None:
    return dicom_date_time(ds, "SeriesDate", "SeriesTime", fallback_date=ds.get("AcquisitionDate"))


def epoch_to_da_tm(seconds: float) -> tuple[str, str]:
    """``(DA, TM)`` strings of epoch seconds (TM with microseconds)."""
    day, rest = divmod(float(seconds), 86400.0)
    d = datetime.date.fromordinal(max(1, int(day) + EPOCH_ORDINAL))
    us = round(rest * 1e6)
    if us >= 86400 * 10**6:
        d, us = d + datetime.timedelta(days=1), us - 86400 * 10**6
    h, r = divmod(us, 3600 * 10**6)
    m, r = divmod(r, 60 * 10**6)
    sec, frac = divmod(r, 10**6)
    return d.strftime("%Y%m%d"), f"{h:02d}{m:02d}{sec:02d}.{frac:06d}"
