"""Small analytic test objects, evaluated exactly at any rigid pose (no resampling).

``blob_phantom(shape, motion=M)`` returns the image whose content is the reference object
moved by ``M`` (reference point x → moving point M·x), i.e. ``img_M(y) = img_ref(M⁻¹ y)``.
"""

from __future__ import annotations

import numpy as np

from gcomreg.motion import RigidMotion, euler_to_rotation
from gcomreg.volume import Volume

# (centre mm, sigmas mm, Euler deg, amplitude): an asymmetric, smooth, non-binary object.
BLOBS = (
    ((0.0, 0.0, 0.0), (22.0, 15.0, 11.0), (10.0, 20.0, 30.0), 1.0),
    ((18.0, -6.0, 5.0), (6.0, 8.0, 5.0), (0.0, 0.0, 40.0), 1.6),
    ((-10.0, 14.0, -8.0), (5.0, 4.0, 7.0), (30.0, 0.0, 0.0), 2.2),
    ((4.0, 4.0, 16.0), (4.0, 4.0, 4.0), (0.0, 0.0, 0.0), 0.9),
)


def grid_affine(shape, voxel_mm=4.0, *, oblique_deg=(0.0, 0.0, 0.0), flip=False):
    """Affine with the grid centred on the world origin; optionally oblique or LPS-like flipped."""
    r = euler_to_rotation(oblique_deg)
    d = np.diag([-voxel_mm, -voxel_mm, voxel_mm]) if flip else np.eye(3) * voxel_mm
    a = np.eye(4)
    a[:3, :3] = r @ d
    a[:3, 3] = -a[:3, :3] @ ((np.asarray(shape) - 1) / 2.0)
    return a


def blob_values(points_mm):
    p = np.asarray(points_mm, dtype=float)
    out = np.zeros(p.shape[:-1])
    for c, s, e, amp in BLOBS:
        r = euler_to_rotation(e)
        q = (p - np.asarray(c)) @ r  # body coordinates
        out += amp * np.exp(-0.5 * np.sum((q / np.asarray(s)) ** 2, axis=-1))
    return out


def blob_phantom(shape=(48, 48, 48), *, motion=None, voxel_mm=4.0, affine=None):
    a = grid_affine(shape, voxel_mm) if affine is None else affine
    ijk = np.indices(shape, dtype=float).reshape(3, -1).T
    world = ijk @ a[:3, :3].T + a[:3, 3]
    if motion is not None:
        world = motion.inverse().apply(world)
    data = blob_values(world).reshape(shape).astype(np.float32)
    return Volume(data, a)


def noisy(volume, *, peak_counts, seed):
    rng = np.random.default_rng(seed)
    lam = volume.data / volume.data.max() * peak_counts
    return volume.with_data(rng.poisson(lam).astype(np.float32))


__all__ = ["BLOBS", "RigidMotion", "blob_phantom", "blob_values", "grid_affine", "noisy"]


def lv_shell(
    shape=(64, 64, 64),
    *,
    voxel_mm=4.0,
    apex_dir=(-0.5, 0.55, -0.67),
    center=(-10.0, 8.0, 5.0),
    outer=(26.0, 45.0),
    inner=(16.0, 35.0),
    base_cut=-22.0,
    defect=None,
    blur_vox=1.5,
    supersample=3,
):
    """A uniform LV: truncated thick ellipsoidal shell (semi-axes (radial, long) in mm), oblique.

    Evaluated with ``supersample``³ sub-samples per voxel (partial volume), then blurred by
    ``blur_vox`` (a SPECT-like resolution). ``defect=(psi_lo, psi_hi, depth_lo, depth_hi, factor)``
    scales the activity by ``factor`` where the display angle (anterior 90, septal 180, degrees)
    and the fractional depth from the apex (0) to the base cut (1) fall in the given ranges.
    Returns the volume and the wall mask (voxels at least half inside the wall).
    """
    from scipy import ndimage as ndi

    a = grid_affine(shape, voxel_mm)
    ax = np.asarray(apex_dir, float) / np.linalg.norm(apex_dir)
    ant = np.array([0.0, 1.0, 0.0]) - ax * ax[1]
    ant /= np.linalg.norm(ant)
    right = np.array([1.0, 0.0, 0.0]) - ax * ax[0]
    sep = right - ant * (right @ ant)
    sep /= np.linalg.norm(sep)
    k = supersample
    offs = (np.arange(k) + 0.5) / k - 0.5
    act = np.zeros(int(np.prod(shape)))
    frac = np.zeros(int(np.prod(shape)))
    ijk = np.indices(shape, dtype=float).reshape(3, -1).T
    for ox in offs:
        for oy in offs:
            for oz in offs:
                w = (ijk + np.array([ox, oy, oz])) @ a[:3, :3].T + a[:3, 3] - np.asarray(center)
                qz, qa, qs = w @ ax, w @ ant, w @ sep
                rr2 = qa**2 + qs**2
                wall = (
                    (rr2 / outer[0] ** 2 + qz**2 / outer[1] ** 2 <= 1.0)
                    & (rr2 / inner[0] ** 2 + qz**2 / inner[1] ** 2 > 1.0)
                    & (qz >= base_cut)
                )
                v = wall.astype(float)
                if defect is not None:
                    lo, hi, d0, d1, f = defect
                    psi = np.mod(np.degrees(np.arctan2(qa, -qs)), 360.0)
                    depth = (outer[1] - qz) / (outer[1] - base_cut)
                    v[wall & (psi >= lo) & (psi < hi) & (depth >= d0) & (depth < d1)] *= f
                act += v
                frac += wall
    img = (act / k**3).reshape(shape).astype(np.float32)
    if blur_vox:
        img = ndi.gaussian_filter(img, blur_vox).astype(np.float32)
    return Volume(img, a), (frac / k**3 >= 0.5).reshape(shape)
