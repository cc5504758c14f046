"""Format dispatch for images: every subcommand reads and writes images through here.

Images are read and written by :mod:`gcomreg.io.dynamic` (one reader and one writer for
every image format; :func:`read_series` is its frames without the times and metadata):
NIfTI (``.nii``, ``.nii.gz``, with a BIDS-PET sidecar if there is one) by
:mod:`gcomreg.io.nifti`; DICOM (a ``.dcm`` file, a folder of one series, or a file with the
DICM marker) by :mod:`gcomreg.io.dicom`; ECAT 7 (``.v``) by :mod:`gcomreg.io.ecat`; STIR
Interfile (``.hv``) by :mod:`gcomreg.io.interfile`. Writing chooses by the path:
``.nii``/``.nii.gz`` → NIfTI; ``.hv`` → Interfile; ``.dcm`` or a folder (an existing
directory, a path ending in a separator, or a path without suffix) → DICOM NM images (PT with
``modality="PT"``).
Projections (``ProjectionData``) dispatch the same way: ``.nii``/``.nii.gz`` plus the JSON
sidecar, or NM TOMO ``.dcm``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from gcomreg.errors import FileFormatError, InputError
from gcomreg.geometry import AcquisitionGeometry, ProjectionData, check_mu_map_units
from gcomreg.io import interfile
from gcomreg.io.atomic import check_writable
from gcomreg.io.dynamic import (
    DICOM_OPTIONS,
    DynamicSeries,
    is_ecat_path,
    output_format,
    read_dynamic,
    write_dynamic,
)
from gcomreg.io.motionfile import SCHEMA as MOTION_SCHEMA
from gcomreg.io.nifti import is_nifti_path
from gcomreg.io.projections import (
    PROJECTIONS_SCHEMA,
    read_projections,
    sidecar_path,
    write_projections,
)
from gcomreg.volume import Volume, check_same_grid

__all__ = [
    "DICOM_OPTIONS",
    "check_output",
    "data_kind",
    "output_format",
    "read_mu_map",
    "read_projection_file",
    "read_series",
    "read_volume",
    "write_image",
    "write_projection_file",
]


def _dicom() -> ModuleType:
    """gcomreg.io.dicom, imported on first use (pydicom is not needed for NIfTI-only work)."""
    from gcomreg.io import dicom

    return dicom


def read_series(path: str | os.PathLike[str]) -> list[Volume]:
    """Every frame in an image file, DICOM series or ECAT file (3-D → one frame, 4-D → one per
    frame): the frames of :func:`gcomreg.io.dynamic.read_dynamic`, which also gives their times
    and metadata."""
    return read_dynamic(path).volumes


def read_volume(path: str | os.PathLike[str]) -> Volume:
    """A single 3-D volume; a 4-D file is refused unless it holds one frame."""
    frames = read_series(path)
    if len(frames) != 1:
        raise FileFormatError(f"{path}: expected a 3-D image, got {len(frames)} frames")
    return frames[0]


def read_mu_map(path: str | os.PathLike[str], geometry: AcquisitionGeometry) -> Volume:
    """The μ-map (cm⁻¹ at 140 keV) of an acquisition, on ``geometry.image_affine()``'s grid.

    A map on another grid is an :class:`~gcomreg.errors.InputError`; values that do not look like
    cm⁻¹ give a warning (:func:`gcomreg.geometry.check_mu_map_units`), as ``simulate`` does."""
    mu = read_volume(path)
    grid = Volume(np.zeros(geometry.image_shape, np.float32), geometry.image_affine())
    try:
        check_same_grid(mu, grid, what="μ-map and the projections' image grid")
    except InputError as exc:
        raise InputError(
            f"{path}: {exc} (expected shape {geometry.image_shape} with voxels of {geometry.bin_mm} mm "
            "centred on the rotation axis, the grid of geometry.image_affine())"
        ) from exc
    check_mu_map_units(mu.data, what=str(path))
    return mu


def write_image(
    path: str | os.PathLike[str],
    volumes: Volume | list[Volume],
    *,
    image_format: str | None = None,
    **options: Any,
) -> Path:
    """Write a volume, or a series on one grid, to the format the path names.

    ``image_format`` (``"nifti"`` or ``"dicom"``) overrides the choice by path. DICOM output is
    NM Image Storage (multi-frame RECON TOMO), one file per volume (a folder for a series);
    ``options`` are the DICOM options in :data:`DICOM_OPTIONS`, ignored for NIfTI.
    """
    unknown = set(options) - DICOM_OPTIONS
    if unknown:
        raise TypeError(f"write_image got unknown options {sorted(unknown)}")
    vols = [volumes] if isinstance(volumes, Volume) else list(volumes)
    if not vols:
        raise InputError("nothing to write")
    return write_dynamic(path, DynamicSeries(vols), image_format=image_format, **options)


def check_output(
    path: str | os.PathLike[str] | None,
    *,
    image_format: str | None = None,
    overwrite: bool = False,
) -> None:
    """Check, before any work, that an image or projection output can be written and would
    not replace data gcomreg did not write (``InputError`` otherwise).

    NIfTI and other file outputs: the folder must be writable and the path not a folder.
    DICOM outputs (``.dcm`` or a folder): in addition an existing target must be gcomreg's own
    earlier output, unless ``overwrite`` (:func:`gcomreg.io.dicom.check_dicom_output`).
    """
    if path is None or str(path) == "-":
        return
    p = Path(path)
    dicom = image_format == "dicom" or (image_format is None and not is_nifti_path(p) and _dicom().is_dicom_output(p))
    folder = dicom and _dicom().is_folder_target(p) and p.suffix.lower() not in (".dcm", ".dicom")
    check_writable(p, folder=folder)
    if dicom:
        _dicom().check_dicom_output(p, overwrite=overwrite)


def read_projection_file(path: str | os.PathLike[str], *, radius_mm: float | None = None) -> ProjectionData:
    """Projections from ``name.nii.gz`` + ``name.json`` or from an NM TOMO ``.dcm`` (or folder).

    ``radius_mm`` is used only for a DICOM file without Radial Position.
    """
    p = Path(path)
    if is_nifti_path(p):
        return read_projections(p)
    if interfile.is_interfile_projection_path(p):
        return interfile.read_interfile_projections(p)
    if p.exists() and _dicom().is_dicom_path(p):
        return _dicom().read_dicom_projections(p, radius_mm=radius_mm)
    if not p.exists():
        raise FileFormatError(f"{p}: no such projection file")
    raise FileFormatError(f"{p}: unknown projection format (expected .nii.gz + .json, .h00, .hs or NM TOMO .dcm)")


def write_projection_file(path: str | os.PathLike[str], data: ProjectionData, **options: Any) -> Path:
    """Write projections as ``.nii``/``.nii.gz`` + sidecar, or as NM TOMO (``.dcm`` or a folder)."""
    unknown = set(options) - DICOM_OPTIONS
    if unknown:
        raise TypeError(f"write_projection_file got unknown options {sorted(unknown)}")
    if options.pop("modality", "NM") != "NM":
        raise InputError("projections are written as NM TOMO only (modality NM)")
    p = Path(path)
    if is_nifti_path(p):
        return write_projections(p, data)
    if p.suffix.lower() == ".h00":
        return interfile.write_simind_projections(p, data)
    if p.suffix.lower() == ".hs":
        return interfile.write_stir_projections(p, data)
    if _dicom().is_dicom_output(p):
        return _dicom().write_dicom_projections(p, data, **options)
    raise FileFormatError(f"{p}: unknown projection output (use .nii.gz, .h00, .hs or .dcm)")


def data_kind(path: str | os.PathLike[str]) -> str:
    """What an input holds: ``"image"``, ``"projections"`` (gcomreg projections with their
    sidecar, or NM TOMO), ``"motion"`` (a ``gcomreg-motion/1`` JSON file) or ``"registration"``
    (a DICOM Spatial Registration)."""
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file or folder")
    if p.suffix.lower() == ".json":
        try:
            schema = json.loads(p.read_text(encoding="utf-8")).get("schema")
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
            raise FileFormatError(f"{p}: not a readable JSON file ({exc})") from exc
        if schema == MOTION_SCHEMA:
            return "motion"
        if schema == PROJECTIONS_SCHEMA:
            raise FileFormatError(f"{p}: a projection sidecar; give its data file ({p.stem}.nii.gz)")
        raise FileFormatError(f"{p}: JSON with schema {schema!r}, not a motion file")
    if is_nifti_path(p):
        side = sidecar_path(p)
        if side.exists():
            try:
                if json.loads(side.read_text(encoding="utf-8")).get("schema") == PROJECTIONS_SCHEMA:
                    return "projections"
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                pass
        return "image"
    if is_ecat_path(p):
        return "image"
    if interfile.is_interfile_path(p):
        return "projections" if interfile.is_interfile_projection_path(p) else "image"
    if _dicom().is_dicom_path(p):
        return _dicom().dicom_kind(p)
    raise FileFormatError(
        f"{p}: unknown format (expected .nii, .nii.gz, .hv, .v (ECAT 7), .dcm, a DICOM folder or a motion .json)"
    )
