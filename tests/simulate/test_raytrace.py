"""The independent ray-driven forward model (gcomreg.simulate.raytrace) against analytic cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from gcomreg.errors import InputError
from gcomreg.geometry import AcquisitionGeometry, Collimator
from gcomreg.simulate.raytrace import RayProjector, oversampled_affine, oversampled_shape, replicate
from gcomreg.system.projector import SpectProjector
from tests.helpers.spect import attenuated_cylinder_profile, centroid, fwhm_from_variance, make_geometry

MU_CM = 0.15


def fine_centres(rp: RayProjector):
    """World x, y, z (mm) of the fine grid's voxel centres, each of the fine shape."""
    a = rp.image_affine()
    n, _, nz = rp.image_shape
    x = a[0, 3] + a[0, 0] * np.arange(n)
    z = a[2, 3] + a[2, 2] * np.arange(nz)
    return np.meshgrid(x, x, z, indexing="ij")


def fine_cylinder(rp: RayProjector, *, radius_mm, center_mm=(0.0, 0.0), sub=8):
    """Partial-volume cylinder along z (fraction of each fine voxel inside)."""
    n, _, nz = rp.image_shape
    d = rp.voxel_mm
    x = rp.image_affine()[0, 3] + d * np.arange(n)
    off = ((np.arange(sub) + 0.5) / sub - 0.5) * d
    xs = (x[:, None] + off[None, :]).reshape(-1)
    inside = (xs[:, None] - center_mm[0]) ** 2 + (xs[None, :] - center_mm[1]) ** 2 <= radius_mm**2
    frac = inside.reshape(n, sub, n, sub).mean(axis=(1, 3))
    return np.repeat(frac[:, :, None], nz, axis=2).astype(np.float32)


def model_profile(pos_mm, sigma_mm, n, bin_mm):
    """The collimator model for a point at ``pos_mm``: the Gaussian integrated over each bin
    (the fine bins' integrals summed over each coarse bin)."""
    edges = (np.arange(n + 1) - n / 2.0) * bin_mm - pos_mm
    return ndtr(edges[1:] / sigma_mm) - ndtr(edges[:-1] / sigma_mm)


def fine_point(rp: RayProjector, ijk, value=1.0):
    img = np.zeros(rp.image_shape, np.float32)
    img[tuple(ijk)] = value
    return img


# ---------------------------------------------------------------------- grid
def test_fine_grid_covers_the_coarse_grid_voxel_for_voxel():
    g = make_geometry(n_u=8, n_v=6, bin_mm=4.0, n_views=2)
    for k in (1, 2, 3):
        assert oversampled_shape(g, k) == (8 * k, 8 * k, 6 * k)
        fine = oversampled_affine(g, k)
        coarse = g.image_affine()
        # fine voxels k·i … k·i + k − 1 average to the centre of coarse voxel i
        for axis, n in ((0, 8), (2, 6)):
            fi = fine[axis, 3] + fine[axis, axis] * np.arange(k * n)
            ci = coarse[axis, 3] + coarse[axis, axis] * np.arange(n)
            assert np.allclose(fi.reshape(n, k).mean(axis=1), ci)


def test_replicate_keeps_the_concentration_and_the_coarse_sum():
    rng = np.random.default_rng(3)
    x = rng.random((4, 4, 3)).astype(np.float32)
    f = replicate(x, 2)
    assert f.shape == (8, 8, 6)
    assert np.array_equal(f[::2, ::2, ::2], x) and np.array_equal(f[1::2, 1::2, 1::2], x)
    assert f.sum() / 8 == pytest.approx(x.sum(), rel=1e-6)


def test_bad_oversampling_and_shapes_are_refused():
    g = make_geometry(n_u=8, n_v=4, n_views=2)
    for k in (0, 5, 1.5):
        with pytest.raises(InputError, match="oversampling"):
            RayProjector(g, oversample=k)  # type: ignore[arg-type]
    rp = RayProjector(g, oversample=2)
    with pytest.raises(InputError, match="oversampled grid"):
        rp.forward(np.zeros((8, 8, 4), np.float32))
    with pytest.raises(InputError, match="μ-map"):
        rp.with_mu_map(np.zeros((8, 8, 4), np.float32))
    with pytest.raises(InputError, match="negative"):
        rp.with_mu_map(-np.ones(rp.image_shape, np.float32))


# ---------------------------------------------------------------------- attenuation
@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 45.0, 90.0, 200.0])
def test_uniform_attenuating_cylinder_profile_is_analytic(theta_deg):
    """Activity and μ uniform in a cylinder of radius R: p(u) = (1 − e^{−μL})/μ / bin, L = 2√(R² − u²)."""
    g = AcquisitionGeometry(angles_deg=(theta_deg,), radius_mm=(200.0,), n_u=32, n_v=4, bin_mm=4.0)
    r_mm = 50.0
    rp0 = RayProjector(g, oversample=2, resolution_model=False)
    cyl = fine_cylinder(rp0, radius_mm=r_mm)
    rp = rp0.with_mu_map(MU_CM * cyl)
    prof = rp.forward(cyl)[0].mean(axis=1)  # (n_u,)
    expected, u = attenuated_cylinder_profile(g, radius_mm=r_mm, mu_cm=MU_CM, oversample=2)
    core = np.abs(u) <= 0.7 * r_mm
    assert np.allclose(prof[core], expected[core], rtol=0.01)


def test_point_in_an_attenuating_cylinder_loses_exp_minus_mu_l():
    """A small source off the axis: counts with/without μ = exp(−μ L), L from it to the surface."""
    g = make_geometry(n_u=32, n_v=4, bin_mm=4.0, n_views=12, arc_deg=360.0, radius_mm=200.0)
    r_mm = 55.0
    rp0 = RayProjector(g, oversample=2)
    cyl = fine_cylinder(rp0, radius_mm=r_mm)
    rp = rp0.with_mu_map(MU_CM * cyl)
    src = np.zeros(rp.image_shape, np.float32)
    src[38:40, 27:29, 3:5] = 1.0  # a 4 mm cube around x = +13 mm, y = −9 mm
    x, y, _ = fine_centres(rp)
    p = np.array([x[38:40, 0, 0].mean(), y[0, 27:29, 0].mean()])
    ratio = rp.forward(src).sum(axis=(1, 2)) / rp0.forward(src).sum(axis=(1, 2))
    th = np.deg2rad(g.angles_deg)
    d = np.stack([np.sin(th), np.cos(th)], axis=1)
    pd = d @ p
    length = -pd + np.sqrt(pd**2 - p @ p + r_mm**2)
    expected = np.exp(-MU_CM / 10.0 * length)
    assert np.allclose(ratio, expected, rtol=0.01)
    assert expected.min() < 0.5 < expected.max() < 0.6  # the case is not trivial


# ---------------------------------------------------------------------- collimator response
@pytest.mark.parametrize("theta_deg", [0.0, 90.0])
def test_point_fwhm_and_profile_follow_the_collimator_model_at_every_depth(theta_deg):
    col = Collimator(fwhm_at_face_mm=4.0, fwhm_slope=0.05)
    radius = 180.0
    g = AcquisitionGeometry(angles_deg=(theta_deg,), radius_mm=(radius,), n_u=40, n_v=24, bin_mm=4.0, collimator=col)
    rp = RayProjector(g, oversample=2)
    th = np.deg2rad(theta_deg)
    d_hat = np.array([np.sin(th), np.cos(th), 0.0])
    u_hat = np.array([np.cos(th), -np.sin(th), 0.0])
    x, y, z = fine_centres(rp)
    measured, expected, nominal = [], [], []
    for offset in (-30, -14, 0, 15, 31):  # fine voxels along the detector direction
        ijk = np.array([40, 40, 24]) + (np.rint(d_hat) * offset).astype(int)
        p = np.array([x[tuple(ijk)], y[tuple(ijk)], z[tuple(ijk)]])
        depth = p @ d_hat
        sigma = float(col.sigma_mm(radius - depth))
        pr = rp.forward(fine_point(rp, ijk))[0]
        for profile, pos, n in ((pr.sum(axis=1), p @ u_hat, g.n_u), (pr.sum(axis=0), p[2], g.n_v)):
            model = model_profile(pos, sigma, n, g.bin_mm)
            # the shape: the model's Gaussian integrated over each bin, to 1 % of the peak
            assert np.abs(profile / profile.sum() - model).max() < 0.01 * model.max()
            measured.append(fwhm_from_variance(profile, g.bin_mm))
            expected.append(fwhm_from_variance(model, g.bin_mm))
            nominal.append(float(col.fwhm_mm(radius - depth)))
    assert np.allclose(measured, expected, rtol=0.005)
    assert np.allclose(measured, nominal, rtol=0.02)  # Sheppard-corrected, as for SpectProjector
    assert np.all(np.diff(nominal[::2]) < 0)  # nearer the detector: sharper


def test_radius_per_view_sets_the_blur():
    g = AcquisitionGeometry(angles_deg=(0.0, 0.0), radius_mm=(120.0, 260.0), n_u=32, n_v=32, bin_mm=4.0)
    rp = RayProjector(g, oversample=2)
    ijk = (32, 40, 32)
    y, z = fine_centres(rp)[1][ijk], fine_centres(rp)[2][ijk]
    pr = rp.forward(fine_point(rp, ijk))
    w = [fwhm_from_variance(pr[v].sum(axis=0), g.bin_mm) for v in range(2)]
    want = [
        fwhm_from_variance(model_profile(z, float(g.collimator.sigma_mm(r - y)), g.n_v, g.bin_mm), g.bin_mm)
        for r in (120.0, 260.0)
    ]
    assert w == pytest.approx(want, rel=0.005)
    assert w[1] > 1.4 * w[0]


# ---------------------------------------------------------------------- conventions, counts
def test_off_axis_source_projects_to_p_dot_u_at_every_angle():
    g = make_geometry(n_u=32, n_v=8, bin_mm=4.0, n_views=12, arc_deg=360.0, radius_mm=200.0)
    rp = RayProjector(g, oversample=2)
    src = np.zeros(rp.image_shape, np.float32)
    src[44:46, 24:26, 7:9] = 1.0
    x, y, _ = fine_centres(rp)
    p = np.array([x[44:46, 0, 0].mean(), y[0, 24:26, 0].mean(), 0.0])
    pr = rp.forward(src)
    for view, u_hat in enumerate(g.detector_u()):
        u_bin = centroid(pr[view].sum(axis=1)) - (g.n_u - 1) / 2.0
        assert u_bin * g.bin_mm == pytest.approx(float(p @ u_hat), abs=0.1 * g.bin_mm)


def test_without_attenuation_every_view_holds_the_coarse_sum():
    """A smooth object inside the field of view: Σ projection = Σ x_fine / K³ at all angles."""
    g = make_geometry(n_u=24, n_v=16, bin_mm=4.0, n_views=10, arc_deg=360.0, radius_mm=150.0)
    for k in (1, 2, 3):
        rp = RayProjector(g, oversample=k)
        x, y, z = fine_centres(rp)
        blob = np.exp(-((x - 6.0) ** 2 + (y + 4.0) ** 2) / (2 * 9.0**2) - z**2 / (2 * 5.0**2))
        blob = blob.astype(np.float32)
        sums = rp.forward(blob).sum(axis=(1, 2))
        assert np.allclose(sums, blob.sum() / k**3, rtol=2e-3)
        flat = RayProjector(g, oversample=k, resolution_model=False).forward(blob)
        assert np.allclose(flat.sum(axis=(1, 2)), blob.sum() / k**3, rtol=2e-3)


def test_axis_aligned_views_without_blur_are_sums_of_the_replicated_image():
    g = AcquisitionGeometry(angles_deg=(0.0, 90.0, 180.0), radius_mm=(200.0,), n_u=6, n_v=4, bin_mm=4.0)
    rng = np.random.default_rng(1)
    x = rng.random(g.image_shape).astype(np.float32)
    pr = RayProjector(g, oversample=2, resolution_model=False).forward(replicate(x, 2))
    # θ = 0: u = +x, depth along +y; θ = 90: u = −y; θ = 180: u = −x
    assert np.allclose(pr[0], x.sum(axis=1), rtol=1e-5)
    assert np.allclose(pr[1], x.sum(axis=0)[::-1], rtol=1e-5)
    assert np.allclose(pr[2], x.sum(axis=1)[::-1], rtol=1e-5)


def test_forward_many_and_view_subsets_match_single_projections():
    g = make_geometry(n_u=16, n_v=6, bin_mm=5.0, n_views=6, arc_deg=360.0, radius_mm=120.0)
    rng = np.random.default_rng(5)
    rp0 = RayProjector(g, oversample=2)
    rp = rp0.with_mu_map(MU_CM * fine_cylinder(rp0, radius_mm=30.0))
    a = rng.random(rp.image_shape).astype(np.float32)
    b = rng.random(rp.image_shape).astype(np.float32)
    pa, pb = rp.forward_many([a, b])
    assert np.allclose(pa, rp.forward(a), rtol=1e-5, atol=1e-6)
    assert np.allclose(pb, rp.forward(b), rtol=1e-5, atol=1e-6)
    assert np.allclose(rp.forward(a, views=[4, 1]), pa[[4, 1]], rtol=1e-5, atol=1e-6)
    serial = RayProjector(g, oversample=2, mu_map_cm=rp._mu.reshape(rp.image_shape), threads=1)
    assert np.allclose(serial.forward(a), pa, rtol=1e-5, atol=1e-6)


def test_agrees_with_the_reconstruction_projector_on_the_same_grid():
    """Two discretisations of one model: a smooth attenuating object differs by a few %."""
    from gcomreg.simulate.phantoms import make_phantom

    g = make_geometry(n_u=32, n_v=32, bin_mm=12.5, n_views=16, arc_deg=360.0, radius_mm=260.0)
    ph = make_phantom("mcat", size=32, supersample=2)
    ref = SpectProjector(g, mu_map_cm=ph.mu_map_cm.data).forward(ph.activity.data)
    ray = RayProjector(g, oversample=1, mu_map_cm=ph.mu_map_cm.data).forward(ph.activity.data)
    rel = np.linalg.norm(ray - ref) / np.linalg.norm(ref)
    assert 1e-3 < rel < 0.04
