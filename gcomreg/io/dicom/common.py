"""Shared DICOM plumbing: the LPS ↔ RAS helper, file discovery, headers, identifiers, atomic output.

DICOM patient coordinates are LPS+ (+x patient Left, +y Posterior, +z Superior); gcomreg's world
is RAS+. Both conversions, :func:`~gcomreg.io.lps.lps_ras` (affines, points) and
:func:`~gcomreg.io.lps.ras_to_lps` (point maps such as registration matrices), live in
:mod:`gcomreg.io.lps`, the one place LPS and RAS meet; ``lps_ras`` is re-exported here.
"""

from __future__ import annotations

import contextlib
import datetime
import functools
import json
import os
import struct
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
import pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.errors import BytesLengthException, InvalidDicomError
from pydicom.uid import PYDICOM_IMPLEMENTATION_UID, UID, ExplicitVRLittleEndian, generate_uid

from gcomreg import __version__
from gcomreg.errors import FileFormatError, GcomregError, InputError
from gcomreg.io.atomic import atomic_folder
from gcomreg.io.lps import lps_ras

__all__ = [
    "OUTPUT_MARKER",
    "DicomSource",
    "Series",
    "atomic_dicom_folder",
    "base_dataset",
    "check_dicom_output",
    "dicom_files",
    "ds_str",
    "is_dicom_file",
    "is_dicom_path",
    "is_folder_target",
    "lps_ras",
    "new_series",
    "read_dicom_header",
    "read_header",
]

F = TypeVar("F", bound=Callable[..., Any])

#: What pydicom and numpy raise for malformed files, values decoded lazily included.
MALFORMED_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    AttributeError,
    OverflowError,
    NotImplementedError,
    EOFError,
    struct.error,
    ZeroDivisionError,
    RuntimeError,
    BytesLengthException,
)


def _source(args: tuple[Any, ...]) -> str:
    for a in args:
        if isinstance(a, str | os.PathLike):
            return str(a)
        if isinstance(a, list | tuple) and a and isinstance(a[0], str | os.PathLike):
            return f"{Path(a[0]).parent} ({len(a)} files)"
    return "DICOM input"


def dicom_errors(fn: F) -> F:
    """Turn what pydicom raises for a malformed file (anywhere in ``fn``) into a
    FileFormatError naming the input: a bad DICOM file is the user's problem to fix, never an
    internal error. GcomregErrors pass through unchanged."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except GcomregError:
            raise
        except MemoryError as exc:
            why = f" ({exc})" if str(exc).strip() else ""
            raise FileFormatError(f"{_source(args)}: does not fit in memory{why}") from exc
        except MALFORMED_ERRORS as exc:
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise FileFormatError(f"{_source(args)}: malformed DICOM ({text})") from exc

    return cast(F, wrapper)


#: Suffixes that name a DICOM file.
DICOM_SUFFIXES = (".dcm", ".dicom")

#: Patient and study attributes carried over from a ``like`` dataset (Patient and General Study
#: modules, plus the Frame of Reference: the written images lie in the same patient space).
IDENTITY_KEYWORDS = (
    "PatientName",
    "PatientID",
    "IssuerOfPatientID",
    "PatientBirthDate",
    "PatientSex",
    "PatientAge",
    "PatientSize",
    "PatientWeight",
    "OtherPatientIDsSequence",
    "StudyInstanceUID",
    "StudyDate",
    "StudyTime",
    "StudyID",
    "AccessionNumber",
    "ReferringPhysicianName",
    "StudyDescription",
    "FrameOfReferenceUID",
    "PositionReferenceIndicator",
    "BodyPartExamined",
    "Laterality",
)


def ds_str(value: float) -> str:
    """A number as a DICOM Decimal String: the most significant digits that fit in 16 characters.

    >>> ds_str(9.999999999999998), ds_str(-0.7071067811865476), ds_str(1.5e-7)
    ('10', '-0.7071067811865', '1.5e-07')
    """
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"a Decimal String must be finite, got {v}")
    if v == 0.0:
        return "0"
    for digits in range(16, 0, -1):
        text = f"{v:.{digits}g}"
        if len(text) <= 16:
            return text
    raise ValueError(f"{v} does not fit a Decimal String")


def is_folder_target(path: str | os.PathLike[str]) -> bool:
    """Whether an output path names a DICOM folder: an existing directory, a path ending in a
    separator, or a path without any suffix."""
    s = str(path)
    p = Path(s)
    return p.is_dir() or s.endswith((os.sep, "/")) or p.suffix == ""


def is_dicom_file(path: Path) -> bool:
    """A file with a ``.dcm``/``.dicom`` suffix, or with the ``DICM`` marker after the preamble."""
    if path.suffix.lower() in DICOM_SUFFIXES:
        return True
    try:
        with path.open("rb") as f:
            head = f.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:] == b"DICM"


def is_dicom_path(path: str | os.PathLike[str]) -> bool:
    """Whether an input path is DICOM: a DICOM file (see :func:`is_dicom_file`) or a folder."""
    p = Path(path)
    if p.is_dir():
        return True
    if p.suffix.lower() in DICOM_SUFFIXES:
        return True
    return p.is_file() and is_dicom_file(p)


def _dicom_in(folder: Path, *, recursive: bool) -> list[Path]:
    found = folder.rglob("*") if recursive else folder.iterdir()
    return sorted(
        f
        for f in found
        if f.is_file()
        and not any(part.startswith(".") for part in f.relative_to(folder).parts)
        and f.name.upper() != "DICOMDIR"
        and is_dicom_file(f)
    )


def dicom_files(path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The DICOM files named by a file, a folder, or a list of files.

    A folder contributes its own files; if it has none, those in its sub-folders (as in an
    export with a DICOMDIR tree). Hidden files and ``DICOMDIR`` are skipped, as are files
    that are not DICOM (no ``.dcm`` suffix and no ``DICM`` marker).
    """
    if isinstance(path, str | os.PathLike):
        p = Path(path)
        if p.is_dir():
            files = _dicom_in(p, recursive=False) or _dicom_in(p, recursive=True)
            if not files:
                raise FileFormatError(f"{p}: the folder holds no DICOM files")
            return files
        if not p.exists():
            raise FileFormatError(f"{p}: no such file or folder")
        return [p]
    files = [Path(f) for f in path]
    if not files:
        raise FileFormatError("no DICOM files given")
    for f in files:
        if not f.is_file():
            raise FileFormatError(f"{f}: no such file")
    return files


def read_header(path: Path, *, pixels: bool = False) -> Dataset:
    """Read one DICOM file (without its pixel data unless ``pixels``); errors → FileFormatError."""
    try:
        ds = pydicom.dcmread(str(path), stop_before_pixels=not pixels)
        with warnings.catch_warnings():  # pydicom's value-validation noise (odd UIDs, ...)
            warnings.simplefilter("ignore", UserWarning)
            for _ in ds.iterall():  # decode every element now, so a malformed one is named here
                pass
        return ds
    except InvalidDicomError as exc:
        raise FileFormatError(f"{path}: not a DICOM file ({exc})") from exc
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read as DICOM ({exc})") from exc
    except MALFORMED_ERRORS as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{path}: cannot read as DICOM ({text})") from exc


@dicom_errors
def read_dicom_header(path: str | os.PathLike[str]) -> Dataset:
    """The header (no pixel data) of the first DICOM file of a file or folder: a ``like``
    dataset whose patient, study and frame of reference the written files carry over."""
    return read_header(dicom_files(path)[0])


def _now() -> tuple[str, str]:
    t = datetime.datetime.now()
    return t.strftime("%Y%m%d"), t.strftime("%H%M%S")


@dataclass(frozen=True)
class DicomSource:
    """Where a volume came from: enough to reference its series in a Spatial Registration.

    ``instances`` lists ``(SOP Class UID, SOP Instance UID)`` of the files of the series in
    Instance Number order; ``volume_per_instance`` tells that each file holds one volume
    (multi-frame files), so volume ``k`` of the series is instance ``k``.
    """

    study_uid: str
    series_uid: str
    frame_of_reference_uid: str | None
    instances: tuple[tuple[str, str], ...]
    patient: Dataset
    volume_per_instance: bool = False

    @classmethod
    @dicom_errors
    def from_path(cls, path: str | os.PathLike[str]) -> DicomSource:
        """Read the identifiers of the (single) series in a DICOM file or folder."""
        files = dicom_files(path)
        headers = [read_header(f) for f in files]
        series = {str(h.get("SeriesInstanceUID", "")) for h in headers}
        if len(series) != 1:
            raise FileFormatError(f"{path}: holds {len(series)} series; a registration references one")
        headers.sort(key=lambda h: get_int(h, "InstanceNumber", 0, source=str(path)))
        h0 = headers[0]
        for key in ("StudyInstanceUID", "SeriesInstanceUID", "SOPClassUID", "SOPInstanceUID"):
            if key not in h0:
                raise FileFormatError(f"{files[0]}: has no {key}")
        patient = Dataset()
        for key in (
            "PatientName",
            "PatientID",
            "PatientBirthDate",
            "PatientSex",
            "StudyDate",
            "StudyTime",
            "StudyID",
            "AccessionNumber",
            "ReferringPhysicianName",
        ):
            if key in h0:
                patient[key] = h0[key]
        multi = all(
            get_int(h, "NumberOfFrames", 1, source=str(path)) > 1 or str(h.get("Modality", "")) == "NM" for h in headers
        )
        return cls(
            study_uid=str(h0.StudyInstanceUID),
            series_uid=str(h0.SeriesInstanceUID),
            frame_of_reference_uid=(str(h0.FrameOfReferenceUID) if h0.get("FrameOfReferenceUID") else None),
            instances=tuple((str(h.SOPClassUID), str(h.SOPInstanceUID)) for h in headers),
            patient=patient,
            volume_per_instance=multi,
        )

    def volume(self, index: int | None) -> tuple[tuple[str, str], ...]:
        """The instances holding volume ``index`` of the series (all of them for ``None`` or
        when the volumes are not one per file)."""
        if index is None or not self.volume_per_instance:
            return self.instances
        if not 0 <= index < len(self.instances):
            raise InputError(f"the series has {len(self.instances)} volumes, no volume #{index}")
        return (self.instances[index],)


@dataclass(frozen=True)
class Series:
    """The General Series and Frame of Reference attributes shared by every dataset of one new
    series (``frame_of_reference_uid`` None: the dataset has no Frame of Reference module)."""

    uid: str
    number: int
    description: str
    frame_of_reference_uid: str | None


def new_series(like: Dataset | None, *, description: str, number: int | None = None) -> Series:
    """A new series beside the template ``like``: a new Series UID, the template's frame of
    reference (or a new one), and ``number``, or else the template's Series Number + 1000
    (1 without a template)."""
    if number is None:
        number = int(like.SeriesNumber) + 1000 if like is not None and like.get("SeriesNumber") not in (None, "") else 1
    return Series(generate_uid(), number, description, frame_of_reference_for(like))


def base_dataset(
    sop_class_uid: str,
    *,
    like: Dataset | None,
    modality: str,
    series: Series,
    instance_number: int,
) -> Dataset:
    """A dataset with the file meta, SOP Common, Patient, General Study, General Series,
    Frame of Reference and General Equipment attributes filled in.

    Patient and study identifiers (and the frame of reference) come from ``like`` when it is
    given; otherwise the patient attributes are empty (type 2) and new UIDs are generated.
    """
    date, time = _now()
    ds = Dataset()
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = UID(sop_class_uid)
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    meta.ImplementationClassUID = PYDICOM_IMPLEMENTATION_UID
    meta.ImplementationVersionName = f"GCOMREG_{__version__}"[:16]
    ds.file_meta = meta
    ds.SpecificCharacterSet = "ISO_IR 192"
    ds.SOPClassUID = sop_class_uid
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.InstanceCreationDate = date
    ds.InstanceCreationTime = time
    # Patient and General Study modules (type 2 attributes present, possibly empty)
    ds.PatientName = ""
    ds.PatientID = ""
    ds.PatientBirthDate = ""
    ds.PatientSex = ""
    ds.StudyInstanceUID = generate_uid()
    ds.StudyDate = date
    ds.StudyTime = time
    ds.ReferringPhysicianName = ""
    ds.StudyID = ""
    ds.AccessionNumber = ""
    if like is not None:
        for key in IDENTITY_KEYWORDS:
            if key in like and key not in ("FrameOfReferenceUID", "PositionReferenceIndicator"):
                if key in ("PatientSize", "PatientWeight") and not get_float(like, key):
                    continue  # 0 or empty: unknown, and 0 is not a valid value
                ds[key] = like[key]
        if like.get("SpecificCharacterSet"):
            ds.SpecificCharacterSet = like.SpecificCharacterSet
    # General Series
    ds.Modality = modality
    ds.SeriesInstanceUID = series.uid
    ds.SeriesNumber = series.number
    ds.SeriesDescription = series.description[:64]
    ds.SeriesDate = date
    if "BodyPartExamined" not in ds:  # Laterality is type 2C: empty = unknown
        ds.Laterality = ""
    ds.SeriesTime = time
    # Frame of Reference
    if series.frame_of_reference_uid is not None:
        ds.FrameOfReferenceUID = series.frame_of_reference_uid
        ds.PositionReferenceIndicator = like.get("PositionReferenceIndicator", "") if like is not None else ""
    # General Equipment
    ds.Manufacturer = "gcomreg"
    ds.SoftwareVersions = __version__
    ds.InstanceNumber = instance_number
    ds.ContentDate = date
    ds.ContentTime = time
    return ds


def frame_of_reference_for(like: Dataset | None) -> str:
    """The template's Frame of Reference UID, or a new one."""
    if like is not None and like.get("FrameOfReferenceUID"):
        return str(like.FrameOfReferenceUID)
    return generate_uid()


def save_dataset(ds: Dataset, path: Path) -> None:
    """Write a dataset as a DICOM Part 10 file (explicit VR little endian)."""
    ds.save_as(str(path), enforce_file_format=True)


#: The file gcomreg writes into every DICOM folder it creates, naming the folder (absolute
#: path) and the files written; a folder is replaced only when this proves it is gcomreg's own
#: earlier output for the same path (docs/dicom.md).
OUTPUT_MARKER = ".gcomreg-output.json"
OUTPUT_MARKER_SCHEMA = "gcomreg-output/1"


def _marker_files(folder: Path) -> set[str] | None:
    """The files the marker of ``folder`` says gcomreg wrote there, or None (no valid marker
    for this very path)."""
    try:
        doc = json.loads((folder / OUTPUT_MARKER).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("schema") != OUTPUT_MARKER_SCHEMA:
        return None
    files = doc.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    try:
        same_path = Path(str(doc.get("path", ""))).resolve() == folder.resolve()
    except OSError:
        return None
    return set(files) if same_path else None


def _is_own_dicom_file(path: Path) -> bool:
    """Whether a DICOM file says gcomreg wrote it (Implementation Version Name and Manufacturer)."""
    try:
        ds = pydicom.dcmread(str(path), stop_before_pixels=True, specific_tags=["Manufacturer"])
        name = str(getattr(ds.file_meta, "ImplementationVersionName", "") or "")
        return name.startswith("GCOMREG_") and str(ds.get("Manufacturer", "")) == "gcomreg"
    except Exception:  # unreadable: certainly not provably ours
        return False


def check_dicom_output(path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
    """Refuse (``InputError``, one line saying how to proceed) a DICOM output that would
    replace data gcomreg did not write.

    A folder target may be new, empty, or gcomreg's own earlier output for this path (its
    :data:`OUTPUT_MARKER` lists every entry in it). Anything else needs ``overwrite``, and even
    then only a folder holding nothing but DICOM files is replaced. An existing ``.dcm`` file
    target is replaced only if gcomreg wrote it, or with ``overwrite``.
    """
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return
    if is_folder_target(p) and not (p.is_file() and p.suffix.lower() in DICOM_SUFFIXES):
        if not p.is_dir():
            raise InputError(f"{p}: exists and is not a folder; give a new folder for DICOM output")
        entries = list(p.iterdir())
        if not entries:
            return
        ours = _marker_files(p)
        names = {e.name for e in entries} - {OUTPUT_MARKER}
        if ours is not None and names <= ours and all(e.is_file() for e in entries):
            return
        other = sorted(e.name for e in entries if e.name != OUTPUT_MARKER and not (e.is_file() and is_dicom_file(e)))
        if other:
            raise InputError(
                f"{p}: the folder holds files that are not gcomreg's DICOM output "
                f"({', '.join(other[:3])}{', ...' if len(other) > 3 else ''}); give a new or "
                "empty folder"
            )
        if not overwrite:
            raise InputError(
                f"{p}: the folder holds {len(entries)} DICOM file(s) that gcomreg did not write "
                "there; give a new folder, or --overwrite to replace them"
            )
        return
    if p.is_dir():
        raise InputError(f"{p}: is a folder; give a .dcm file name or a folder path")
    if not overwrite and not _is_own_dicom_file(p):
        raise InputError(
            f"{p}: exists and was not written by gcomreg; give a new file name, or --overwrite to replace it"
        )


@contextlib.contextmanager
def atomic_dicom_folder(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; on success it replaces ``path``.

    An existing ``path`` is replaced only as :func:`check_dicom_output` allows; the new folder
    holds an :data:`OUTPUT_MARKER` naming its files, so a later run may replace it. On an
    exception the temporary folder is removed and ``path`` is left as it was.
    """
    final = Path(path)
    check_dicom_output(final, overwrite=overwrite)
    with atomic_folder(final) as tmp:
        yield tmp
        marker = {
            "schema": OUTPUT_MARKER_SCHEMA,
            "writer": f"gcomreg {__version__}",
            "path": str(final.absolute()),
            "files": sorted(f.name for f in tmp.iterdir()),
        }
        (tmp / OUTPUT_MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")


def as_like(like: Dataset | str | os.PathLike[str] | None) -> Dataset | None:
    """A ``like`` argument as a header dataset (a path is read with :func:`read_dicom_header`)."""
    if like is None or isinstance(like, Dataset):
        return like
    return read_dicom_header(like)


def describe_series(h: Dataset) -> str:
    """``#3 'NM recon' (1.2.3...)``: how an error message names a series."""
    num = h.get("SeriesNumber", "?")
    desc = str(h.get("SeriesDescription", "") or "").strip()
    uid = str(h.get("SeriesInstanceUID", "?"))
    return f"#{num} {desc!r} ({uid})" if desc else f"#{num} ({uid})"


def get_float(ds: Dataset, keyword: str, default: float | None = None) -> float | None:
    """A numeric attribute as a float (the first value of a multi-valued one), or ``default``."""
    v: Any = ds.get(keyword)
    if v is None or v == "":
        return default
    if isinstance(v, pydicom.multival.MultiValue | list | tuple):
        if len(v) == 0:
            return default
        v = v[0]
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def get_int(ds: Dataset, keyword: str, default: int, *, source: str = "") -> int:
    """An integer attribute (IS, US, ...) or ``default`` when absent or empty; a value that is
    not one integer (text, several values, NaN, a fraction) is a FileFormatError naming it."""
    try:
        v: Any = ds.get(keyword)
    except Exception as exc:  # pydicom converts lazily and may fail here
        raise FileFormatError(f"{source or 'DICOM'}: unreadable {keyword} ({exc})") from exc
    if isinstance(v, pydicom.multival.MultiValue | list | tuple):
        if len(v) == 0:
            return default
        if len(v) != 1:
            raise FileFormatError(f"{source or 'DICOM'}: {keyword} must be one integer, got {len(v)} values")
        v = v[0]
    if v is None or v == "":
        return default
    try:
        f = float(v)
        if not np.isfinite(f) or f != round(f):
            raise ValueError(v)
        return int(f)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FileFormatError(f"{source or 'DICOM'}: {keyword} is not an integer ({v!r})") from exc


def int_values(ds: Dataset, keyword: str, *, source: str = "") -> list[int] | None:
    """A multi-valued integer attribute (e.g. Slice Vector) as a list, None when absent/empty;
    non-integers are a FileFormatError naming the attribute."""
    try:
        v: Any = ds.get(keyword)
    except Exception as exc:
        raise FileFormatError(f"{source or 'DICOM'}: unreadable {keyword} ({exc})") from exc
    if v is None or v == "":
        return None
    items = list(v) if isinstance(v, pydicom.multival.MultiValue | list | tuple) else [v]
    out = []
    for x in items:
        try:
            f = float(x)
            if not np.isfinite(f) or f != round(f):
                raise ValueError(x)
            out.append(int(f))
        except (TypeError, ValueError, OverflowError) as exc:
            raise FileFormatError(
                f"{source or 'DICOM'}: {keyword} holds a value that is not an integer ({x!r})"
            ) from exc
    return out


@dicom_errors
def dicom_kind(path: str | os.PathLike[str]) -> str:
    """``"registration"`` (Spatial Registration), ``"projections"`` (NM TOMO) or ``"image"``,
    judged from the first DICOM file of a file or folder."""
    h = read_header(dicom_files(path)[0])
    if str(h.get("SOPClassUID", "")) == "1.2.840.10008.5.1.4.1.1.66.1":
        return "registration"
    itype = [str(v).upper() for v in h.get("ImageType", [])]
    if str(h.get("Modality", "")) == "NM" and itype[2:3] in (["TOMO"], ["GATED TOMO"]):
        return "projections"
    return "image"
