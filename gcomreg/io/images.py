"""Format dispatch for images: every subcommand reads and writes images through here.

NIfTI (``.nii``, ``.nii.gz``) is handled by :mod:`gcomreg.io.nifti`.
"""

from __future__ import annotations

import os
from pathlib import Path

from gcomreg.errors import FileFormatError
from gcomreg.io.nifti import is_nifti_path, read_nifti_series, write_nifti
from gcomreg.volume import Volume

__all__ = ["read_series", "read_volume", "write_image"]


def read_series(path: str | os.PathLike[str]) -> list[Volume]:
    """Every frame in an image file (3-D → one frame, 4-D → one per frame)."""
    p = Path(path)
    if is_nifti_path(p):
        return read_nifti_series(p)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file")
    raise FileFormatError(f"{p}: unknown image format (expected .nii or .nii.gz)")


def read_volume(path: str | os.PathLike[str]) -> Volume:
    """A single 3-D volume; a 4-D file is refused unless it holds one frame."""
    frames = read_series(path)
    if len(frames) != 1:
        raise FileFormatError(f"{path}: expected a 3-D image, got {len(frames)} frames")
    return frames[0]


def write_image(path: str | os.PathLike[str], volumes: Volume | list[Volume]) -> Path:
    """Write a volume, or a series on one grid, to the format the path names."""
    p = Path(path)
    if is_nifti_path(p):
        return write_nifti(p, volumes)
    raise FileFormatError(f"{p}: unknown output format (use .nii or .nii.gz)")
