"""The one place where LPS+ (DICOM, ITK, elastix, STIR) and RAS+ (NIfTI, gcomreg's world) meet.

DICOM patient coordinates, ITK and elastix transforms and STIR images are LPS+ (+x patient
Left, +y Posterior, +z Superior); gcomreg's world frame is RAS+ (+x Right, +y Anterior, +z
Superior). The two differ by ``F = diag(−1, −1, 1)``, which is its own inverse, so every
function here goes either way:

* :func:`lps_ras` for a voxel-to-world affine (its world side: ``F @ affine``) or for points
  and directions (x and y change sign);
* :func:`ras_to_lps` for a point-to-point map (a motion or a registration matrix), whose both
  sides change frame: ``F · M · F``.

>>> lps_ras([10.0, 20.0, 30.0]).tolist()
[-10.0, -20.0, 30.0]
>>> ras_to_lps(np.eye(4)).tolist() == np.eye(4).tolist()
True
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RAS_TO_LPS", "lps_ras", "ras_to_lps"]

#: The 4x4 matrix that maps RAS+ world coordinates to LPS+ (and back: it is its own inverse).
RAS_TO_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
RAS_TO_LPS.setflags(write=False)


def lps_ras(x: ArrayLike) -> NDArray[np.float64]:
    """Convert between LPS+ and RAS+ coordinates (either way: the map is its own inverse).

    ``x`` is either a 4x4 voxel-to-world affine (the world side is converted: ``diag(−1, −1,
    1, 1) @ x``) or points / directions with a last axis of length 3 (x and y change sign).
    Point-to-point maps (motions, registration matrices) go through :func:`ras_to_lps`.
    """
    a = np.asarray(x, dtype=float)
    if a.shape == (4, 4):
        return RAS_TO_LPS @ a
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected a 4x4 affine or (..., 3) coordinates, got shape {a.shape}")
    return a * np.array([-1.0, -1.0, 1.0])


def ras_to_lps(matrix: ArrayLike) -> NDArray[np.float64]:
    """Express a 4x4 point map given in RAS+ world coordinates in LPS+ coordinates (and back)."""
    m = np.asarray(matrix, dtype=float)
    return RAS_TO_LPS @ m @ RAS_TO_LPS
