"""Small SPECT test objects on the acquisition's image grid (analytic, partial-volume sampled).

The image grid is ``geometry.image_affine()``: voxel ``(i, j, k)`` is centred at world
``((i − h)·b, (j − h)·b, (k − hv)·b)`` with ``h = (n_u − 1)/2``, ``hv = (n_v − 1)/2``.
"""

from __future__ import annotations

import numpy as np

from gcomreg.geometry import PHOTOPEAK, AcquisitionGeometry, EnergyWindow, orbit


def make_geometry(
    *,
    n_u=32,
    n_v=16,
    bin_mm=4.0,
    n_views=16,
    arc_deg=360.0,
    radius_mm=150.0,
    heads=1,
    start_deg=0.0,
    windows=(PHOTOPEAK,),
):
    angles, head = orbit(n_views=n_views, arc_deg=arc_deg, heads=heads, start_deg=start_deg)
    return AcquisitionGeometry(
        angles_deg=angles,
        radius_mm=(radius_mm,) if np.isscalar(radius_mm) else tuple(radius_mm),
        head=head,
        n_u=n_u,
        n_v=n_v,
        bin_mm=bin_mm,
        windows=tuple(windows),
    )


TEW_WINDOWS = (
    PHOTOPEAK,
    EnergyWindow("scatter_lower", 124.7, 3.5),
    EnergyWindow("scatter_upper", 156.3, 3.5),
)


def voxel_centres_mm(geometry):
    """World x, y, z (mm) of every voxel centre, each ``(n_u, n_u, n_v)``."""
    n, nv, b = geometry.n_u, geometry.n_v, geometry.bin_mm
    x = (np.arange(n) - (n - 1) / 2.0) * b
    z = (np.arange(nv) - (nv - 1) / 2.0) * b
    return np.meshgrid(x, x, z, indexing="ij")


def ellipsoid(geometry, *, center_mm, semi_axes_mm, value=1.0, oversample=4, motion=None):
    """Partial-volume ellipsoid (axes along x, y, z) of ``value`` per fully covered voxel.

    With ``motion`` (a RigidMotion, reference point → moved point) the ellipsoid is drawn in
    the moved pose: the image at ``y`` is the reference object at ``M⁻¹·y``.
    """
    n, nv, b = geometry.n_u, geometry.n_v, geometry.bin_mm
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    out = np.zeros((n, n, nv), dtype=np.float64)
    x, y, z = voxel_centres_mm(geometry)
    c = np.asarray(center_mm, float)
    a = np.asarray(semi_axes_mm, float)
    inv = None if motion is None else motion.inverse()
    for dx in sub:
        for dy in sub:
            for dz in sub:
                pts = np.stack([x + dx * b, y + dy * b, z + dz * b], axis=-1)
                if inv is not None:
                    pts = inv.apply(pts)
                q = (((pts - c) / a) ** 2).sum(axis=-1)
                out += q <= 1.0
    return (value * out / oversample**3).astype(np.float32)


def cylinder(geometry, *, radius_mm, center_mm=(0.0, 0.0), value=1.0, oversample=8):
    """Partial-volume cylinder along z through the whole axial field of view."""
    n, nv, b = geometry.n_u, geometry.n_v, geometry.bin_mm
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    x = (np.arange(n) - (n - 1) / 2.0) * b
    xx, yy = np.meshgrid(x, x, indexing="ij")
    frac = np.zeros((n, n))
    for dx in sub:
        for dy in sub:
            frac += (xx + dx * b - center_mm[0]) ** 2 + (yy + dy * b - center_mm[1]) ** 2 <= radius_mm**2
    frac /= oversample**2
    return np.repeat((value * frac)[:, :, None], nv, axis=2).astype(np.float32)


def point(geometry, ijk, value=1.0):
    img = np.zeros(geometry.image_shape, dtype=np.float32)
    img[tuple(ijk)] = value
    return img


def world_of(geometry, ijk):
    n, nv, b = geometry.n_u, geometry.n_v, geometry.bin_mm
    i, j, k = ijk
    return np.array([(i - (n - 1) / 2.0) * b, (j - (n - 1) / 2.0) * b, (k - (nv - 1) / 2.0) * b])


def fwhm_from_variance(profile, bin_mm, *, sheppard=True):
    """FWHM (mm) of a Gaussian with the profile's variance (minus 1/12 bin² for binning)."""
    p = np.asarray(profile, dtype=np.float64)
    a = np.arange(len(p))
    m = (p * a).sum() / p.sum()
    var = (p * (a - m) ** 2).sum() / p.sum() - (1.0 / 12.0 if sheppard else 0.0)
    return 2.0 * np.sqrt(2.0 * np.log(2.0)) * np.sqrt(var) * bin_mm


def centroid(profile):
    p = np.asarray(profile, dtype=np.float64)
    return float((p * np.arange(len(p))).sum() / p.sum())


def dot_test(forward, back, x_shape, y_shape, *, seed=0):
    """Relative mismatch of ``<H x, y>`` and ``<x, Hᵀ y>`` for random non-negative x, y."""
    rng = np.random.default_rng(seed)
    x = rng.random(x_shape).astype(np.float32)
    y = rng.random(y_shape).astype(np.float32)
    lhs = float(np.vdot(forward(x).astype(np.float64), y.astype(np.float64)))
    rhs = float(np.vdot(x.astype(np.float64), back(y).astype(np.float64)))
    return abs(lhs - rhs) / abs(lhs)


def attenuated_cylinder_profile(geometry, *, radius_mm, mu_cm, oversample):
    """The analytic projection of a uniform cylinder (activity 1, μ ``mu_cm`` cm⁻¹, radius
    ``radius_mm``, on the rotation axis) without blur: ``(1 − e^{−μL})/μ / bin_mm`` with
    ``L = 2√(R² − u²)`` at each of the ``oversample`` fine rays of a bin, averaged over them;
    and the bin centres ``u`` (mm). Returns ``(expected, u)``, each ``(n_u,)``."""
    k, n, b = oversample, geometry.n_u, geometry.bin_mm
    mu_mm = mu_cm / 10.0
    fine_u = (np.arange(k * n) - (k * n - 1) / 2.0) * b / k
    chord = 2.0 * np.sqrt(np.maximum(radius_mm**2 - fine_u**2, 0.0))
    expected = ((1.0 - np.exp(-mu_mm * chord)) / mu_mm / b).reshape(n, k).mean(axis=1)
    return expected, (np.arange(n) - (n - 1) / 2.0) * b
