"""DICOM input and output (docs/dicom.md).

Read: single-frame slice series (CT, MR, NM, PT), NM multi-frame RECON TOMO volumes, NM TOMO
projections, enhanced multi-frame images and RT Dose grids. Write: volumes as NM Image Storage
multi-frame RECON TOMO, projections as NM TOMO, motions as Spatial Registration. DICOM's LPS+
patient coordinates meet gcomreg's RAS+ world in :func:`~gcomreg.io.dicom.common.lps_ras`.
"""

from gcomreg.io.dicom.assembly import DicomDynamic, read_dicom_dynamic, read_dicom_series
from gcomreg.io.dicom.common import (
    DicomSource,
    check_dicom_output,
    dicom_kind,
    is_dicom_path,
    is_folder_target,
    lps_ras,
    read_dicom_header,
)
from gcomreg.io.dicom.pixels import quantize_uint16
from gcomreg.io.dicom.registration import (
    RegisteredSeries,
    RegistrationItem,
    motions_from_registration,
    read_dicom_registration,
    registration_from_motions,
    write_dicom_registration,
)
from gcomreg.io.dicom.tomo import read_dicom_projections, write_dicom_projections
from gcomreg.io.dicom.writing import write_dicom_image

__all__ = [
    "DicomDynamic",
    "DicomSource",
    "RegisteredSeries",
    "RegistrationItem",
    "check_dicom_output",
    "dicom_kind",
    "is_dicom_output",
    "is_dicom_path",
    "is_folder_target",
    "lps_ras",
    "motions_from_registration",
    "quantize_uint16",
    "read_dicom_dynamic",
    "read_dicom_header",
    "read_dicom_projections",
    "read_dicom_registration",
    "read_dicom_series",
    "registration_from_motions",
    "write_dicom_image",
    "write_dicom_projections",
    "write_dicom_registration",
]


def is_dicom_output(path: object) -> bool:
    """Whether an output path asks for DICOM: a ``.dcm``/``.dicom`` file or a folder
    (an existing directory, a path ending in a separator, or a path without suffix)."""
    s = str(path)
    return s.lower().endswith((".dcm", ".dicom")) or is_folder_target(s)
