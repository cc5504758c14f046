"""NIfTI-1 images: 3-D volumes and 4-D series (frame axis last), float32, real affine.

Reading uses nibabel's best affine (sform if set, else qform). Writing stores
float32 data with the affine in both the qform and the sform (code 1,
scanner), units mm, through a temporary file renamed into place.
"""

from __future__ import annotations

import gzip
import math
import os
import warnings
import zlib
from pathlib import Path
from typing import Any

import nibabel as nib
import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_path
from gcomreg.volume import Volume

__all__ = ["check_data_size", "is_nifti_path", "load_nifti_array", "read_nifti_series", "write_nifti"]

NIFTI_SUFFIXES = (".nii", ".nii.gz")


def is_nifti_path(path: str | os.PathLike[str]) -> bool:
    return str(path).lower().endswith(NIFTI_SUFFIXES)


NIFTI1_HEADER_BYTES = 348
#: The most a deflate stream can expand (zlib's theoretical limit is about 1032:1).
DEFLATE_MAX_RATIO = 1032


def _gzip_isize(path: Path) -> int | None:
    """ISIZE of a gzip file: its last member's uncompressed size modulo 2**32."""
    try:
        with path.open("rb") as f:
            f.seek(-4, os.SEEK_END)
            tail = f.read(4)
    except OSError:
        return None
    return int.from_bytes(tail, "little") if len(tail) == 4 else None


def _gzip_holds_at_least(path: Path, need: int) -> int:
    """Decompress (in bounded chunks, nothing kept) until ``need`` bytes are seen or the stream
    ends; returns the count seen. Raises FileFormatError for a corrupt stream."""
    seen = 0
    try:
        with gzip.open(path, "rb") as f:
            while seen < need:
                chunk = f.read(min(1 << 20, need - seen))
                if not chunk:
                    break
                seen += len(chunk)
    except (OSError, EOFError, zlib.error) as exc:  # BadGzipFile is an OSError
        raise FileFormatError(f"{path}: a corrupt or truncated gzip stream ({exc})") from exc
    return seen


def check_data_size(path: Path, header: Any) -> None:
    """Refuse a header that claims more data than the file holds, before anything is read.

    The claim is ``vox_offset + prod(shape) · itemsize`` bytes. An uncompressed file is
    compared with its size. A ``.nii.gz`` is compared first with the most its compressed size
    can expand to, then with gzip's ISIZE field; only if ISIZE cannot settle it (data above
    4 GiB, several gzip members) is the stream decompressed, in 1 MiB chunks that are not kept,
    until the claimed size is reached. So memory stays near the real data size, whatever the
    header says.
    """
    try:
        shape = tuple(int(n) for n in header.get_data_shape())
        dtype = np.dtype(header.get_data_dtype())
        offset = int(header.get_data_offset())
    except Exception as exc:  # nibabel raises several types for nonsense headers
        raise FileFormatError(f"{path}: a corrupt NIfTI header ({exc})") from exc
    if not shape or any(n <= 0 for n in shape):
        raise FileFormatError(f"{path}: impossible image size {shape} in the NIfTI header")
    if dtype.kind not in "biuf" or dtype.fields is not None:
        raise FileFormatError(f"{path}: voxel type {dtype} is not supported (expected integers or floats)")
    if offset < 0:
        raise FileFormatError(f"{path}: negative data offset {offset} in the NIfTI header")
    n_voxels = math.prod(shape)
    need = offset + n_voxels * dtype.itemsize
    claim = f"the header claims {'x'.join(map(str, shape))} voxels of {dtype} ({need} bytes with the header)"
    size = path.stat().st_size
    if not path.name.lower().endswith(".gz"):
        if need > size:
            raise FileFormatError(f"{path}: {claim} but the file holds {size} bytes (truncated, or a corrupt header)")
        return
    if need > size * DEFLATE_MAX_RATIO + 4096:
        raise FileFormatError(
            f"{path}: {claim} but {size} compressed bytes cannot hold that much (truncated, or a corrupt header)"
        )
    isize = _gzip_isize(path)
    if isize is not None and need < 2**32 and isize >= need:
        return
    seen = _gzip_holds_at_least(path, need)
    if seen < need:
        raise FileFormatError(
            f"{path}: {claim} but the file holds {seen} bytes when decompressed (truncated, or a corrupt header)"
        )


def load_nifti_array(path: str | os.PathLike[str]) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """A NIfTI file's data (float32, scaled) and best affine; every failure is a FileFormatError.

    The header's claimed size is checked against the file (:func:`check_data_size`) before
    any voxel is read.
    """
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file")
    if p.is_dir():
        raise FileFormatError(f"{p}: is a folder, not a NIfTI file")
    if not p.name.lower().endswith(".gz") and p.stat().st_size < NIFTI1_HEADER_BYTES:
        raise FileFormatError(
            f"{p}: {p.stat().st_size} bytes, too short for a NIfTI header ({NIFTI1_HEADER_BYTES} bytes)"
        )
    try:
        img = nib.load(str(p))
    except Exception as exc:  # nibabel raises many types for corrupt files
        raise FileFormatError(f"{p}: cannot read as NIfTI ({_first_line(exc)})") from exc
    if not isinstance(img, nib.Nifti1Image | nib.Nifti2Image):
        raise FileFormatError(f"{p}: not a NIfTI image ({type(img).__name__})")
    check_data_size(p, img.header)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow in scaling: checked below
            data = np.asarray(img.dataobj, dtype=np.float32)
        affine = np.asarray(img.affine, dtype=float)
    except MemoryError as exc:
        shape = tuple(int(n) for n in img.header.get_data_shape())
        raise FileFormatError(
            f"{p}: the image does not fit in memory ({'x'.join(map(str, shape))} voxels as float32: "
            f"{_size_text(4 * math.prod(shape))})"
        ) from exc
    except Exception as exc:  # nibabel/numpy/gzip raise many types for corrupt files
        raise FileFormatError(f"{p}: cannot read as NIfTI ({_first_line(exc)})") from exc
    return data, affine


def _size_text(nbytes: int) -> str:
    """``480 bytes``, ``3.5 MB``, ``1.37 GB``: a size for a message."""
    if nbytes < 10**6:
        return f"{nbytes} bytes"
    return f"{nbytes / 1e6:.3g} MB" if nbytes < 10**9 else f"{nbytes / 1e9:.3g} GB"


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def read_nifti_series(path: str | os.PathLike[str]) -> list[Volume]:
    """All frames of a NIfTI file: one Volume for 3-D data, one per frame for 4-D (t last)."""
    p = Path(path)
    data, affine = load_nifti_array(p)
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
