"""NIfTI-1 images: 3-D volumes and 4-D series (frame axis last), float32, real affine.

Reading uses nibabel's best affine (sform if set, else qform). Writing stores
float32 data with the affine in both the qform and the sform (code 1,
scanner), units mm, through a temporary file renamed into place.
"""

from __future__ import annotations

import os
from pathlib import Path

import nibabel as nib
import numpy as np

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_path
from gcomreg.volume import Volume

__all__ = ["is_nifti_path", "read_nifti_series", "write_nifti"]

NIFTI_SUFFIXES = (".nii", ".nii.gz")


def is_nifti_path(path: str | os.PathLike[str]) -> bool:
    return str(path).lower().endswith(NIFTI_SUFFIXES)


def read_nifti_series(path: str | os.PathLike[str]) -> list[Volume]:
    """All frames of a NIfTI file: one Volume for 3-D data, one per frame for 4-D (t last)."""
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file")
    try:
        img = nib.load(str(p))
        if not isinstance(img, nib.Nifti1Image | nib.Nifti2Image):
            raise FileFormatError(f"{p}: not a NIfTI image ({type(img).__name__})")
        data = np.asarray(img.dataobj, dtype=np.float32)
        affine = np.asarray(img.affine, dtype=float)
    except FileFormatError:
        raise
    except Exception as exc:  # nibabel raises many types for corrupt files
        raise FileFormatError(f"{p}: cannot read as NIfTI ({exc})") from exc
    while data.ndim > 3 and data.shape[-1] == 1 and data.ndim > 4:
        data = data[..., 0]
    if data.ndim == 5 and data.shape[3] == 1:  # (x, y, z, 1, t) is unusual but seen
        data = data[:, :, :, 0, :]
    if data.ndim not in (3, 4):
        raise FileFormatError(f"{p}: expected a 3-D or 4-D image, got {data.ndim}-D shape {data.shape}")
    if not np.all(np.isfinite(data)):
        bad = int(np.size(data) - np.count_nonzero(np.isfinite(data)))
        raise FileFormatError(f"{p}: {bad} voxel(s) are NaN or Inf")
    if not np.all(np.isfinite(affine)) or abs(np.linalg.det(affine[:3, :3])) < 1e-12:
        raise FileFormatError(f"{p}: the affine is singular or not finite")
    if data.ndim == 3:
        return [Volume(data, affine)]
    return [Volume(np.ascontiguousarray(data[..., t]), affine) for t in range(data.shape[3])]


def write_nifti(path: str | os.PathLike[str], volumes: Volume | list[Volume]) -> Path:
    """Write one volume (3-D) or several on one grid (4-D, frame axis last), float32."""
    vols = [volumes] if isinstance(volumes, Volume) else list(volumes)
    if not vols:
        raise ValueError("nothing to write")
    affine = vols[0].affine
    for v in vols[1:]:
        if v.shape != vols[0].shape or not np.allclose(v.affine, affine, atol=1e-6):
            raise ValueError("all frames of a 4-D NIfTI must share one grid")
    data = vols[0].data if len(vols) == 1 else np.stack([v.data for v in vols], axis=-1)
    img = nib.Nifti1Image(np.asarray(data, dtype=np.float32), affine)
    img.header.set_data_dtype(np.float32)
    img.set_qform(affine, code=1)
    img.set_sform(affine, code=1)
    img.header.set_xyzt_units(xyz="mm", t="sec")
    out = Path(path)
    with atomic_path(out) as tmp:
        nib.save(img, str(tmp))
    return out
