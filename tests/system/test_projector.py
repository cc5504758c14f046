"""The SPECT projector: conventions, collimator response, attenuation, exact adjoint."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.errors import InputError, MethodWarning
from gcomreg.geometry import AcquisitionGeometry, Collimator
from gcomreg.system.projector import (
    SpectProjector,
    back_mixture,
    collimator_kernel,
    depth_planes_mm,
    forward_mixture,
)
from tests.helpers.spect import (
    centroid,
    cylinder,
    dot_test,
    fwhm_from_variance,
    make_geometry,
    point,
    world_of,
)

MU_WATER_CM = 0.15  # cm⁻¹, water at 140 keV


# ---------------------------------------------------------------------- kernel and grid
@pytest.mark.parametrize("sigma", [0.3, 0.8, 1.7, 4.2])
def test_collimator_kernel_is_symmetric_normalised_bin_integrated(sigma):
    k = collimator_kernel(sigma, truncate=4.0)
    r = (len(k) - 1) // 2
    assert r >= 4 * sigma
    assert np.array_equal(k, k[::-1])
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    m = np.arange(-r, r + 1)
    var = float((k * m**2).sum())
    # A bin-integrated Gaussian has the variance sigma² + 1/12 (Sheppard), for sigma >~ 0.5.
    if sigma >= 0.8:
        assert var == pytest.approx(sigma**2 + 1.0 / 12.0, rel=2e-3)


def test_collimator_kernel_truncation_at_three_sigmas_at_least():
    with pytest.raises(InputError, match="at least 3"):
        SpectProjector(make_geometry(n_views=2), kernel_truncate_sigma=2.5)
    assert (len(collimator_kernel(2.0, truncate=3.0)) - 1) // 2 == 6


def test_depth_planes_reach_the_image_corners_and_stay_centred():
    for n in (31, 32, 64, 128):
        t = depth_planes_mm(n, 1.0)
        assert len(t) % 2 == n % 2
        assert t[-1] >= np.sqrt(2) * (n - 1) / 2 - 1e-9
        assert np.allclose(t, -t[::-1])


# ---------------------------------------------------------------------- geometry conventions
@pytest.mark.parametrize("resolution_model", [False, True])
def test_off_axis_point_projects_to_the_predicted_u_bin(resolution_model):
    g = make_geometry(n_u=32, n_v=12, bin_mm=4.0, n_views=12, arc_deg=360.0, radius_mm=200.0)
    ijk = (22, 13, 5)  # x = +26 mm, y = −10 mm
    p = world_of(g, ijk)
    proj = SpectProjector(g, resolution_model=resolution_model).forward(point(g, ijk))
    h = (g.n_u - 1) / 2.0
    for view, theta in enumerate(np.deg2rad(g.angles_deg)):
        u_mm = p @ np.array([np.cos(theta), -np.sin(theta), 0.0])
        a_pred = u_mm / g.bin_mm + h
        assert centroid(proj[view].sum(axis=1)) == pytest.approx(a_pred, abs=0.12)
        assert centroid(proj[view].sum(axis=0)) == pytest.approx(ijk[2], abs=1e-4)  # v = z = k
        if not resolution_model:
            assert abs(int(np.argmax(proj[view].sum(axis=1))) - a_pred) <= 0.5 + 1e-9


def test_axis_aligned_views_are_exact_permutations():
    g = make_geometry(n_u=16, n_v=4, n_views=4, arc_deg=360.0)
    rng = np.random.default_rng(3)
    x = rng.random(g.image_shape).astype(np.float32)
    proj = SpectProjector(g, resolution_model=False).forward(x)
    # θ = 0: u = +x, rays along y; θ = 90: u = −y, rays along x; θ = 180: u = −x; θ = 270: u = +y.
    assert np.allclose(proj[0], x.sum(axis=1), rtol=1e-5)
    assert np.allclose(proj[1], x.sum(axis=0)[::-1], rtol=1e-5)
    assert np.allclose(proj[2], x.sum(axis=1)[::-1], rtol=1e-5)
    assert np.allclose(proj[3], x.sum(axis=0), rtol=1e-5)


# ---------------------------------------------------------------------- collimator response
@pytest.mark.parametrize("theta_deg", [0.0, 90.0])
def test_point_fwhm_grows_with_distance_as_configured(theta_deg):
    col = Collimator(fwhm_at_face_mm=4.0, fwhm_slope=0.05)
    radius = 180.0
    g = AcquisitionGeometry(angles_deg=(theta_deg,), radius_mm=(radius,), n_u=64, n_v=48, bin_mm=3.0, collimator=col)
    proj = SpectProjector(g)
    d_hat = np.array([np.sin(np.deg2rad(theta_deg)), np.cos(np.deg2rad(theta_deg)), 0.0])
    measured, expected = [], []
    for offset in (-27, -12, 0, 12, 27):  # voxels along the detector direction
        ijk = np.array([32, 32, 24]) + (np.rint(d_hat) * offset).astype(int)
        depth = world_of(g, ijk) @ d_hat
        pr = proj.forward(point(g, ijk))[0]
        for profile in (pr.sum(axis=1), pr.sum(axis=0)):  # u and v
            measured.append(fwhm_from_variance(profile, g.bin_mm))
            expected.append(float(col.fwhm_mm(radius - depth)))
    assert np.allclose(measured, expected, rtol=0.02)
    assert np.all(np.diff(expected[::2]) < 0)  # nearer the detector: sharper


def test_source_nearer_the_detector_is_blurred_less_at_every_angle():
    g = make_geometry(n_u=40, n_v=8, bin_mm=4.0, n_views=8, arc_deg=360.0, radius_mm=160.0)
    proj = SpectProjector(g)
    for view, theta in enumerate(np.deg2rad(g.angles_deg)):
        d_hat = np.array([np.sin(theta), np.cos(theta), 0.0])
        near = np.rint(np.array([19.5, 19.5, 4]) + np.r_[d_hat[:2] * 12, 0]).astype(int)
        far = np.rint(np.array([19.5, 19.5, 4]) - np.r_[d_hat[:2] * 12, 0]).astype(int)
        w_near = fwhm_from_variance(proj.forward(point(g, near), views=[view])[0].sum(axis=0), g.bin_mm)
        w_far = fwhm_from_variance(proj.forward(point(g, far), views=[view])[0].sum(axis=0), g.bin_mm)
        assert w_near < 0.8 * w_far


def test_radius_per_view_sets_the_blur():
    g = AcquisitionGeometry(angles_deg=(0.0, 0.0), radius_mm=(120.0, 260.0), n_u=32, n_v=32, bin_mm=4.0)
    pr = SpectProjector(g).forward(point(g, (16, 16, 16)))
    w = [fwhm_from_variance(pr[v].sum(axis=0), g.bin_mm) for v in range(2)]
    y = world_of(g, (16, 16, 16))[1]
    assert w == pytest.approx(
        [float(g.collimator.fwhm_mm(120.0 - y)), float(g.collimator.fwhm_mm(260.0 - y))], rel=0.02
    )


def test_blur_preserves_counts_away_from_the_detector_edge():
    g = make_geometry(n_u=32, n_v=32, n_views=6, arc_deg=180.0)
    x = point(g, (16, 15, 16))
    for rr in (False, True):
        pr = SpectProjector(g, resolution_model=rr).forward(x)
        assert pr[0].sum() == pytest.approx(1.0, rel=1e-5)


# ---------------------------------------------------------------------- attenuation
def _chord_to_edge(p, d, radius):
    """Distance from p along unit vector d (transaxial) to the circle of ``radius``."""
    pd = p[:2] @ d[:2]
    return -pd + np.sqrt(pd**2 - (p[:2] @ p[:2] - radius**2))


@pytest.mark.parametrize("ijk", [(24, 24, 8), (24, 33, 8), (15, 28, 8)])
def test_point_in_uniform_cylinder_is_attenuated_by_exp_minus_mu_l(ijk):
    g = make_geometry(n_u=48, n_v=16, bin_mm=3.0, n_views=4, arc_deg=360.0, radius_mm=200.0)
    radius = 60.0
    mu = cylinder(g, radius_mm=radius, value=MU_WATER_CM)
    proj = SpectProjector(g, mu_map_cm=mu).forward(point(g, ijk))
    p = world_of(g, ijk)
    for view, theta in enumerate(np.deg2rad(g.angles_deg)):
        d = np.array([np.sin(theta), np.cos(theta), 0.0])
        expected = np.exp(-MU_WATER_CM / 10.0 * _chord_to_edge(p, d, radius))
        assert proj[view].sum() == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 45.0])
def test_uniform_attenuating_cylinder_matches_the_analytic_projection(theta_deg):
    g = AcquisitionGeometry(angles_deg=(theta_deg,), radius_mm=(200.0,), n_u=64, n_v=4, bin_mm=2.0)
    radius = 50.0
    mu_mm = MU_WATER_CM / 10.0
    act = cylinder(g, radius_mm=radius, value=1.0)
    mu = cylinder(g, radius_mm=radius, value=MU_WATER_CM)
    proj = SpectProjector(g, mu_map_cm=mu, resolution_model=False).forward(act)[0]
    u = (np.arange(g.n_u) - (g.n_u - 1) / 2.0) * g.bin_mm
    inside = np.abs(u) <= 0.7 * radius
    chord = 2.0 * np.sqrt(np.clip(radius**2 - u**2, 0.0, None))
    # Activity 1 per voxel = 1/bin_mm per mm of ray: Σ ≈ (1/b)·∫ exp(−μ s) ds over the chord.
    expected = (1.0 - np.exp(-mu_mm * chord)) / mu_mm / g.bin_mm
    assert np.allclose(proj[inside, 1], expected[inside], rtol=0.01)
    no_att = SpectProjector(g, resolution_model=False).forward(act)[0]
    assert np.allclose(no_att[inside, 1], chord[inside] / g.bin_mm, rtol=0.01)


def test_attenuation_is_towards_the_detector():
    g = make_geometry(n_u=32, n_v=4, n_views=2, arc_deg=360.0)  # views at 0 (detector +y) and 180
    mu = np.zeros(g.image_shape, np.float32)
    mu[:, 20:28, :] = 0.2  # a slab on the anterior side (+y)
    proj = SpectProjector(g, mu_map_cm=mu, resolution_model=False).forward(point(g, (16, 10, 2)))
    assert proj[0].sum() == pytest.approx(np.exp(-0.02 * 8 * g.bin_mm), rel=1e-5)  # through the slab
    assert proj[1].sum() == pytest.approx(1.0, rel=1e-6)  # posterior view: nothing in between


# ---------------------------------------------------------------------- adjoint
@pytest.mark.parametrize("with_mu", [False, True])
@pytest.mark.parametrize("resolution_model", [False, True])
def test_backprojector_is_the_exact_adjoint(with_mu, resolution_model):
    # Two heads, 204 degrees in total, a non-circular orbit, n_u != n_v.
    radius = tuple(150.0 + 10.0 * np.sin(np.arange(12)))
    g = make_geometry(n_u=24, n_v=10, bin_mm=5.0, n_views=6, arc_deg=102.0, heads=2, start_deg=7.0, radius_mm=radius)
    mu = cylinder(g, radius_mm=45.0, value=MU_WATER_CM) if with_mu else None
    proj = SpectProjector(g, mu_map_cm=mu, resolution_model=resolution_model)
    assert dot_test(proj.forward, proj.back, g.image_shape, proj.projection_shape) < 1e-5
    views = [9, 2, 5]
    err = dot_test(
        lambda x: proj.forward(x, views=views),
        lambda y: proj.back(y, views=views),
        g.image_shape,
        (3, g.n_u, g.n_v),
        seed=1,
    )
    assert err < 1e-5


def test_subsets_add_up_to_the_full_projection():
    g = make_geometry(n_u=20, n_v=6, n_views=9, arc_deg=180.0)
    mu = cylinder(g, radius_mm=30.0, value=MU_WATER_CM)
    proj = SpectProjector(g, mu_map_cm=mu, threads=2)
    rng = np.random.default_rng(5)
    x = rng.random(g.image_shape).astype(np.float32)
    full = proj.forward(x)
    assert np.allclose(proj.forward(x, views=[7, 1]), full[[7, 1]], rtol=1e-6)
    y = rng.random(proj.projection_shape).astype(np.float32)
    parts = sum(proj.back(y[list(v)], views=list(v)) for v in (range(0, 9, 2), range(1, 9, 2)))
    assert np.allclose(parts, proj.back(y), rtol=1e-5, atol=1e-6)


def test_serial_and_threaded_projections_agree():
    g = make_geometry(n_u=20, n_v=6, n_views=5, arc_deg=360.0)
    mu = cylinder(g, radius_mm=30.0, value=MU_WATER_CM)
    x = np.random.default_rng(2).random(g.image_shape).astype(np.float32)
    one = SpectProjector(g, mu_map_cm=mu, threads=1)
    two = SpectProjector(g, mu_map_cm=mu, threads=2)
    assert np.allclose(one.forward(x), two.forward(x), rtol=1e-6)
    y = one.forward(x)
    assert np.allclose(one.back(y), two.back(y), rtol=1e-5)


# ---------------------------------------------------------------------- mixtures (several μ-maps)
def test_mixture_is_the_weighted_sum_of_single_projections_and_has_an_exact_adjoint():
    g = make_geometry(n_u=20, n_v=6, n_views=6, arc_deg=360.0)
    base = SpectProjector(g, mu_map_cm=cylinder(g, radius_mm=30.0, value=MU_WATER_CM))
    other = base.with_mu_map(cylinder(g, radius_mm=25.0, center_mm=(8.0, 0.0), value=0.1))
    rng = np.random.default_rng(7)
    xs = [rng.random(g.image_shape).astype(np.float32) for _ in range(2)]
    views = [0, 3, 4]
    w = np.array([[0.5, 0.5], [1.0, 0.0], [0.25, 0.75]], np.float32)
    mix = forward_mixture([base, other], xs, weights=w, views=views)
    ref = w[:, :1, None] * base.forward(xs[0], views=views) + w[:, 1:, None] * other.forward(xs[1], views=views)
    assert np.allclose(mix, ref, rtol=1e-5, atol=1e-6)
    y = rng.random((3, g.n_u, g.n_v)).astype(np.float32)
    b0, b1 = back_mixture([base, other], y, weights=w, views=views)
    lhs = float(np.vdot(mix.astype(np.float64), y))
    rhs = float(np.vdot(xs[0].astype(np.float64), b0) + np.vdot(xs[1].astype(np.float64), b1))
    assert abs(lhs - rhs) / abs(lhs) < 1e-5


def test_mixture_needs_sibling_projectors():
    g = make_geometry(n_u=8, n_v=4, n_views=2)
    a, b = SpectProjector(g), SpectProjector(g)
    with pytest.raises(InputError, match="with_mu_map"):
        forward_mixture([a, b], [np.zeros(g.image_shape)] * 2, weights=np.ones((2, 2)))


# ---------------------------------------------------------------------- bad input
def test_bad_inputs_are_refused_with_clear_messages():
    g = make_geometry(n_u=12, n_v=6, n_views=3)
    with pytest.raises(InputError, match="μ-map has shape"):
        SpectProjector(g, mu_map_cm=np.zeros((12, 12, 5)))
    with pytest.raises(InputError, match="negative"):
        SpectProjector(g, mu_map_cm=np.full(g.image_shape, -0.1))
    with pytest.raises(InputError, match="NaN"):
        SpectProjector(g, mu_map_cm=np.full(g.image_shape, np.nan))
    with pytest.warns(MethodWarning, match="Hounsfield"):
        SpectProjector(g, mu_map_cm=np.full(g.image_shape, 40.0))
    proj = SpectProjector(g)
    with pytest.raises(InputError, match="image has shape"):
        proj.forward(np.zeros((12, 12, 7)))
    with pytest.raises(InputError, match="projections have shape"):
        proj.back(np.zeros((2, 12, 6)))
    with pytest.raises(InputError, match="view indices"):
        proj.forward(np.zeros(g.image_shape), views=[3])
