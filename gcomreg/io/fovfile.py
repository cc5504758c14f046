"""Fields of view on disk: the image sidecar's ``field_of_view`` key and ``--fov`` mask images.

An image gcomreg writes carries where it was measured (:class:`gcomreg.fov.FieldOfView`,
docs/conventions.md, "Field of view"):

* NIfTI: the JSON sidecar beside the image (``name.json`` for ``name.nii.gz``, the file BIDS
  puts its metadata in) holds ``"field_of_view": {"radius_mm": R, "center_xy_mm": [x, y],
  "z_range_mm": [lo, hi]}`` (world mm, RAS+; the scanner axis parallel to z through
  ``center_xy_mm``). Other keys of the sidecar are kept as they are.
* DICOM: Reconstruction Diameter (0018,1100), the standard attribute for "the diameter of the
  region from within which data were used in creating the reconstruction", centred on the image
  grid's centre; the axial extent is the slices' (:mod:`gcomreg.io.dicom`).

For any other input the field of view is the image's grid box, or a mask image given with
``--fov`` (non-zero voxels inside; any grid, nearest voxel: :func:`gcomreg.io.images.read_fov_mask`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from gcomreg.errors import FileFormatError, InputError
from gcomreg.fov import FieldOfView
from gcomreg.io.atomic import atomic_write_text

__all__ = ["FOV_KEY", "read_sidecar_fov", "write_sidecar_fov"]

#: The sidecar key that holds the field of view.
FOV_KEY = "field_of_view"
_PROJECTIONS_SCHEMA = "gcomreg-projections/1"


def _sidecar(path: Path) -> Path:
    from gcomreg.io.atomic import full_suffix

    suffix = full_suffix(path)
    return path.with_name(path.name[: len(path.name) - len(suffix)] + ".json")


def _load(side: Path) -> dict[str, Any] | None:
    try:
        obj = json.loads(side.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{side}: the image's JSON sidecar cannot be read ({exc})") from exc
    if not isinstance(obj, dict) or obj.get("schema") == _PROJECTIONS_SCHEMA:
        return None
    return obj


def read_sidecar_fov(path: str | os.PathLike[str]) -> FieldOfView | None:
    """The field of view in the JSON sidecar of the NIfTI image ``path`` (``None``: no sidecar,
    or one without the key). A malformed value is a :class:`FileFormatError` naming the key."""
    side = _sidecar(Path(path))
    obj = _load(side)
    if obj is None or FOV_KEY not in obj:
        return None
    try:
        return FieldOfView.from_dict(obj[FOV_KEY], what=f"{side}: {FOV_KEY}")
    except InputError as exc:
        raise FileFormatError(str(exc)) from exc


def write_sidecar_fov(path: str | os.PathLike[str], fov: FieldOfView | None) -> Path | None:
    """Put ``fov`` into the JSON sidecar of the NIfTI image ``path`` (atomically; other keys of an
    existing sidecar are kept). ``None`` removes a stale key from an earlier output; a mask
    field of view keeps only its analytic part. Returns the sidecar's path if it was written."""
    side = _sidecar(Path(path))
    try:
        obj = _load(side) or {}
    except FileFormatError:
        obj = {}
    entry = None if fov is None else fov.as_dict()
    if not entry:
        if FOV_KEY not in obj:
            return None
        del obj[FOV_KEY]
    else:
        obj[FOV_KEY] = entry
    atomic_write_text(side, json.dumps(obj, indent=2) + "\n")
    return side
