"""OSEM and motion-modelled OSEM: subsets, convergence, attenuation, scatter, motion direction."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcomreg.errors import InputError
from gcomreg.geometry import PHOTOPEAK, AcquisitionGeometry, EnergyWindow, ProjectionData
from gcomreg.metrics import rmse
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import (
    MotionModelledSystem,
    OsemSettings,
    osem,
    postfilter,
    reconstruct,
    reconstruct_motion,
    scatter_estimate,
    subset_order,
    subset_views,
)
from gcomreg.schedule import MotionSchedule, alternating, periodic
from gcomreg.system.projector import SpectProjector
from tests.helpers.spect import (
    TEW_WINDOWS,
    cylinder,
    dot_test,
    ellipsoid,
    fwhm_from_variance,
    make_geometry,
    point,
    voxel_centres_mm,
)

MU_WATER_CM = 0.15


# ---------------------------------------------------------------------- subsets
def test_subset_order_is_maximin_and_well_spread():
    assert subset_order(1) == (0,)
    assert subset_order(8) == (0, 4, 2, 6, 1, 5, 3, 7)
    assert subset_order(10) == (0, 5, 2, 7, 1, 6, 3, 8, 4, 9)
    for m in range(1, 33):
        order = subset_order(m)
        assert sorted(order) == list(range(m))
        if m >= 4:
            steps = [min((b - a) % m, (a - b) % m) for a, b in itertools.pairwise(order)]
            assert min(steps) >= m // 4
            assert order[1] == m // 2


def test_subsets_are_interleaved_and_partition_the_views():
    groups = subset_views(60, 8)
    assert [list(g[:3]) for g in groups[:2]] == [[0, 8, 16], [1, 9, 17]]
    assert sorted(np.concatenate(groups).tolist()) == list(range(60))
    with pytest.raises(InputError, match="subsets"):
        subset_views(6, 7)


# ---------------------------------------------------------------------- OSEM basics
def _small_phantom(g, motion=None):
    body = dict(center_mm=(0.0, 0.0, 0.0), semi_axes_mm=(48.0, 36.0, 56.0))
    act = (
        ellipsoid(g, value=1.0, motion=motion, **body)
        + ellipsoid(g, center_mm=(14.0, 8.0, 4.0), semi_axes_mm=(12.0, 10.0, 14.0), value=4.0, motion=motion)
        - ellipsoid(g, center_mm=(-16.0, -6.0, -8.0), semi_axes_mm=(9.0, 9.0, 9.0), value=0.8, motion=motion)
    )
    mu = ellipsoid(g, value=MU_WATER_CM, motion=motion, **body)
    return act, mu


def test_mlem_keeps_the_counts_and_positivity():
    # An EM property: after every MLEM iteration Σ (H x) = Σ y exactly.
    g = make_geometry(n_u=20, n_v=8, n_views=12, arc_deg=360.0)
    proj = SpectProjector(g, mu_map_cm=cylinder(g, radius_mm=30.0, value=MU_WATER_CM))
    rng = np.random.default_rng(4)
    y = rng.poisson(proj.forward(cylinder(g, radius_mm=25.0, value=10.0))).astype(np.float32)
    sums = []
    res = osem(
        y,
        proj,
        iterations=3,
        subsets=1,
        callback=lambda it, x: sums.append(float(proj.forward(x).sum())),
    )
    assert np.allclose(sums, y.sum(), rtol=1e-4)
    assert res.image.min() >= 0.0
    assert len(res.seconds_per_iteration) == 3


def test_a_subset_leaves_the_voxels_it_does_not_see_unchanged():
    # Regression: a voxel outside one subset's detector field of view used to be set to 0 by
    # that subset's update, for good, although the other subset sees it.
    g = AcquisitionGeometry(angles_deg=(45.0, 135.0), radius_mm=(150.0,), n_u=16, n_v=4, bin_mm=4.0)
    corner = (14, 14, 2)  # x = y = +26 mm: u = 0 at 45°, u = −36.8 mm (off the detector) at 135°
    proj = SpectProjector(g, resolution_model=False)
    y = proj.forward(point(g, corner, value=100.0))
    assert y[1].sum() == 0.0 and y[0].sum() > 0.0
    assert proj.back(np.ones((1, 16, 4), np.float32), views=[1])[corner] == 0.0
    img = osem(y, proj, iterations=2, subsets=2).image
    assert img[corner] > 0.1 * img.max()


def test_noise_free_phantom_with_ac_and_rr_approaches_the_blurred_truth():
    g = make_geometry(n_u=32, n_v=20, bin_mm=4.0, n_views=32, arc_deg=360.0, radius_mm=150.0)
    act, mu = _small_phantom(g)
    proj = SpectProjector(g, mu_map_cm=mu)
    y = proj.forward(act)
    truth = postfilter(act, fwhm_mm=4.0, voxel_mm=g.bin_mm)  # the truth blurred by one voxel FWHM
    scale = float(truth[act > 0.5].mean())
    errors: list[float] = []
    osem(
        y,
        proj,
        iterations=16,
        subsets=8,
        callback=lambda it, x: errors.append(rmse(x, truth) / scale),
    )
    assert np.all(np.diff(errors) < 0), errors
    assert errors[-1] < 0.08  # relative RMSE after 16 iterations x 8 subsets (measured 0.070)
    assert errors[-1] < 0.55 * errors[0]


def test_uniform_cylinder_is_flat_with_ac_and_cups_without():
    g = make_geometry(n_u=40, n_v=6, bin_mm=4.0, n_views=32, arc_deg=360.0, radius_mm=150.0)
    radius = 70.0
    act = cylinder(g, radius_mm=radius)
    mu = cylinder(g, radius_mm=radius, value=MU_WATER_CM)
    y = SpectProjector(g, mu_map_cm=mu).forward(act)
    x, yy, _ = voxel_centres_mm(g)
    r = np.hypot(x, yy)[:, :, 1:-1]
    edges = np.linspace(0.0, 0.8 * radius, 7)

    def rings(img):
        sl = img[:, :, 1:-1]
        prof = np.array([sl[(r >= a) & (r < b)].mean() for a, b in itertools.pairwise(edges)])
        return prof / prof.mean()

    with_ac = rings(osem(y, SpectProjector(g, mu_map_cm=mu), iterations=10, subsets=8).image)
    without = rings(osem(y, SpectProjector(g), iterations=10, subsets=8).image)
    assert np.abs(with_ac - 1.0).max() < 0.05
    assert without[0] < 0.85 * without[-1]


def test_progress_is_reported_per_subset_and_iterations_are_called_back():
    g = make_geometry(n_u=12, n_v=4, n_views=6)
    data = ProjectionData(geometry=g, windows={"photopeak": np.ones((6, 12, 4), np.float32)})
    calls: list[tuple[str, float]] = []
    its: list[int] = []
    rec = reconstruct(
        data,
        progress=lambda st, f: calls.append((st, f)),
        callback=lambda it, img: its.append(it),
        osem=OsemSettings(iterations=2, subsets=3),
    )
    osem_steps = [f for st, f in calls if st == "osem"]
    assert osem_steps == pytest.approx([k / 6 for k in range(1, 7)])
    assert [f for st, f in calls if st == "sensitivity"] == pytest.approx([1 / 3, 2 / 3, 1.0])
    assert its == [1, 2]
    assert [len(v) for v in rec.subsets] == [2, 2, 2]
    assert sorted(sum(rec.subsets, ())) == list(range(6))


def test_postfilter_has_the_requested_fwhm():
    g = make_geometry(n_u=32, n_v=32, n_views=1)
    out = postfilter(point(g, (16, 16, 16)), fwhm_mm=12.0, voxel_mm=g.bin_mm)
    assert out.sum() == pytest.approx(1.0, rel=1e-5)
    assert fwhm_from_variance(out.sum(axis=(0, 1)), g.bin_mm, sheppard=False) == pytest.approx(12.0, rel=0.02)
    with pytest.raises(InputError):
        postfilter(out, fwhm_mm=-1.0, voxel_mm=4.0)


def test_osem_refuses_bad_counts_and_shapes():
    g = make_geometry(n_u=12, n_v=4, n_views=4)
    proj = SpectProjector(g)
    y = np.ones(proj.projection_shape, np.float32)
    for bad, msg in ((-y, "negative"), (y * np.nan, "NaN")):
        with pytest.raises(InputError, match=msg):
            osem(bad, proj, iterations=1, subsets=2)
    with pytest.raises(InputError, match="shape"):
        osem(y[:3], proj, iterations=1, subsets=2)
    with pytest.raises(InputError, match="additive"):
        osem(y, proj, iterations=1, subsets=2, additive=y[:2])


# ---------------------------------------------------------------------- scatter
def _windows_data(g, peak, lower, upper=None):
    windows = {"photopeak": peak, "scatter_lower": lower}
    if upper is not None:
        windows["scatter_upper"] = upper
    return ProjectionData(geometry=g, windows=windows)


def test_dew_and_tew_estimates_follow_their_formulas():
    g = make_geometry(n_u=8, n_v=4, n_views=2, windows=TEW_WINDOWS)
    shape = (2, 8, 4)
    lower = np.full(shape, 7.0, np.float32)
    upper = np.full(shape, 3.0, np.float32)
    data = _windows_data(g, np.full(shape, 100.0, np.float32), lower, upper)
    assert np.allclose(scatter_estimate(data, method="dew"), 0.5 * 7.0)
    assert np.allclose(scatter_estimate(data, method="dew", dew_k=0.8), 0.8 * 7.0)
    assert np.allclose(scatter_estimate(data, method="tew"), (7.0 / 3.5 + 3.0 / 3.5) * 28.1 / 2.0, rtol=1e-6)
    assert scatter_estimate(data, method="none") is None


def test_missing_scatter_windows_are_a_clear_error():
    g = make_geometry(n_u=8, n_v=4, n_views=2, windows=(PHOTOPEAK, EnergyWindow("scatter_lower", 120.0, 10.0)))
    data = _windows_data(g, np.ones((2, 8, 4), np.float32), np.ones((2, 8, 4), np.float32))
    with pytest.raises(InputError, match="scatter_upper"):
        scatter_estimate(data, method="tew")
    only_peak = ProjectionData(
        geometry=make_geometry(n_u=8, n_v=4, n_views=2),
        windows={"photopeak": np.ones((2, 8, 4), np.float32)},
    )
    with pytest.raises(InputError, match="scatter_lower"):
        reconstruct(only_peak, osem=OsemSettings(scatter="dew"))


def test_scatter_is_modelled_as_an_additive_term():
    g = make_geometry(n_u=24, n_v=6, n_views=16, arc_deg=360.0, windows=TEW_WINDOWS)
    act = cylinder(g, radius_mm=35.0, value=5.0)
    mu = cylinder(g, radius_mm=40.0, value=MU_WATER_CM)
    primary = SpectProjector(g, mu_map_cm=mu).forward(act)
    # A smooth scatter background: 30 % of the primary counts, spread out.
    scatter = np.full(primary.shape, 0.3 * primary.mean(), np.float32)
    lower = scatter / 0.5  # so that DEW with k = 0.5 recovers it exactly
    data = ProjectionData(
        geometry=g,
        windows={
            "photopeak": primary + scatter,
            "scatter_lower": lower,
            "scatter_upper": np.zeros_like(lower),
        },
    )
    with_dew = reconstruct(data, mu_map_cm=mu, osem=OsemSettings(scatter="dew", iterations=6, subsets=4)).image
    without = reconstruct(data, mu_map_cm=mu, osem=OsemSettings(scatter="none", iterations=6, subsets=4)).image
    assert with_dew.sum() == pytest.approx(act.sum(), rel=0.03)
    assert without.sum() > 1.15 * act.sum()
    x, yy, _ = voxel_centres_mm(g)
    core, outside = np.hypot(x, yy) < 25.0, np.hypot(x, yy) > 45.0
    assert with_dew[core].mean() == pytest.approx(5.0, rel=0.03)
    assert without[outside].mean() > 4.0 * with_dew[outside].mean()  # scatter read as activity


# ---------------------------------------------------------------------- motion operators
def _rot90_motion():
    """90° about z through the grid centre, then (+2, −3, +1) voxels of 4 mm.

    It maps voxel centres onto voxel centres, so the moved point is exact.
    """
    return RigidMotion.from_euler((0.0, 0.0, 90.0), translation_mm=(8.0, -12.0, 4.0))


def test_motion_operator_moves_content_by_the_motion():
    g = make_geometry(n_u=32, n_v=16, bin_mm=4.0, n_views=2)
    m = _rot90_motion()
    sched = MotionSchedule(states=(m,), weights=np.ones((2, 1)))
    x = point(g, (12, 18, 8))
    for interp in ("linear", "gaussian"):
        moved = MotionModelledSystem(SpectProjector(g), sched, interp=interp).move(x, state=0)
        # M·p0: (x, y) → (−y, x) about the centre, i.e. (i, j) → (31 − j, i), then + (2, −3, 1).
        assert np.unravel_index(np.argmax(moved), moved.shape) == (15, 9, 9)
        assert moved.sum() == pytest.approx(1.0, rel=1e-5)


@pytest.mark.parametrize("interp", ["gaussian", "linear"])
def test_motion_operators_and_the_whole_system_have_exact_adjoints(interp):
    g = make_geometry(n_u=20, n_v=10, bin_mm=5.0, n_views=8, arc_deg=360.0)
    mu = cylinder(g, radius_mm=35.0, value=MU_WATER_CM)
    states = (
        RigidMotion.identity(),
        RigidMotion.from_euler((3.0, -2.0, 7.0), translation_mm=(4.0, -3.0, 2.0)),
        RigidMotion.from_euler((0.0, 5.0, 0.0), translation_mm=(-6.0, 0.0, 0.0)),
    )
    w = np.zeros((8, 3))
    w[:, 0] = 0.5
    w[::2, 1] = 0.5
    w[1::2, 2] = 0.5
    system = MotionModelledSystem(
        SpectProjector(g, mu_map_cm=mu), MotionSchedule(states=states, weights=w), interp=interp
    )
    for s in (1, 2):
        err = dot_test(
            lambda x, s=s: system.move(x, state=s),
            lambda y, s=s: system.move_adjoint(y, state=s),
            g.image_shape,
            g.image_shape,
        )
        assert err < 1e-5
    assert dot_test(system.forward, system.back, g.image_shape, (8, g.n_u, g.n_v)) < 1e-5
    views = [5, 0, 3]
    assert (
        dot_test(
            lambda x: system.forward(x, views=views),
            lambda y: system.back(y, views=views),
            g.image_shape,
            (3, g.n_u, g.n_v),
            seed=2,
        )
        < 1e-5
    )


def test_states_with_zero_weight_are_skipped():
    g = make_geometry(n_u=16, n_v=6, n_views=4)
    m = RigidMotion.from_translation((8.0, 0.0, 0.0))
    sched = MotionSchedule(states=(RigidMotion.identity(), m), weights=np.array([[1, 0], [1, 0], [0, 1], [0, 1]]))
    proj = SpectProjector(g)
    system = MotionModelledSystem(proj, sched, interp="linear")
    x = np.random.default_rng(1).random(g.image_shape).astype(np.float32)
    out = system.forward(x)
    assert np.allclose(out[:2], proj.forward(x, views=[0, 1]), rtol=1e-6)
    assert np.allclose(out[2:], proj.forward(system.move(x, state=1), views=[2, 3]), rtol=1e-5)


def test_recon_mc_puts_a_moved_point_source_at_the_reference_position():
    g = make_geometry(n_u=32, n_v=16, bin_mm=4.0, n_views=24, arc_deg=360.0, radius_mm=150.0)
    ref_ijk, moved_ijk = (12, 18, 8), (15, 9, 9)  # moved_ijk = M·ref_ijk for _rot90_motion()
    m = _rot90_motion()
    sched = periodic((RigidMotion.identity(), m), n_views=g.n_views)  # views alternate between the states
    proj = SpectProjector(g)
    # Projections simulated view by view from the image in that view's pose.
    pose = [point(g, ref_ijk), point(g, moved_ijk)]
    state = np.argmax(sched.weights, axis=1)
    y = np.stack([proj.forward(pose[state[v]], views=[v])[0] for v in range(g.n_views)])
    for interp in ("gaussian", "linear"):
        img = osem(y, MotionModelledSystem(proj, sched, interp=interp), iterations=8, subsets=4).image
        assert np.unravel_index(np.argmax(img), img.shape) == ref_ijk
        near = img[
            ref_ijk[0] - 2 : ref_ijk[0] + 3,
            ref_ijk[1] - 2 : ref_ijk[1] + 3,
            ref_ijk[2] - 2 : ref_ijk[2] + 3,
        ]
        assert near.sum() > 0.8 * img.sum()
    plain = osem(y, proj, iterations=8, subsets=4).image  # without the motion model: two blurred sources
    assert plain[moved_ijk] > 0.3 * plain[ref_ijk]


@pytest.mark.parametrize("counts", [2e6, 2e5])
@pytest.mark.slow
def test_recon_mc_of_mixed_data_is_closer_to_the_true_motion_reconstruction(counts):
    g = make_geometry(n_u=32, n_v=20, bin_mm=4.0, n_views=24, arc_deg=360.0, radius_mm=150.0)
    m = RigidMotion.from_euler((0.0, 4.0, 8.0), translation_mm=(6.0, -4.0, 3.0))
    act1, mu1 = _small_phantom(g)
    act2, mu2 = _small_phantom(g, motion=m)  # drawn analytically in the moved pose
    p1 = SpectProjector(g, mu_map_cm=mu1)
    clean = 0.5 * p1.forward(act1) + 0.5 * p1.with_mu_map(mu2).forward(act2)  # back and forth at every view
    y = np.random.default_rng(int(counts)).poisson(clean * (counts / clean.sum())).astype(np.float32)
    sched = alternating((RigidMotion.identity(), m), n_views=g.n_views)
    # An estimate 1.5° and 1.4 mm off the true motion, as a GCOM estimate might be.
    estimate = m @ RigidMotion.from_euler((0.0, 0.0, 1.5), translation_mm=(1.0, 1.0, 0.0))
    kw = dict(iterations=4, subsets=6)
    truth = osem(y, MotionModelledSystem(p1, sched), **kw).image
    compensated = osem(y, MotionModelledSystem(p1, sched.with_states((RigidMotion.identity(), estimate))), **kw).image
    uncompensated = osem(y, p1, **kw).image
    assert rmse(compensated, truth) < 0.5 * rmse(uncompensated, truth)


def test_reconstruct_motion_checks_the_schedule_and_returns_the_grid():
    g = make_geometry(n_u=16, n_v=6, n_views=6)
    data = ProjectionData(geometry=g, windows={"photopeak": np.ones((6, 16, 6), np.float32)})
    with pytest.raises(InputError, match="schedule has 4 views"):
        reconstruct_motion(data, alternating((RigidMotion.identity(),), n_views=4))
    with pytest.raises(InputError, match="interpolation"):
        reconstruct_motion(data, alternating((RigidMotion.identity(),), n_views=6), interp="cubic")
    rec = reconstruct_motion(
        data,
        alternating((RigidMotion.identity(), RigidMotion.from_translation((4, 0, 0))), n_views=6),
        osem=OsemSettings(iterations=1, subsets=2, postfilter_fwhm_mm=6.0),
    )
    assert rec.image.shape == g.image_shape
    assert np.array_equal(rec.affine, g.image_affine())
    assert rec.motion_states == 2 and rec.interp == "gaussian"
