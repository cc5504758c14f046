"""Dynamic series in and out: the frames of one scan, their times and their metadata.

A :class:`DynamicSeries` is what a PET user hands over between steps: the frames (3-D
:class:`~gcomreg.volume.Volume` objects on one grid, in time order), their
:class:`~gcomreg.timing.FrameTimes` (s, relative to ``TimeZero``), and the BIDS-PET metadata,
keyed as BIDS names them (``Units``, ``ImageDecayCorrected``, ``TimeZero``, ``TracerName`` …)
plus every unknown key as read, so that writing back loses nothing. Frame times travel with the
data: every reader fills them where the file has them, every writer writes them.

Formats (docs/formats.md, "Dynamic PET"):

* **NIfTI** (``.nii``, ``.nii.gz``, 3-D or 4-D with the frame axis last) with its BIDS-PET JSON
  sidecar (same name, ``.json``: :mod:`gcomreg.io.bidspet`);
* **DICOM PT** (a folder, a file or a list of files of one series): frames grouped and ordered
  by the timing attributes (:mod:`gcomreg.io.dicom.assembly`, docs/dicom.md);
* **ECAT 7** (``.v``, read with nibabel: :mod:`gcomreg.io.ecat`);
* **Interfile** STIR images (``.hv``): one frame, no times.

A 3-D image is a one-frame series. A series without times has ``times=None`` and
``no_times_reason`` says why (no sidecar, a sidecar without ``FrameTimesStart``, DICOM slices
without timing attributes, a gated series …). Reading does not refuse a series without times:
whether times are needed is the caller's decision (``--min-counts`` or a duration rule needs
them, a gate-to-gate estimate does not), and :meth:`DynamicSeries.require_times` turns the
reason into the one-line error.

Writing (:func:`write_dynamic`): NIfTI + sidecar, both or neither (one output transaction), or
DICOM PT dynamic (PET Image Storage, one file per slice, a folder) with the frame timing
attributes, so that reading back gives the same frames and times.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io import interfile
from gcomreg.io.atomic import output_transaction
from gcomreg.io.bidspet import check_metadata, read_pet_sidecar, sidecar_for, unit_info, write_pet_sidecar
from gcomreg.io.ecat import read_ecat
from gcomreg.io.nifti import is_nifti_path, read_nifti_series, write_nifti
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume

__all__ = [
    "DICOM_OPTIONS",
    "FORMATS",
    "SOURCES",
    "DynamicSeries",
    "is_ecat_path",
    "output_format",
    "read_dynamic",
    "write_dynamic",
]

#: Where a series was read from (:attr:`DynamicSeries.source`); ``"memory"`` for one built in code.
SOURCES = ("nifti", "dicom", "ecat", "interfile", "memory")

#: Keyword options of :func:`write_dynamic` (and :func:`gcomreg.io.images.write_image`) that
#: only DICOM output uses (NIfTI ignores them): ``like`` (a DICOM dataset, file or folder whose
#: patient, study and frame of reference are carried over), ``series_description``,
#: ``series_number``, ``modality`` (``"NM"``: NM Image Storage, one multi-frame file per volume;
#: ``"PT"``: PET Image Storage, one file per slice), ``overwrite`` (replace an existing file or
#: folder that gcomreg did not write).
DICOM_OPTIONS = frozenset({"like", "series_description", "series_number", "modality", "overwrite"})
FORMATS = ("nifti", "dicom", "interfile")

#: Voxel grids of two frames closer than this (mm, in any affine entry) are the same grid.
SAME_GRID_MM = 1e-3


@dataclass(frozen=True)
class DynamicSeries:
    """The frames of one scan with their times and metadata.

    ``volumes``: the frames, 3-D, one grid (shape and affine), in time order. ``times``: one
    start and duration per frame (s, relative to ``metadata["TimeZero"]`` when that is known),
    or ``None`` (then ``no_times_reason`` says why). ``metadata``: BIDS-PET keys and any other
    key as read (never ``FrameTimesStart`` / ``FrameDuration``: those are ``times``).
    ``source``: one of :data:`SOURCES`; ``path``: what it was read from (for messages).

    Built with frames on different grids, times of another length, an unknown ``Units`` or
    non-finite voxels, it raises :class:`~gcomreg.errors.InputError` naming the frame.
    """

    volumes: list[Volume]
    times: FrameTimes | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    source: str = "memory"
    path: str = ""
    no_times_reason: str = ""

    def __post_init__(self) -> None:
        vols = [self.volumes] if isinstance(self.volumes, Volume) else list(self.volumes)
        where = f"{self.path}: " if self.path else ""
        if not vols:
            raise InputError(f"{where}a dynamic series needs at least one frame")
        v0 = vols[0]
        for k, v in enumerate(vols[1:], start=1):
            if v.shape != v0.shape:
                raise InputError(f"{where}frame {k} has shape {v.shape}, frame 0 {v0.shape}: frames of unequal grids")
            if not np.allclose(v.affine, v0.affine, rtol=0, atol=SAME_GRID_MM):
                dev = float(np.abs(v.affine - v0.affine).max())
                raise InputError(
                    f"{where}frame {k}'s affine differs from frame 0's by up to {dev:.3g} mm: frames of unequal grids"
                )
        for k, v in enumerate(vols):
            if not np.all(np.isfinite(v.data)):
                raise InputError(f"{where}frame {k} holds NaN or Inf voxels")
        if self.times is not None and len(self.times) != len(vols):
            raise InputError(f"{where}{len(self.times)} frame times for {len(vols)} frames")
        if self.source not in SOURCES:
            raise InputError(f"unknown source {self.source!r} (one of {', '.join(SOURCES)})")
        meta = dict(self.metadata)
        for key in ("FrameTimesStart", "FrameDuration"):
            if key in meta:
                raise InputError(f"{where}metadata key {key} belongs in times (FrameTimes), not in metadata")
        try:
            check_metadata(meta, where=self.path or "the metadata")
        except FileFormatError as exc:
            raise InputError(str(exc)) from exc
        object.__setattr__(self, "volumes", vols)
        object.__setattr__(self, "metadata", meta)
        if self.times is None and not self.no_times_reason:
            object.__setattr__(self, "no_times_reason", "no frame times were given")

    def __len__(self) -> int:
        return len(self.volumes)

    @property
    def n_frames(self) -> int:
        return len(self.volumes)

    @property
    def units(self) -> str | None:
        """The ``Units`` of the values (BIDS spelling, e.g. ``"Bq/mL"``), ``None`` if unknown."""
        u = self.metadata.get("Units")
        info = unit_info(u) if isinstance(u, str) else None
        return info.name if info is not None else None

    @property
    def units_kind(self) -> str | None:
        """``"concentration"``, ``"rate"``, ``"counts"``, ``"suv"`` (:class:`~gcomreg.io.bidspet.UnitInfo`),
        or ``None`` when ``Units`` is not known: whether frames are means over their duration
        (weighted by duration when summed) or totals (added)."""
        u = self.metadata.get("Units")
        info = unit_info(u) if isinstance(u, str) else None
        return info.kind if info is not None else None

    def require_times(self, why: str) -> FrameTimes:
        """The frame times, or an :class:`InputError` saying that ``why`` (e.g. ``"--min-counts"``)
        needs them and why there are none."""
        if self.times is None:
            where = self.path or "the series"
            raise InputError(f"{where}: {why} needs the frame times, but {self.no_times_reason}")
        return self.times

    def with_volumes(self, volumes: Sequence[Volume]) -> DynamicSeries:
        """The same times and metadata with other frames (e.g. motion-corrected ones)."""
        return DynamicSeries(
            list(volumes), self.times, dict(self.metadata), self.source, self.path, self.no_times_reason
        )

    def subset(self, indices: ArrayLike) -> DynamicSeries:
        """The frames ``indices`` (increasing), with their times and the same metadata."""
        idx = [int(i) for i in np.asarray(indices, dtype=int).ravel()]
        times = self.times.subset(idx) if self.times is not None else None
        return DynamicSeries(
            [self.volumes[i] for i in idx], times, dict(self.metadata), self.source, self.path, self.no_times_reason
        )


def output_format(p: Path, image_format: str | None) -> str:
    """The output format a path names (``"nifti"``, ``"dicom"``, ``"interfile"``), or the one
    ``image_format`` forces (checked against the path)."""
    if image_format is not None:
        if image_format not in FORMATS:
            raise InputError(f"unknown image format {image_format!r} (use {' or '.join(FORMATS)})")
        if image_format == "nifti" and not is_nifti_path(p):
            raise FileFormatError(f"{p}: NIfTI output needs a .nii or .nii.gz path")
        if image_format == "dicom" and is_nifti_path(p):
            raise FileFormatError(f"{p}: DICOM output needs a .dcm path or a folder, not a NIfTI name")
        return image_format
    if is_nifti_path(p):
        return "nifti"
    if p.suffix.lower() == ".hv":
        return "interfile"
    if _dicom().is_dicom_output(p):
        return "dicom"
    raise FileFormatError(f"{p}: unknown output format (use .nii, .nii.gz, .hv, .dcm or a folder for DICOM)")


def _dicom() -> ModuleType:
    """gcomreg.io.dicom, imported on first use (pydicom is not needed for NIfTI-only work)."""
    from gcomreg.io import dicom

    return dicom


def is_ecat_path(path: str | os.PathLike[str]) -> bool:
    """An ECAT 7 image: a ``.v`` file whose first bytes are the ECAT 7 magic ``MATRIX7``
    (a STIR Interfile data file is also called ``.v``, with its ``.hv`` header beside it)."""
    p = Path(path)
    if p.suffix.lower() != ".v" or not p.is_file():
        return False
    try:
        with p.open("rb") as f:
            return f.read(7) == b"MATRIX7"
    except OSError:
        return False


def read_dynamic(path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> DynamicSeries:
    """The frames, times and metadata of an image file, DICOM series or ECAT file.

    ``path``: a NIfTI file (its sidecar read beside it), a DICOM file, folder or list of
    files of one series, an ECAT 7 ``.v`` file, or a STIR ``.hv`` image. Bad input is a
    :class:`~gcomreg.errors.FileFormatError` naming the file (and frame or key); a series
    without times is not (see the module docstring).
    """
    if not isinstance(path, str | os.PathLike):
        return _read_dicom(list(path))
    p = Path(path)
    if is_nifti_path(p):
        return _read_nifti(p)
    if is_ecat_path(p):
        got = read_ecat(p)
        return _wrap(got.volumes, got.times, got.metadata, "ecat", str(p), "")
    if interfile.is_interfile_path(p) and not interfile.is_interfile_projection_path(p):
        vol = interfile.read_interfile_volume(p)
        return DynamicSeries(
            [vol], None, {}, "interfile", str(p), f"{p.name} is an Interfile image without frame times"
        )
    if p.exists() and _dicom().is_dicom_path(p):
        return _read_dicom(p)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file")
    raise FileFormatError(
        f"{p}: unknown image format (expected .nii, .nii.gz, .hv, .v (ECAT 7), .dcm or a DICOM folder)"
    )


def _wrap(
    volumes: Sequence[Volume], times: FrameTimes | None, metadata: dict[str, Any], source: str, where: str, reason: str
) -> DynamicSeries:
    """A reader's result as a series; what the series refuses is a problem of the file."""
    try:
        return DynamicSeries(list(volumes), times, dict(metadata), source, where, reason)
    except InputError as exc:
        raise FileFormatError(str(exc)) from exc


def _read_nifti(p: Path) -> DynamicSeries:
    vols = read_nifti_series(p)
    side = read_pet_sidecar(p, n_frames=len(vols), image=p.name)
    return _wrap(vols, side.times, side.metadata, "nifti", str(p), side.reason)


def _read_dicom(path: Path | list[Any]) -> DynamicSeries:
    got = _dicom().read_dicom_dynamic(path)
    where = str(path) if isinstance(path, Path) else got.source
    return _wrap(got.volumes, got.times, got.metadata, "dicom", where, got.no_times_reason)


def _series_of(series: DynamicSeries | Volume | Sequence[Volume]) -> DynamicSeries:
    if isinstance(series, DynamicSeries):
        return series
    return DynamicSeries([series] if isinstance(series, Volume) else list(series))


def _is_bids_pet_name(p: Path) -> bool:
    name = p.name.lower()
    return name.endswith(("_pet.nii", "_pet.nii.gz"))


def write_dynamic(
    path: str | os.PathLike[str],
    series: DynamicSeries | Volume | Sequence[Volume],
    *,
    image_format: str | None = None,
    **dicom_options: Any,
) -> Path:
    """Write a series (its frames, times and metadata) to the format the path names.

    * ``.nii`` / ``.nii.gz``: 3-D (one frame) or 4-D NIfTI, and its sidecar (same name,
      ``.json``) holding the metadata and ``FrameTimesStart`` / ``FrameDuration``; both files or
      neither (one output transaction). A series with neither times nor metadata gets no
      sidecar. A file named as BIDS names PET images (``*_pet.nii.gz``) warns about the BIDS
      REQUIRED keys the metadata lacks.
    * a folder or ``.dcm`` (or ``image_format="dicom"``): DICOM; ``modality="PT"`` (the default
      for a series with times) writes PET Image Storage, one file per slice, a DYNAMIC series
      with the frame timing attributes; ``dicom_options`` are those of
      :func:`gcomreg.io.dicom.write_dicom_image` (``like``, ``series_description``,
      ``series_number``, ``modality``, ``overwrite``).
    * ``.hv``: a STIR Interfile image (one frame, no times).
    """
    s = _series_of(series)
    p = Path(path)
    fmt = output_format(p, image_format)
    if fmt == "nifti":
        unknown = set(dicom_options) - DICOM_OPTIONS
        if unknown:
            raise TypeError(f"write_dynamic got unknown options {sorted(unknown)}")
        with output_transaction():
            write_nifti(p, s.volumes)
            if s.times is not None or s.metadata:
                write_pet_sidecar(p, s.metadata, s.times, warn_missing=_is_bids_pet_name(p))
            elif _has_frame_times(sidecar_for(p)):
                warnings.warn(
                    f"{sidecar_for(p)} (from before) gives frame times; it stays beside the new {p.name}, "
                    "which it may not describe",
                    MethodWarning,
                    stacklevel=2,
                )
        return p
    if fmt == "interfile":
        if len(s) != 1:
            raise FileFormatError(f"{p}: a STIR .hv image holds one volume, got {len(s)}")
        return interfile.write_stir_volume(p, s.volumes[0])
    options = dict(dicom_options)
    if s.times is not None:
        options.setdefault("modality", "PT")
    return _dicom().write_dicom_image(p, s.volumes, times=s.times, metadata=s.metadata, **options)


def _has_frame_times(side: Path) -> bool:
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(doc, dict) and ("FrameTimesStart" in doc or "FrameDuration" in doc)
