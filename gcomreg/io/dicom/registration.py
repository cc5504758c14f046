"""Estimated motions as a DICOM Spatial Registration object (docs/dicom.md).

Direction. The Spatial Registration's own Frame of Reference is the Registered RCS (RCS_A):
here the reference series' frame. Each Registration Sequence item's Frame of Reference
Transformation Matrix (PS3.3 C.20.2.1.1) maps a point ``B`` given in that item's coordinates
(the moving series, RCS_B) to ``A = T·B`` in the registered (reference) coordinates, in
DICOM patient coordinates (LPS+). gcomreg's motion ``M`` maps a reference point ``x`` to the
moving point ``M·x`` in RAS+ (docs/conventions.md). So

    T = ras_to_lps(M⁻¹) = F · M⁻¹ · F,   F = diag(−1, −1, 1, 1),   and back  M = (F · T · F)⁻¹.

The first item registers the reference series itself (identity). A moving series with its
own Frame of Reference UID is named by that UID (and its images); one sharing the
reference's frame is named by its images only (Referenced Image Sequence), as the standard
allows, since a transformation from a frame to itself would say nothing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.uid import SpatialRegistrationStorage, generate_uid

from gcomreg.errors import FileFormatError, InputError
from gcomreg.io.atomic import atomic_path
from gcomreg.io.dicom.common import (
    DicomSource,
    Series,
    base_dataset,
    check_dicom_output,
    dicom_errors,
    ds_str,
    is_dicom_path,
    read_header,
    save_dataset,
)
from gcomreg.io.frames import FrameRef
from gcomreg.io.lps import ras_to_lps
from gcomreg.io.motionfile import MotionRecord, MotionSet
from gcomreg.motion import RigidMotion

__all__ = [
    "RegisteredSeries",
    "RegistrationItem",
    "RegistrationPlan",
    "motions_from_registration",
    "read_dicom_registration",
    "registration_from_motions",
    "split_volume_label",
    "write_dicom_registration",
]


@dataclass(frozen=True)
class RegisteredSeries:
    """A moving series (or some of its instances) and its motion relative to the reference.

    ``motion`` is gcomreg's convention: reference point (world mm RAS+) → moving point.
    ``volume`` selects the volume of the series the motion applies to (``None``: all of it).
    """

    source: DicomSource
    motion: RigidMotion
    volume: int | None = None


@dataclass(frozen=True)
class RegistrationItem:
    """One Registration Sequence item read back.

    ``matrix_lps`` is the stored Frame of Reference Transformation Matrix (item coordinates →
    registered coordinates, LPS); ``motion`` is the same registration in gcomreg's
    convention (registered/reference point → item/moving point, RAS).
    """

    frame_of_reference_uid: str | None
    referenced_instances: tuple[str, ...]
    matrix_lps: np.ndarray
    motion: RigidMotion


def _image_refs(pairs: Sequence[tuple[str, str]]) -> DicomSequence:
    items = []
    for sop_class, sop_instance in pairs:
        it = Dataset()
        it.ReferencedSOPClassUID = sop_class
        it.ReferencedSOPInstanceUID = sop_instance
        items.append(it)
    return DicomSequence(items)


def _matrix_item(matrix_lps: np.ndarray, comment: str) -> Dataset:
    mat = Dataset()
    mat.FrameOfReferenceTransformationMatrixType = "RIGID"
    mat.FrameOfReferenceTransformationMatrix = [ds_str(v) for v in np.asarray(matrix_lps).ravel()]
    reg = Dataset()
    reg.RegistrationTypeCodeSequence = DicomSequence()
    reg.FrameOfReferenceTransformationComment = comment[:1024]
    reg.MatrixSequence = DicomSequence([mat])
    return reg


def registration_dataset(
    reference: DicomSource,
    moving: Sequence[RegisteredSeries],
    *,
    reference_volume: int | None = None,
    description: str = "gcomreg motion",
) -> Dataset:
    """The Spatial Registration dataset for ``moving`` series relative to ``reference``
    (its volume ``reference_volume``, or all of it)."""
    if reference.frame_of_reference_uid is None:
        raise InputError("the reference series has no Frame of Reference UID; a Spatial Registration needs one")
    like = Dataset()
    for elem in reference.patient:
        like.add(elem)
    like.StudyInstanceUID = reference.study_uid
    ds = base_dataset(
        SpatialRegistrationStorage,
        like=like,
        modality="REG",
        series=Series(generate_uid(), 999, description, reference.frame_of_reference_uid),
        instance_number=1,
    )
    ds.ContentLabel = "GCOMREG_MOTION"
    ds.ContentDescription = description[:64]
    ds.ContentCreatorName = ""
    items = []
    ref_item = Dataset()
    ref_item.FrameOfReferenceUID = reference.frame_of_reference_uid
    ref_pairs = list(reference.volume(reference_volume))
    ref_item.ReferencedImageSequence = _image_refs(ref_pairs)
    ref_item.MatrixRegistrationSequence = DicomSequence([_matrix_item(np.eye(4), "reference, identity")])
    items.append(ref_item)
    referenced: dict[tuple[str, str], list[tuple[str, str]]] = {
        (reference.study_uid, reference.series_uid): list(ref_pairs)
    }
    for k, m in enumerate(moving):
        pairs = list(m.source.volume(m.volume))
        it = Dataset()
        if m.source.frame_of_reference_uid not in (None, reference.frame_of_reference_uid):
            it.FrameOfReferenceUID = m.source.frame_of_reference_uid
        it.ReferencedImageSequence = _image_refs(pairs)
        t = ras_to_lps(m.motion.inverse().matrix)
        it.MatrixRegistrationSequence = DicomSequence([_matrix_item(t, f"moving {k + 1} to reference, LPS mm")])
        items.append(it)
        bucket = referenced.setdefault((m.source.study_uid, m.source.series_uid), [])
        bucket.extend(p for p in pairs if p not in bucket)
    ds.RegistrationSequence = DicomSequence(items)
    # Common Instance Reference: every referenced instance, by series and study
    same: list[Dataset] = []
    other: dict[str, list[Dataset]] = {}
    for (study, series), pairs in referenced.items():
        s = Dataset()
        s.SeriesInstanceUID = series
        s.ReferencedInstanceSequence = _image_refs(pairs)
        if study == reference.study_uid:
            same.append(s)
        else:
            other.setdefault(study, []).append(s)
    ds.ReferencedSeriesSequence = DicomSequence(same)
    if other:
        studies = []
        for study, series_items in other.items():
            st = Dataset()
            st.StudyInstanceUID = study
            st.ReferencedSeriesSequence = DicomSequence(series_items)
            studies.append(st)
        ds.StudiesContainingOtherReferencedInstancesSequence = DicomSequence(studies)
    return ds


def write_dicom_registration(
    path: str | os.PathLike[str],
    reference: DicomSource,
    moving: Sequence[RegisteredSeries],
    *,
    reference_volume: int | None = None,
    description: str = "gcomreg motion",
    overwrite: bool = False,
) -> Path:
    """Write a Spatial Registration (``.dcm``) of the moving series onto the reference
    (volume ``reference_volume`` of its series, or all of it), atomically. An existing file
    is replaced only if gcomreg wrote it, or with ``overwrite``."""
    check_dicom_output(path, overwrite=overwrite)
    if not moving:
        raise InputError("no moving series to register")
    ds = registration_dataset(reference, moving, reference_volume=reference_volume, description=description)
    out = Path(path)
    with atomic_path(out) as tmp:
        save_dataset(ds, tmp)
    return out


@dicom_errors
def read_dicom_registration(path: str | os.PathLike[str]) -> list[RegistrationItem]:
    """The items of a Spatial Registration file, with RIGID matrices converted to motions."""
    p = Path(path)
    ds = read_header(p)
    if str(ds.get("SOPClassUID", "")) != SpatialRegistrationStorage:
        raise FileFormatError(f"{p}: not a Spatial Registration (SOP class {ds.get('SOPClassUID', '?')})")
    out = []
    for i, item in enumerate(ds.get("RegistrationSequence") or []):
        try:
            mat = item.MatrixRegistrationSequence[0].MatrixSequence[0]
            kind = str(mat.get("FrameOfReferenceTransformationMatrixType", ""))
            t = np.array([float(v) for v in mat.FrameOfReferenceTransformationMatrix]).reshape(4, 4)
        except (AttributeError, IndexError, ValueError, TypeError) as exc:
            raise FileFormatError(f"{p}: registration item {i + 1} has no 4x4 matrix") from exc
        if kind != "RIGID":
            raise FileFormatError(f"{p}: registration item {i + 1} is {kind or 'untyped'}, not RIGID")
        try:  # RIGID: "rotation and translation only" (PS3.3 C.20.2.1.2): a scale or a mirror is refused
            motion = RigidMotion.from_matrix(ras_to_lps(t), orthonormalize=True).inverse()
        except ValueError as exc:  # gcomreg.motion.check_rigid's InputError
            raise FileFormatError(f"{p}: registration item {i + 1} (RIGID): {exc}") from exc
        refs = tuple(str(r.ReferencedSOPInstanceUID) for r in item.get("ReferencedImageSequence") or [])
        uid = str(item.FrameOfReferenceUID) if item.get("FrameOfReferenceUID") else None
        out.append(RegistrationItem(uid, refs, t, motion))
    if not out:
        raise FileFormatError(f"{p}: the Registration Sequence is empty")
    return out


@dataclass(frozen=True)
class RegistrationPlan:
    """The series a motion file speaks of: the reference (its volume ``reference_volume``, or
    all of it) and the moving series with their motions, ready for
    :func:`write_dicom_registration`."""

    reference: DicomSource
    reference_volume: int | None
    moving: list[RegisteredSeries]


def split_volume_label(label: str) -> tuple[str, int | None]:
    """A motion-file label: ``"gates#3"`` → ``("gates", 3)``, ``"a.dcm"`` → ``("a.dcm", None)``
    (:class:`gcomreg.io.frames.FrameRef`)."""
    ref = FrameRef.parse(label)
    return ref.path, ref.frame


def _resolve(label: str, base_dir: Path) -> Path:
    p = Path(label)
    if not (p.exists() or p.is_absolute()):
        p = base_dir / p
    return p.resolve()


def registration_from_motions(
    motions: MotionSet,
    *,
    base_dir: str | os.PathLike[str],
    reference: str | os.PathLike[str] | None = None,
    moving: Sequence[str | os.PathLike[str]] | None = None,
) -> RegistrationPlan:
    """The DICOM series a motion file speaks of: its reference and one moving series per frame.

    Paths default to the motion file's ``reference`` and ``frames[].moving`` labels (``path#k``
    selects volume k), resolved against ``base_dir`` when relative and not found as given;
    ``reference`` / ``moving`` (one per frame) override them. Frames that are the reference
    volume itself (a baseline) are left out; a baseline frame also tells which volume of a
    4-D reference is the reference.
    """
    base = Path(base_dir)
    ref_label = str(reference) if reference is not None else motions.reference
    if not ref_label:
        raise InputError("the motion file names no reference image; give the reference DICOM series")
    ref_path, ref_volume = split_volume_label(ref_label)
    ref_file = _resolve(ref_path, base)
    if not (ref_file.exists() and is_dicom_path(ref_file)):
        raise InputError(
            f"the reference {ref_file} is not a DICOM file or folder; a Spatial "
            "Registration references DICOM series (give --reference)"
        )
    ref_src = DicomSource.from_path(ref_file)
    labels = [str(m) for m in moving] if moving else [f.moving or "" for f in motions.frames]
    if len(labels) != len(motions.frames):
        raise InputError(f"{len(labels)} moving series given for {len(motions.frames)} motions")
    if ref_volume is None:  # a 4-D reference estimated against its own frame: the baseline's
        for frame, label in zip(motions.frames, labels, strict=True):
            path, volume = split_volume_label(label)
            if frame.method == "baseline" and path and _resolve(path, base) == ref_file:
                ref_volume = volume
                break
    sources: dict[Path, DicomSource] = {ref_file: ref_src}
    out: list[RegisteredSeries] = []
    for frame, label in zip(motions.frames, labels, strict=True):
        path, volume = split_volume_label(label)
        if not path:
            raise InputError(f"motion frame {frame.index} names no moving image")
        f = _resolve(path, base)
        if f == ref_file and volume == ref_volume and frame.motion.allclose(RigidMotion.identity()):
            continue
        if not (f.exists() and is_dicom_path(f)):
            raise InputError(f"the moving image {f} is not a DICOM file or folder")
        if f not in sources:
            sources[f] = DicomSource.from_path(f)
        out.append(RegisteredSeries(sources[f], frame.motion, volume))
    if not out:
        raise InputError("the motion file holds no motion other than the reference itself")
    return RegistrationPlan(ref_src, ref_volume, out)


def motions_from_registration(items: Sequence[RegistrationItem], *, source: str) -> MotionSet:
    """A ``gcomreg-motion/1`` set from registration items: one frame per item after the first
    (the registered frame's own item), moving = the item's frame of reference or first image."""
    frames = []
    for k, item in enumerate(items[1:] if len(items) > 1 else items):
        label = item.frame_of_reference_uid or (item.referenced_instances[0] if item.referenced_instances else "")
        frames.append(MotionRecord(motion=item.motion, index=k, moving=label, method="dicom-registration"))
    return MotionSet(frames=frames, reference=source)
