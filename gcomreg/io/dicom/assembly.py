"""DICOM series assembly: which instances make which frame, in which order, with which times.

The rules (docs/dicom.md, "Series assembly"), in the order they are applied:

1. **One series.** The files must hold one Series Instance UID (else an error naming each).
2. **Identical SOP Instance UIDs are one instance.** Files that repeat an instance (a
   ``"… (copy).dcm"`` beside each file, a ``DICOM_backup/`` folder beside ``DICOM/`` when the
   parent folder is given) are read once, with a warning giving the count. A file named as a
   copy or backup is the one dropped. Two files with the same SOP Instance UID whose geometry or
   timing differ are not copies: an error naming both.
3. **Frames come from timing attributes, never from counting.** Single-frame slices whose
   positions along the slice normal do not repeat are one volume. Where positions repeat, the
   frame of each slice is taken from the first attribute, in this order, that every file has
   and that gives every frame the same set of positions:

   * PT: Image Index with Number of Slices (frame = ⌊(Image Index − 1) / Number of Slices⌋,
     the PET Image module's definition for DYNAMIC and GATED series), Acquisition Date/Time,
     Frame Reference Time, Trigger Time, Content Date/Time;
   * other modalities: Temporal Position Identifier, Acquisition Number, Trigger Time,
     Acquisition Date/Time, Echo Number(s), Content Date/Time.

   Two different instances at the same position whose candidate attributes are all equal are an
   error naming both files; a frame that lacks a position the others have (a gap) is an error
   naming the frame, the position and a file of a frame that has it.
4. **Frame order is time order.** Frames are sorted by their start time (below); without
   times, by the attribute that defined them (Image Index, Trigger Time, …). Never by Instance
   Number or file name.
5. **Frame times** (PT, and any series with Actual Frame Duration (0018,1242)): duration =
   Actual Frame Duration; start = Acquisition Date/Time of the frame (the PET Image module:
   "for DYNAMIC images, the Acquisition Time is the start of the frame") minus the series'
   reference time; where the Acquisition Times do not tell the frames apart, Frame Reference
   Time (0054,1300) minus the decay-weighted mean time of the frame
   (:func:`~gcomreg.io.bidspet.decay_weighted_offset_s`, half-life from the Radiopharmaceutical
   Information Sequence or the radionuclide); last, Content Date/Time, with a warning. The
   reference time (``TimeZero``, ``ScanStart`` 0) is Series Date/Time when it is not after the
   first frame's start, else the first frame's start (with a warning: a series whose Series Time
   was reset when it was re-saved). A GATED series, or frames whose timing is all equal, has no
   times (``no_times_reason`` says so).

Multi-frame files (NM RECON TOMO, enhanced, RT Dose) give one or more volumes each, in Instance
Number order and then frame-group order, as before; rule 2 applies to them too. Enhanced PET
volumes take their times from the per-frame Frame Content (Frame Acquisition DateTime and
Duration), and come in time order.
"""

from __future__ import annotations

import itertools
import os
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydicom.dataset import Dataset

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.bidspet import decay_weighted_offset_s, format_clock
from gcomreg.io.dicom.common import describe_series, dicom_errors, dicom_files, get_float, get_int, read_header
from gcomreg.io.dicom.dicomtime import acquisition_time, content_time, series_time
from gcomreg.io.dicom.fov import with_dicom_fov
from gcomreg.io.dicom.pet import pet_metadata, radionuclide_half_life_s
from gcomreg.io.dicom.reading import (
    SAME_POSITION_MM,
    _is_multiframe,
    _multiframe_frames,
    _single_frames,
    _vec,
    group_order,
    stack_frames,
)
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = ["DicomDynamic", "read_dicom_dynamic", "read_dicom_series"]

#: Times closer than this (s) are the same time (DICOM TM has microseconds; exports round to ms).
SAME_TIME_S = 1e-3
#: Attributes compared between files that share a SOP Instance UID: copies agree on all of them.
COPY_ATTRIBUTES = (
    "ImagePositionPatient",
    "ImageOrientationPatient",
    "Rows",
    "Columns",
    "InstanceNumber",
    "ImageIndex",
    "AcquisitionDate",
    "AcquisitionTime",
    "FrameReferenceTime",
    "ActualFrameDuration",
    "NumberOfFrames",
)
#: Words in a path that mark a file as a copy (the one dropped of two with one SOP Instance UID).
_COPY_WORDS = re.compile(r"copy|backup|kopie|copie|\(\d+\)", re.IGNORECASE)


@dataclass(frozen=True)
class DicomDynamic:
    """The volumes of one DICOM series in frame order, their frame times (``None`` and
    ``no_times_reason`` when the series has none), the BIDS-PET metadata read from the
    attributes (PT; empty for other modalities), and ``source`` (how messages name the input)."""

    volumes: list[Volume]
    times: FrameTimes | None
    metadata: dict[str, Any] = field(default_factory=dict)
    no_times_reason: str = ""
    source: str = ""


@dataclass(frozen=True)
class _File:
    path: Path
    header: Dataset


# ----------------------------------------------------------------------------- duplicates
def _copy_rank(f: _File) -> tuple[int, int, str]:
    """Sort key of files sharing a SOP Instance UID: the one kept comes first (not named as a
    copy or backup, then the shortest path, then by name)."""
    text = str(f.path)
    return (1 if _COPY_WORDS.search(text) else 0, len(text), text)


def _attr_text(ds: Dataset, key: str) -> str:
    v = ds.get(key)
    if v is None:
        return ""
    if not isinstance(v, str | bytes) and hasattr(v, "__iter__"):
        try:
            return "\\".join(str(x) for x in v)
        except TypeError:
            return str(v)
    return str(v)


def drop_duplicates(files: list[_File], source: str) -> list[_File]:
    """Rule 2: one file per SOP Instance UID (warn with the count); differing "copies" are an
    error naming both files."""
    by_uid: dict[str, list[_File]] = {}
    order: list[str] = []
    for f in files:
        uid = str(f.header.get("SOPInstanceUID", "") or "")
        key = uid if uid else f"\0{f.path}"  # no UID: never a duplicate
        if key not in by_uid:
            by_uid[key] = []
            order.append(key)
        by_uid[key].append(f)
    kept: list[_File] = []
    dropped: list[tuple[_File, _File]] = []
    for key in order:
        group = sorted(by_uid[key], key=_copy_rank)
        first = group[0]
        for other in group[1:]:
            for attr in COPY_ATTRIBUTES:
                a, b = _attr_text(first.header, attr), _attr_text(other.header, attr)
                if a != b:
                    raise FileFormatError(
                        f"{source}: {first.path} and {other.path} have the same SOP Instance UID but "
                        f"different {attr} ({a or 'none'} vs {b or 'none'}): not copies of one instance"
                    )
            dropped.append((first, other))
        kept.append(first)
    if dropped:
        kept_file, copy_file = dropped[0]
        warnings.warn(
            f"{source}: {len(dropped)} duplicate file(s) ignored: {len(kept)} instance(s) in {len(files)} files "
            f"({len({id(k) for k, _ in dropped})} SOP Instance UID(s) appear more than once, e.g. "
            f"{copy_file.path} repeats {kept_file.path}); each instance is read once",
            MethodWarning,
            stacklevel=3,
        )
    return kept


# ----------------------------------------------------------------------------- frame keys
@dataclass(frozen=True)
class _Key:
    """A candidate frame attribute: ``name`` for messages, ``value(header)`` (``None`` when the
    file lacks it), ``time`` whether the values are times (s) compared to :data:`SAME_TIME_S`."""

    name: str
    value: Callable[[Dataset], Any]
    time: bool = False


def _image_index_frame(ds: Dataset) -> int | None:
    index = get_int(ds, "ImageIndex", 0)
    slices = get_int(ds, "NumberOfSlices", 0)
    if index <= 0 or slices <= 0:
        return None
    return (index - 1) // slices


def _float_or_none(ds: Dataset, key: str) -> float | None:
    v = get_float(ds, key)
    return v if v is not None and np.isfinite(v) else None


def _int_or_none(ds: Dataset, key: str) -> int | None:
    v = ds.get(key)
    if v in (None, ""):
        return None
    try:
        return get_int(ds, key, 0)
    except FileFormatError:
        return None


PET_KEYS = (
    _Key("Image Index / Number of Slices", _image_index_frame),
    _Key("Acquisition Date/Time", acquisition_time, time=True),
    _Key("Frame Reference Time", lambda ds: _float_or_none(ds, "FrameReferenceTime"), time=True),
    _Key("Trigger Time", lambda ds: _float_or_none(ds, "TriggerTime"), time=True),
    _Key("Content Date/Time", content_time, time=True),
)
OTHER_KEYS = (
    _Key("Temporal Position Identifier", lambda ds: _int_or_none(ds, "TemporalPositionIdentifier")),
    _Key("Acquisition Number", lambda ds: _int_or_none(ds, "AcquisitionNumber")),
    _Key("Trigger Time", lambda ds: _float_or_none(ds, "TriggerTime"), time=True),
    _Key("Acquisition Date/Time", acquisition_time, time=True),
    _Key("Echo Number(s)", lambda ds: _int_or_none(ds, "EchoNumbers")),
    _Key("Content Date/Time", content_time, time=True),
)


def _placing(ds: Dataset, key: str, n: int, source: str) -> np.ndarray:
    """``key`` (Image Position or Orientation (Patient)) of the file, else of its first Detector
    Information item (NM); a file with neither cannot be placed."""
    v = _vec(ds, key, n, source)
    if v is None:
        seq = ds.get("DetectorInformationSequence")
        v = _vec(seq[0], key, n, source) if seq else None
    if v is None:
        raise FileFormatError(
            f"{source}: missing geometry: no Image Position / Image Orientation (Patient), "
            "so the slice cannot be placed"
        )
    return v


def _position_mm(ds: Dataset, normal: np.ndarray, source: str) -> float:
    return float(_placing(ds, "ImagePositionPatient", 3, source) @ normal)


def _normal(ds: Dataset, source: str) -> np.ndarray:
    iop = _placing(ds, "ImageOrientationPatient", 6, source)
    n = np.cross(iop[:3], iop[3:])
    norm = float(np.linalg.norm(n))
    if norm < 1e-6:
        raise FileFormatError(
            f"{source}: Image Orientation (Patient) {iop.tolist()} is not two orthogonal unit vectors"
        )
    return n / norm


def _clusters(s: np.ndarray, tolerance: float) -> np.ndarray:
    """Cluster label of each value, in increasing value order: a value more than ``tolerance``
    above the one before it (in sorted order) starts a new cluster."""
    order = np.argsort(s, kind="stable")
    labels = np.empty(len(s), dtype=int)
    last, label = -np.inf, -1
    for i in order:
        if s[i] - last > tolerance:
            label += 1
        labels[i] = label
        last = s[i]
    return labels


def _position_clusters(s: np.ndarray) -> np.ndarray:
    """Cluster label of each position (mm along the normal): equal within SAME_POSITION_MM."""
    return _clusters(s, SAME_POSITION_MM)


def _group_values(values: list[Any], *, time: bool) -> list[int]:
    """Frame label of each value: equal values (times within SAME_TIME_S) share a label, labels
    in increasing value order."""
    if time:
        return _clusters(np.asarray(values, dtype=float), SAME_TIME_S).tolist()
    distinct = sorted(set(values))
    index = {v: k for k, v in enumerate(distinct)}
    return [index[v] for v in values]


@dataclass(frozen=True)
class _Framing:
    """Files grouped into frames (each a list of indices into the files), by ``key``."""

    frames: list[list[int]]
    key: str


def _describe_value(key: _Key, value: Any) -> str:
    if key.time and isinstance(value, float) and value > 86400.0:
        return _hms(value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def frame_files(files: list[_File], source: str, *, modality: str) -> _Framing:
    """Rule 3: the files of each frame (single-frame slices). See the module docstring."""
    normal = _normal(files[0].header, str(files[0].path))
    s = np.array([_position_mm(f.header, normal, str(f.path)) for f in files])
    pos = _position_clusters(s)
    n_pos = int(pos.max()) + 1
    if np.bincount(pos).max() == 1:
        return _Framing([list(range(len(files)))], "")
    keys = PET_KEYS if modality == "PT" else OTHER_KEYS
    first_gap: str | None = None
    for key in keys:
        values = [key.value(f.header) for f in files]
        if any(v is None for v in values):
            continue
        labels = _group_values(values, time=key.time)
        n_frames = max(labels) + 1
        seen: dict[tuple[int, int], int] = {}
        clash = False
        for i, (lab, p) in enumerate(zip(labels, pos, strict=True)):
            if (lab, int(p)) in seen:
                clash = True
                break
            seen[(lab, int(p))] = i
        if clash:
            continue
        members = [[i for i in range(len(files)) if labels[i] == t] for t in range(n_frames)]
        sets = [frozenset(int(pos[i]) for i in m) for m in members]
        full = frozenset(range(n_pos))
        bad = [t for t in range(n_frames) if sets[t] != full]
        if not bad:
            return _Framing(members, key.name)
        if first_gap is None:
            t = bad[0]
            lacking = sorted(full - sets[t])
            p = lacking[0]
            have = next(i for i in range(len(files)) if int(pos[i]) == p)
            value = _describe_value(key, values[members[t][0]])
            first_gap = (
                f"{source}: frame {t} ({key.name} {value}) has {len(sets[t])} of the {n_pos} slice positions: "
                f"none at {s[have]:.4g} mm along the normal, where {files[have].path.name} lies "
                f"({len(bad)} frame(s) incomplete; a gapped series)"
            )
    if first_gap is not None:
        raise FileFormatError(first_gap)
    # no attribute tells the repeats apart: name two instances at one position
    counts = np.bincount(pos)
    p = int(np.flatnonzero(counts > 1)[0])
    a, b = [files[i] for i in range(len(files)) if pos[i] == p][:2]
    used = ", ".join(k.name for k in keys)
    raise FileFormatError(
        f"{source}: {a.path} and {b.path} are different instances at the same position ({s[pos == p][0]:.4g} mm "
        f"along the normal) and time (no attribute of {used} tells them apart): not one series of frames"
    )


# ----------------------------------------------------------------------------- frame times
@dataclass(frozen=True)
class _Timing:
    times: FrameTimes | None
    reason: str
    reference_s: float | None  # the epoch seconds TimeZero + ScanStart stand for
    order: list[int]  # frame order (indices into the frames given)


def _frame_durations(frames: list[list[_File]], source: str) -> list[float] | None:
    """Each frame's Actual Frame Duration (s), ``None`` when a file lacks it; the slices of a
    frame must agree (to 1 ms), and a duration must be positive."""
    out = []
    for k, fr in enumerate(frames):
        values = [_float_or_none(f.header, "ActualFrameDuration") for f in fr]
        if any(v is None for v in values):
            return None
        ms = [float(v) for v in values if v is not None]
        if max(ms) - min(ms) > 1.0:
            lo, hi = int(np.argmin(ms)), int(np.argmax(ms))
            raise FileFormatError(
                f"{source}: the slices of frame {k} disagree on Actual Frame Duration ({fr[lo].path.name}: "
                f"{ms[lo]:g} ms, {fr[hi].path.name}: {ms[hi]:g} ms)"
            )
        if not ms[0] > 0:
            raise FileFormatError(f"{source}: {fr[0].path.name}: Actual Frame Duration {ms[0]:g} ms; a frame lasts > 0")
        out.append(ms[0] / 1000.0)
    return out


def _frame_clock(frames: list[list[_File]], get: Callable[[Dataset], float | None]) -> list[float] | None:
    """Each frame's earliest value of a time attribute over its slices (some exports stamp the
    slices of a frame one by one); ``None`` when a file lacks it or the frames do not differ."""
    out = []
    for fr in frames:
        values = [get(f.header) for f in fr]
        if any(v is None for v in values):
            return None
        out.append(float(min(v for v in values if v is not None)))
    if len(out) > 1 and len({round(v / SAME_TIME_S) for v in out}) < len(out):
        return None
    return out


def _overlapping(starts: list[float], durs: list[float]) -> bool:
    order = sorted(range(len(starts)), key=lambda k: starts[k])
    return any(starts[a] + durs[a] > starts[b] + SAME_TIME_S for a, b in itertools.pairwise(order))


def _starts(frames: list[list[_File]], dur_s: list[float], source: str) -> tuple[list[float], str] | None:
    """Each frame's start (epoch s) and the attribute it came from (rule 5), or ``None``."""
    acq = _frame_clock(frames, acquisition_time)
    if acq is not None:
        return acq, "Acquisition Date/Time"
    h0 = frames[0][0].header
    frt = _frame_clock(frames, lambda ds: _float_or_none(ds, "FrameReferenceTime"))
    if frt is not None:
        half = radionuclide_half_life_s(h0)
        base = series_time(h0)
        base = 0.0 if base is None else base
        mids = [base + frt[k] / 1000.0 - decay_weighted_offset_s(dur_s[k], half) for k in range(len(frames))]
        as_starts = [base + v / 1000.0 for v in frt]
        if len(frames) > 1 and _overlapping(mids, dur_s) and not _overlapping(as_starts, dur_s):
            warnings.warn(
                f"{source}: the Frame Reference Times are the frames' starts here, not their decay-weighted mean "
                "times as the DICOM standard defines them (read as starts, the frames do not overlap)",
                MethodWarning,
                stacklevel=4,
            )
            return as_starts, "Frame Reference Time (as frame starts)"
        return mids, "Frame Reference Time"
    ct = _frame_clock(frames, content_time)
    if ct is not None:
        warnings.warn(
            f"{source}: no Acquisition Time or Frame Reference Time tells the frames apart; their starts are taken "
            "from the Content Time (when each image was made), which may differ from the frames' real starts",
            MethodWarning,
            stacklevel=4,
        )
        return ct, "Content Date/Time"
    return None


def frame_times(frames: list[list[_File]], source: str, *, key: str) -> _Timing:
    """Rule 5: each frame's start and duration; and the frame order (rule 4)."""
    n = len(frames)
    h0 = frames[0][0].header
    natural = list(range(n))
    value = h0.get("SeriesType") or ""
    series_type = str(value if isinstance(value, str) else (list(value) or [""])[0]).strip().upper()
    if series_type == "GATED":
        return _Timing(None, "a GATED series: its frames are gates of one acquisition, not time frames", None, natural)
    dur_s = _frame_durations(frames, source)
    if dur_s is None:
        return _Timing(None, "the DICOM files have no Actual Frame Duration (0018,1242)", None, natural)
    got = _starts(frames, dur_s, source)
    if got is None:
        if n == 1:
            return _Timing(None, "the DICOM files have no Acquisition Time or Frame Reference Time", None, natural)
        return _Timing(
            None,
            f"the {n} frames (told apart by {key}) share one Acquisition Time and Frame Reference Time: "
            "they carry no times of their own",
            None,
            natural,
        )
    starts, how = got
    order = sorted(range(n), key=lambda k: starts[k])
    for a, b in itertools.pairwise(order):
        end = starts[a] + dur_s[a]
        if end > starts[b] + SAME_TIME_S:
            raise FileFormatError(
                f"{source}: frames overlap: {frames[a][0].path.name} runs {_hms(starts[a])}-{_hms(end)} and "
                f"{frames[b][0].path.name} starts at {_hms(starts[b])} (from {how} and Actual Frame Duration)"
            )
    ref = _time_zero(h0, starts[order[0]], source)
    try:
        # DICOM times have microseconds: keep no more than that of the epoch arithmetic
        times = FrameTimes.from_lists([round(starts[k] - ref, 6) for k in order], [dur_s[k] for k in order])
    except InputError as exc:
        raise FileFormatError(f"{source}: {exc} (frame times from {how} and Actual Frame Duration)") from exc
    return _Timing(times, "", ref, order)


def _time_zero(h0: Dataset, first: float, source: str) -> float:
    """The series' time zero (epoch s, whole seconds): its Series Date/Time, or the first frame's
    start when the Series Time is missing or after it (warned)."""
    ref = series_time(h0)
    if ref is None:
        ref = first
    elif ref > first + SAME_TIME_S:
        warnings.warn(
            f"{source}: the Series Time is {ref - first:.4g} s after the first frame's start (a series re-saved "
            "later?); the frame times are given from the first frame's start",
            MethodWarning,
            stacklevel=4,
        )
        ref = first
    return float(np.floor(ref))  # TimeZero is hh:mm:ss: the starts stay exact relative to it


def _multiframe_series(multi: list[_File], source: str, *, modality: str) -> tuple[list[Volume], _Timing]:
    """The volumes of multi-frame files (Instance Number order, then frame group order) and, for
    PT, their times from the per-frame Frame Content (Frame Acquisition DateTime and Duration,
    enhanced PET), in time order."""
    volumes: list[Volume] = []
    timing: list[tuple[float, float] | None] = []
    for f in sorted(multi, key=_instance_order):
        frames, thick = _multiframe_frames(read_header(f.path, pixels=True), str(f.path))
        vols = stack_frames(frames, source=str(f.path), thickness_mm=thick)
        keys = sorted({fr.group for fr in frames}, key=group_order)
        for i in range(len(vols)):
            members = [fr for fr in frames if fr.group == keys[i]] if len(keys) == len(vols) else []
            starts = [fr.start_s for fr in members if fr.start_s is not None]
            durs = [fr.duration_s for fr in members if fr.duration_s is not None]
            complete = bool(members) and len(starts) == len(durs) == len(members)
            if complete and max(durs) - min(durs) <= 1e-3:
                timing.append((min(starts), durs[0]))
            else:
                timing.append(None)
        volumes.extend(vols)
    natural = list(range(len(volumes)))
    if modality != "PT" or not timing or any(t is None for t in timing):
        why = "the multi-frame files give no Frame Acquisition DateTime and Duration for every volume"
        return volumes, _Timing(None, why, None, natural)
    known_times = [t for t in timing if t is not None]
    order = sorted(natural, key=lambda k: known_times[k][0])
    ref = _time_zero(multi[0].header, known_times[order[0]][0], source)
    try:
        times = FrameTimes.from_lists(
            [round(known_times[k][0] - ref, 6) for k in order], [known_times[k][1] for k in order]
        )
    except InputError as exc:
        raise FileFormatError(f"{source}: {exc} (frame times from Frame Acquisition DateTime and Duration)") from exc
    return [volumes[k] for k in order], _Timing(times, "", ref, order)


def _hms(epoch_s: float) -> str:
    s = epoch_s % 86400.0
    return f"{format_clock(s)}{f'{s % 1:.3f}'[1:] if s % 1 else ''}"


# ----------------------------------------------------------------------------- reading
def _one_series(files: list[_File], source: str) -> None:
    series: dict[str, Dataset] = {}
    for f in files:
        series.setdefault(str(f.header.get("SeriesInstanceUID", "")), f.header)
    if len(series) > 1:
        names = "; ".join(describe_series(h) for h in series.values())
        raise FileFormatError(f"{source}: holds {len(series)} series ({names}); give the files or folder of one series")


def _source(path: Any, files: list[Path]) -> str:
    return str(path) if isinstance(path, str | os.PathLike) else f"{files[0].parent} ({len(files)} files)"


def _instance_order(f: _File) -> tuple[int, str]:
    return (get_int(f.header, "InstanceNumber", 0, source=str(f.path)), str(f.path))


@dicom_errors
def read_dicom_dynamic(path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> DicomDynamic:
    """The volumes, frame times and PET metadata of a DICOM file, folder or list of files of one
    series, assembled by the rules of the module docstring."""
    paths = dicom_files(path)
    source = _source(path, paths)
    files = [_File(p, read_header(p)) for p in paths]
    _one_series(files, source)
    files = drop_duplicates(files, source)
    multi = [f for f in files if _is_multiframe(f.header)]
    single = [f for f in files if not _is_multiframe(f.header)]
    if multi and single:
        raise FileFormatError(
            f"{source}: mixes {len(multi)} multi-frame and {len(single)} single-frame files in one series"
        )
    h0 = files[0].header
    modality = str(h0.get("Modality", "") or "").upper()
    if multi:
        volumes, mtiming = _multiframe_series(multi, source, modality=modality)
        meta = pet_metadata(h0, reference_s=mtiming.reference_s, source=source) if modality == "PT" else {}
        return DicomDynamic(with_dicom_fov(volumes, h0), mtiming.times, meta, mtiming.reason, source)
    framing = frame_files(single, source, modality=modality)
    groups = [sorted((single[i] for i in fr), key=_instance_order) for fr in framing.frames]
    timing = (
        frame_times(groups, source, key=framing.key or "position")
        if modality == "PT" or any("ActualFrameDuration" in g[0].header for g in groups)
        else _Timing(
            None, f"{modality or 'these'} DICOM images carry no PET frame times", None, list(range(len(groups)))
        )
    )
    thick = get_float(h0, "SpacingBetweenSlices") or get_float(h0, "SliceThickness")
    volumes = []
    for k in timing.order:
        frames = [fr for f in groups[k] for fr in _single_frames(read_header(f.path, pixels=True), str(f.path))]
        stacked = stack_frames(frames, source=source, thickness_mm=abs(thick) if thick else None)
        if len(stacked) != 1:  # a mosaic file at a repeated position: several volumes in one frame
            raise FileFormatError(f"{source}: frame {len(volumes)} does not make one volume ({len(stacked)})")
        volumes.append(stacked[0])
    meta = pet_metadata(h0, reference_s=timing.reference_s, source=source) if modality == "PT" else {}
    return DicomDynamic(with_dicom_fov(volumes, h0), timing.times, meta, timing.reason, source)


def read_dicom_series(path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Volume]:
    """Every volume in a DICOM file, folder or list of files of one series: the volumes of
    :func:`read_dicom_dynamic` (frames in time order for a dynamic series; multi-frame files one
    volume each, per energy window / time slot / stack, in Instance Number order)."""
    return read_dicom_dynamic(path).volumes
