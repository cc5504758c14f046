"""The field of view in DICOM images: Reconstruction Diameter and gcomreg's axial range.

* Reconstruction Diameter (0018,1100), in the NM Reconstruction and PET Image modules: "the
  diameter in mm of the region from within which data were used in creating the reconstruction".
  gcomreg writes it as twice its field of view's radius and reads it as a cylinder about the
  scanner axis through the image grid's transaxial centre (where gcomreg's and vendors'
  reconstructions put the axis).
* The axial range of a field of view narrower than the slices (gcomreg's reconstructions leave
  out the outermost slices, which count activity from beyond the detector's edge) has no standard
  attribute; it goes into a private block, creator ``GCOMREG FIELD OF VIEW`` in group 0x0011,
  element 0x10: two DS values, the lowest and highest patient z (mm; z is the same in LPS and
  RAS). Other tools ignore it; without it the axial range is the slices' extent.
"""

from __future__ import annotations

import math

from pydicom.dataset import Dataset

from gcomreg.errors import InputError
from gcomreg.fov import FieldOfView
from gcomreg.io.dicom.common import ds_str, get_float
from gcomreg.volume import Volume

__all__ = ["PRIVATE_CREATOR", "fov_from_dicom", "fov_to_dicom", "with_dicom_fov"]

PRIVATE_CREATOR = "GCOMREG FIELD OF VIEW"
_GROUP = 0x0011
_Z_RANGE = 0x10


def fov_to_dicom(ds: Dataset, fov: FieldOfView | None) -> None:
    """Write ``fov``'s radius as Reconstruction Diameter and its axial range into the private block."""
    if fov is None:
        return
    if fov.radius_mm is not None:
        ds.ReconstructionDiameter = ds_str(2.0 * fov.radius_mm)
    if fov.z_range_mm is not None:
        block = ds.private_block(_GROUP, PRIVATE_CREATOR, create=True)
        block.add_new(_Z_RANGE, "DS", [ds_str(v) for v in fov.z_range_mm])


def fov_from_dicom(ds: Dataset, volume: Volume) -> FieldOfView | None:
    """The field of view a DICOM image states (``None``: none, the grid box alone)."""
    diameter = get_float(ds, "ReconstructionDiameter")
    radius = 0.5 * diameter if diameter is not None and math.isfinite(diameter) and diameter > 0 else None
    z_range = None
    try:
        block = ds.private_block(_GROUP, PRIVATE_CREATOR)
        values = [float(v) for v in block[_Z_RANGE].value]
        if len(values) == 2 and all(math.isfinite(v) for v in values) and values[0] < values[1]:
            z_range = (values[0], values[1])
    except (KeyError, ValueError, TypeError):
        pass
    if radius is None and z_range is None:
        return None
    centre = volume.center_mm()
    try:
        return FieldOfView(radius_mm=radius, center_xy_mm=(float(centre[0]), float(centre[1])), z_range_mm=z_range)
    except InputError:
        return None


def with_dicom_fov(volumes: list[Volume], ds: Dataset) -> list[Volume]:
    """The volumes with the field of view the dataset states (unchanged when it states none)."""
    if not volumes:
        return volumes
    fov = fov_from_dicom(ds, volumes[0])
    return volumes if fov is None else [v.with_fov(fov) for v in volumes]
