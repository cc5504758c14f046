"""A plain refinement kept as a cross-check: the full-grid RMSD minimised by Powell's method.

This is what the refinement did before the field of view was data (issue 22): every reference
voxel counts, and content the motion moves beyond the moving grid counts as zero. It shares no
code with gcomreg.estimate.refine.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation


def _matrix(p, center):
    r = Rotation.from_rotvec(p[:3]).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = p[3:] + center - r @ center
    return m


def full_grid_refine(ref, mov, start_matrix, *, sigma_vox=1.0):
    """The 4x4 motion (reference point → moving point) minimising the full-grid RMSD of the two
    images presmoothed with ``sigma_vox`` (zero outside the grid), from ``start_matrix``."""
    a = ndi.gaussian_filter(ref.data.astype(np.float64), sigma_vox, mode="constant")
    b = ndi.gaussian_filter(mov.data.astype(np.float64), sigma_vox, mode="constant")
    center = ref.affine[:3, :3] @ ((np.array(ref.shape) - 1) / 2) + ref.affine[:3, 3]

    def cost(p):
        m = _matrix(p, center) @ start_matrix
        t = np.linalg.inv(mov.affine) @ m @ ref.affine
        moved = ndi.affine_transform(b, t[:3, :3], offset=t[:3, 3], order=1, mode="constant", cval=0.0)
        return float(np.sqrt(np.mean((moved - a) ** 2)))

    res = minimize(cost, np.zeros(6), method="Powell", options={"xtol": 1e-4, "ftol": 1e-10, "maxfev": 4000})
    return _matrix(res.x, center) @ start_matrix
