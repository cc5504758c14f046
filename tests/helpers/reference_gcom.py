"""A plain, slow implementation of the GCOM search, kept as a cross-check (not used by gcomreg).

Straight from Feng et al. (2006) sec. II.A, with gcomreg's field-of-view rules for images whose
field of view is their grid box (docs/methods.md, "Truncation and the field of view"). When
neither image is cut by the grid (no face holds more than 5 % of the image's maximum): smooth with
scipy.ndimage.gaussian_filter (zeros beyond the grid), compute p_n = Σ x I^n / Σ I^n with explicit
voxel coordinates, fit every triple of powers by SVD, move the unsmoothed moving image with
trilinear interpolation, and keep the lowest RMSD over the whole grid (eq. 3). When one is cut:
the smoothing is normalised inside the grid (``G∗I / G∗1``: beyond the grid nothing was
measured) and the RMSD is over the reference voxels whose moved position lies inside the moving
grid (the common-support rounds that follow in gcomreg are not part of this reference).
Deliberately shares no code with gcomreg.estimate.gcom except the 3x3 SVD fit, which has its
own test.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import ndimage as ndi


def is_cut(data, *, fraction=0.05):
    """Some face of the grid holds more than ``fraction`` of the image's maximum."""
    a = np.clip(np.asarray(data, dtype=np.float64), 0, None)
    faces = [a[0], a[-1], a[:, 0], a[:, -1], a[:, :, 0], a[:, :, -1]]
    return max(float(f.max()) for f in faces) > fraction * float(a.max())


def plain_points(data, affine, *, sigma, n_powers=5, cut=False):
    img = np.clip(np.asarray(data, dtype=np.float64), 0, None)
    if sigma > 0:
        num = ndi.gaussian_filter(img, sigma, mode="constant", cval=0.0, truncate=4.0)
        den = ndi.gaussian_filter(np.ones_like(img), sigma, mode="constant", cval=0.0, truncate=4.0)
        img = np.clip(num / den if cut else num, 0, None)
    img = img / img.max()
    ijk = np.indices(img.shape).reshape(3, -1).T.astype(np.float64)
    world = ijk @ affine[:3, :3].T + affine[:3, 3]
    flat = img.ravel()
    pts = []
    for n in range(1, n_powers + 1):
        w = flat**n
        pts.append(world.T @ w / w.sum())
    return np.array(pts)


def plain_fit(src, dst):
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1, 1, d]) @ u.T
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = cd - r @ cs
    return m


def plain_rmsd(ref, ref_affine, mov, mov_affine, m, *, cut=False):
    t = np.linalg.inv(mov_affine) @ m @ ref_affine
    moved = ndi.affine_transform(mov.astype(np.float64), t[:3, :3], offset=t[:3, 3], order=1, mode="constant", cval=0.0)
    if not cut:
        return float(np.sqrt(np.mean((moved - ref) ** 2)))
    ijk = np.indices(ref.shape).reshape(3, -1).astype(np.float64)
    to = t[:3, :3] @ ijk + t[:3, 3:4]
    inside = np.all((to >= -1e-4) & (to <= np.array(mov.shape)[:, None] - 1 + 1e-4), axis=0).reshape(ref.shape)
    return float(np.sqrt(np.mean((moved - ref)[inside] ** 2)))


def plain_search(ref, ref_affine, mov, mov_affine, *, sigmas, n_powers=5):
    """All (sigma, triple) candidates with their RMSD (whole grid, or over the overlap when an
    image is cut), best first."""
    cut = is_cut(ref) or is_cut(mov)
    out = []
    for s in sigmas:
        pr = plain_points(ref, ref_affine, sigma=s, n_powers=n_powers, cut=cut)
        pm = plain_points(mov, mov_affine, sigma=s, n_powers=n_powers, cut=cut)
        for tri in itertools.combinations(range(n_powers), 3):
            m = plain_fit(pr[list(tri)], pm[list(tri)])
            rmsd = plain_rmsd(ref, ref_affine, mov, mov_affine, m, cut=cut)
            out.append((rmsd, s, tuple(i + 1 for i in tri), m))
    out.sort(key=lambda x: x[0])
    return out
