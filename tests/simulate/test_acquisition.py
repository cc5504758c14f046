"""Simulated acquisitions with a stand-in projector: counts, noise, schedules, scatter, tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcomreg.errors import InputError
from gcomreg.geometry import image_affine
from gcomreg.io.projections import (
    read_projections,
    read_schedule,
    write_projections,
    write_schedule,
)
from gcomreg.motion import RigidMotion
from gcomreg.simulate import acquisition as S
from gcomreg.simulate import phantoms as P
from gcomreg.volume import Volume
from tests.helpers.projector_double import SumProjector, sum_projector_factory

N, BIN = 24, 400.0 / 24  # a coarse 24³ grid keeps these tests quick


@pytest.fixture(scope="module")
def geometry():
    return S.acquisition_geometry(n_u=N, n_v=N, bin_mm=BIN, n_views=12, arc_deg=180.0)


@pytest.fixture(scope="module")
def mcat_states():
    return [S.ObjectState.from_phantom(P.mcat(size=N, motion=m, supersample=2)) for _, m in P.paper_states("mcat")]


def simulate(states, geometry, **kw):
    return S.simulate_acquisition(states, geometry, projector_for=sum_projector_factory(geometry), **kw)


def test_counts_in_the_heart_scale_exactly(mcat_states, geometry):
    sim = simulate(mcat_states[:1], geometry, counts_heart=1e6, noise=False)
    assert sim.heart_counts == pytest.approx(1e6, rel=1e-12)
    # the heart projected on its own (a linear projector) gives the same scale
    heart = mcat_states[0].heart
    direct = SumProjector(geometry).forward(heart.data).astype(np.float64).sum()
    assert sim.scale * direct == pytest.approx(1e6, rel=1e-5)
    # heart and rest projected separately add up to the whole object
    whole = SumProjector(geometry).forward(mcat_states[0].activity.data).astype(np.float64)
    np.testing.assert_allclose(sim.expected["photopeak"], sim.scale * whole, rtol=1e-4, atol=1e-6)
    assert sim.projections.photopeak.sum(dtype=np.float64) == pytest.approx(sim.total_counts, rel=1e-5)
    for c in (5e5, 1e5):
        other = simulate(mcat_states[:1], geometry, counts_heart=c, noise=False)
        assert other.heart_counts == pytest.approx(c, rel=1e-12)
        np.testing.assert_allclose(other.expected["photopeak"], sim.expected["photopeak"] * (c / 1e6), rtol=1e-12)


@pytest.mark.parametrize("scatter", [None, S.ScatterModel()])
def test_total_counts_scale_exactly(mcat_states, geometry, scatter):
    sim = simulate(
        mcat_states,
        geometry,
        schedule=S.orbit_schedule([RigidMotion.identity(), P.MCAT_MOTION], geometry, kind="alternating"),
        counts_total=2.5e6,
        scatter=scatter,
        noise=False,
    )
    assert sim.expected["photopeak"].sum() == pytest.approx(2.5e6, rel=1e-12)
    assert sim.total_counts == pytest.approx(2.5e6, rel=1e-12)
    assert sim.seed is None and sim.projections.metadata["noise"] == "none"


def test_poisson_noise_is_seeded(mcat_states, geometry):
    a = simulate(mcat_states[:1], geometry, counts_heart=1e5, seed=7)
    b = simulate(mcat_states[:1], geometry, counts_heart=1e5, seed=7)
    c = simulate(mcat_states[:1], geometry, counts_heart=1e5, seed=8)
    np.testing.assert_array_equal(a.projections.photopeak, b.projections.photopeak)
    assert not np.array_equal(a.projections.photopeak, c.projections.photopeak)
    counts = a.projections.photopeak
    assert np.array_equal(counts, np.round(counts)) and counts.min() >= 0
    lam = a.expected["photopeak"]
    assert abs(counts.sum() - lam.sum()) < 5 * math.sqrt(lam.sum())
    # per-bin variance matches the mean where the counts are high
    hi = lam > 50
    z = (counts[hi] - lam[hi]) / np.sqrt(lam[hi])
    assert abs(z.mean()) < 0.2 and 0.8 < z.std() < 1.2
    assert a.seed == 7 and a.projections.metadata["seed"] == 7
    fresh = simulate(mcat_states[:1], geometry, counts_heart=1e5)
    assert isinstance(fresh.seed, int) and fresh.projections.metadata["seed"] == fresh.seed


def test_alternating_schedule_mixes_the_states_at_every_view(mcat_states, geometry):
    motions = [m for _, m in P.paper_states("mcat")]
    schedule = S.orbit_schedule(motions, geometry, kind="alternating", names=("config1", "config2"))
    np.testing.assert_array_equal(schedule.weights, np.full((geometry.n_views, 2), 0.5))
    log = []
    mixed = S.simulate_acquisition(
        mcat_states,
        geometry,
        projector_for=sum_projector_factory(geometry, log),
        schedule=schedule,
        noise=False,
    )
    assert mixed.scale == 1.0
    singles = [SumProjector(geometry).forward(s.activity.data).astype(np.float64) for s in mcat_states]
    np.testing.assert_allclose(mixed.expected["photopeak"], 0.5 * singles[0] + 0.5 * singles[1], rtol=1e-4, atol=1e-5)
    # one projector per state, built with that state's (moved) μ-map
    assert len(log) == 2
    for proj, st in zip(log, mcat_states, strict=True):
        np.testing.assert_array_equal(proj.mu.data, st.mu_map_cm.data)
    assert not np.array_equal(log[0].mu.data, log[1].mu.data)
    assert mixed.projections.metadata["schedule_states"] == ["config1", "config2"]


def test_periodic_schedule_follows_time_steps_on_two_heads():
    g = S.acquisition_geometry(n_u=N, n_v=N, bin_mm=BIN, n_views=6, arc_deg=102.0, heads=2)
    steps = S.time_steps(g)
    np.testing.assert_array_equal(steps, [0, 1, 2, 3, 4, 5, 0, 1, 2, 3, 4, 5])
    motions = [m for _, m in P.paper_states("anthropomorphic")]
    sched = S.orbit_schedule(motions, g, kind="periodic")
    np.testing.assert_array_equal(sched.weights.argmax(axis=1), steps % 4)
    assert np.all(sched.weights.sum(axis=1) == 1.0) and set(np.unique(sched.weights)) == {0.0, 1.0}
    slow = S.orbit_schedule(motions, g, kind="periodic", period_steps=2)
    np.testing.assert_array_equal(slow.weights.argmax(axis=1), (steps // 2) % 4)
    # each state is projected only at its own views
    states = [S.ObjectState.from_phantom(P.anthropomorphic(size=N, motion=m, supersample=1)) for m in motions]
    log = []
    sim = S.simulate_acquisition(
        states,
        g,
        projector_for=sum_projector_factory(g, log),
        schedule=sched,
        counts_heart=1e5,
        noise=False,
    )
    for s, proj in enumerate(log):
        for call in proj.calls:
            np.testing.assert_array_equal(call, np.flatnonzero(steps % 4 == s))
    for v in range(g.n_views):
        s = steps[v] % 4
        want = SumProjector(g).forward(states[s].activity.data, views=[v])[0] * sim.scale
        np.testing.assert_allclose(sim.expected["photopeak"][v], want, rtol=1e-4, atol=1e-6)
    with pytest.raises(InputError, match="period"):
        S.orbit_schedule(motions, g, kind="periodic", period_steps=0)
    with pytest.raises(InputError, match="unknown schedule"):
        S.orbit_schedule(motions, g, kind="random")  # type: ignore[arg-type]


def test_scatter_windows_follow_the_tew_model(mcat_states, geometry):
    model = S.ScatterModel(upper=S.UPPER_SCATTER_WINDOW, upper_to_lower=0.2)
    sim = simulate(mcat_states[:1], geometry, counts_total=1e6, scatter=model, noise=False)
    names = [w.name for w in sim.projections.geometry.windows]
    assert names == ["photopeak", "scatter_lower", "scatter_upper"]
    e = sim.expected
    primary = sim.scale * SumProjector(geometry).forward(mcat_states[0].activity.data).astype(np.float64)
    scatter = e["photopeak"] - primary
    w_pk, w_lo, w_up = 28.1, 6.0, 6.0
    tew = (e["scatter_lower"] / w_lo + e["scatter_upper"] / w_up) * w_pk / 2.0
    np.testing.assert_allclose(tew, scatter, rtol=1e-3, atol=1e-3 * scatter.max())
    assert 0.8 * 0.3 * primary.sum() < scatter.sum() <= 0.3 * primary.sum() * (1 + 1e-9)
    # dual window: with no upper scatter, k · C_lower with k = w_peak / (2 w_lower) is exact
    dew = simulate(mcat_states[:1], geometry, counts_total=1e6, scatter=S.ScatterModel(), noise=False)
    assert [w.name for w in dew.projections.geometry.windows] == ["photopeak", "scatter_lower"]
    prim = dew.scale * SumProjector(geometry).forward(mcat_states[0].activity.data).astype(np.float64)
    k = w_pk / (2 * w_lo)
    np.testing.assert_allclose(
        k * dew.expected["scatter_lower"],
        dew.expected["photopeak"] - prim,
        rtol=1e-3,
        atol=1e-3 * dew.expected["scatter_lower"].max(),
    )
    # Poisson noise in every window, independently
    noisy = simulate(mcat_states[:1], geometry, counts_total=1e6, scatter=model, seed=3)
    for name, arr in noisy.projections.windows.items():
        assert np.array_equal(arr, np.round(arr)), name
        assert not np.array_equal(arr, noisy.expected[name].astype(np.float32)), name


def test_scatter_kernel_width():
    g = S.acquisition_geometry(n_u=64, n_v=64, bin_mm=4.0, n_views=1, arc_deg=360.0)
    point = np.zeros((1, 64, 64))
    point[0, 32, 32] = 1.0
    out = S.window_expectations(point, g, scatter=S.ScatterModel(fraction=0.3, kernel_fwhm_mm=70.0))
    s = out["photopeak"][0] - point[0]
    u = (np.arange(64) - 32) * 4.0
    sigma = math.sqrt((s.sum(axis=1) * u**2).sum() / s.sum())
    assert sigma * 2 * math.sqrt(2 * math.log(2)) == pytest.approx(70.0, rel=0.02)
    assert s.sum() == pytest.approx(0.3, rel=0.01)


def test_tracker_jitter_statistics():
    rng = np.random.default_rng(11)
    c = np.array([10.0, -20.0, 30.0])
    jit = S.pose_jitter(4000, rotation_sd_deg=0.1, translation_sd_mm=0.1, center_mm=c, rng=rng)
    rot = np.degrees(np.array([j.rotation_vector_rad() for j in jit]))
    trans = np.array([j.translation_mm(c) for j in jit])
    np.testing.assert_allclose(rot.std(axis=0), 0.1, rtol=0.06)
    np.testing.assert_allclose(trans.std(axis=0), 0.1, rtol=0.06)
    assert np.abs(rot.mean(axis=0)).max() < 0.01 and np.abs(trans.mean(axis=0)).max() < 0.01


def test_tracker_motions_relative_to_the_baseline():
    truths = [m for _, m in P.paper_states("anthropomorphic")]
    exact = S.tracker_motions(truths, rotation_sd_deg=0.0, translation_sd_mm=0.0, seed=1)
    for m, t in zip(exact, truths, strict=True):
        assert m.allclose(t @ truths[0].inverse(), atol=1e-9)
    shifted = [t @ RigidMotion.from_translation((5.0, 0.0, 0.0)) for t in truths]
    rel = S.tracker_motions(shifted, rotation_sd_deg=0.0, translation_sd_mm=0.0)
    assert rel[0].allclose(RigidMotion.identity())
    assert rel[2].allclose(shifted[2] @ shifted[0].inverse(), atol=1e-9)
    a = S.tracker_motions(truths, seed=5)
    b = S.tracker_motions(truths, seed=5)
    c = S.tracker_motions(truths, seed=6)
    assert all(x.allclose(y) for x, y in zip(a, b, strict=True))
    assert not a[1].allclose(c[1], atol=1e-6)
    assert a[0].allclose(RigidMotion.identity())
    for m, t in zip(a[1:], truths[1:], strict=True):
        err = t.inverse() @ m
        assert 0 < err.rotation_angle_deg < 1.0
        assert 0 < np.linalg.norm(err.offset_mm) < 5.0
    with pytest.raises(InputError, match=">= 0"):
        S.tracker_motions(truths, rotation_sd_deg=-1.0)


def test_projection_and_schedule_files_round_trip(tmp_path, mcat_states, geometry):
    motions = [m for _, m in P.paper_states("mcat")]
    schedule = S.orbit_schedule(motions, geometry, kind="alternating", names=("config1", "config2"))
    sim = simulate(
        mcat_states,
        geometry,
        schedule=schedule,
        counts_heart=1e5,
        seed=2,
        scatter=S.ScatterModel(upper=S.UPPER_SCATTER_WINDOW),
        metadata={"phantom": "mcat"},
    )
    write_projections(tmp_path / "p.nii.gz", sim.projections)
    back = read_projections(tmp_path / "p.nii.gz")
    assert [w.name for w in back.geometry.windows] == [
        "photopeak",
        "scatter_lower",
        "scatter_upper",
    ]
    assert back.geometry.window("scatter_lower").center_kev == 120.0
    for name in back.windows:
        np.testing.assert_array_equal(back.windows[name], sim.projections.windows[name])
    md = back.metadata
    assert md["phantom"] == "mcat" and md["seed"] == 2 and md["noise"] == "poisson"
    assert md["counts_heart_requested"] == 1e5
    assert md["expected_primary_counts_heart"] == pytest.approx(1e5)
    assert md["scatter"]["fraction"] == 0.3
    write_schedule(tmp_path / "s.json", schedule)
    s2 = read_schedule(tmp_path / "s.json")
    assert s2.names == ("config1", "config2")
    np.testing.assert_array_equal(s2.weights, schedule.weights)
    assert s2.states[1].allclose(P.MCAT_MOTION, atol=1e-9)


def test_simulate_phantom_acquisition(geometry):
    acq = S.simulate_phantom_acquisition(
        "gated",
        P.paper_states("gated"),
        geometry,
        projector_for=sum_projector_factory(geometry),
        cardiac_state="es",
        supersample=1,
        counts_heart=1e5,
        noise=False,
    )
    sim = acq.simulated
    assert sim.heart_counts == pytest.approx(1e5)
    # the gated heart is all heart: every count comes from it
    assert sim.total_counts == pytest.approx(1e5)
    assert acq.schedule.names == ("unmoved", "moved")
    md = sim.projections.metadata
    assert md["phantom"] == "gated" and md["cardiac_state"] == "es" and md["schedule_kind"] == "alternating"
    ref = P.gated(cardiac_state="es", size=N, supersample=1)
    np.testing.assert_allclose(acq.baseline_center_mm, S.center_of_mass_mm(ref.activity))


def test_bad_inputs_are_refused(mcat_states, geometry):
    st = mcat_states[0]
    with pytest.raises(InputError, match="not both"):
        simulate([st], geometry, counts_heart=1.0, counts_total=1.0)
    with pytest.raises(InputError, match="positive"):
        simulate([st], geometry, counts_total=-5.0)
    with pytest.raises(InputError, match="heart"):
        simulate([S.ObjectState(st.activity, st.mu_map_cm)], geometry, counts_heart=1e5)
    with pytest.raises(InputError, match="need a schedule"):
        simulate(mcat_states, geometry)
    wrong = S.orbit_schedule([RigidMotion.identity()] * 3, geometry, kind="alternating")
    with pytest.raises(InputError, match="3 states"):
        simulate(mcat_states, geometry, schedule=wrong)
    small = Volume(np.zeros((8, 8, 8), np.float32), image_affine((8, 8, 8), BIN))
    with pytest.raises(InputError, match="image grid"):
        simulate([S.ObjectState(small, small)], geometry)
    shifted = Volume(st.activity.data, st.activity.affine + _offset(5.0))
    with pytest.raises(InputError, match="not on the acquisition's image grid"):
        simulate([S.ObjectState(shifted, st.mu_map_cm)], geometry)
    neg = st.mu_map_cm.with_data(-st.mu_map_cm.data)
    with pytest.raises(InputError, match="negative"):
        simulate([S.ObjectState(st.activity, neg)], geometry)
    empty = S.ObjectState(st.activity.with_data(np.zeros_like(st.activity.data)), st.mu_map_cm)
    with pytest.raises(InputError, match="zero counts"):
        simulate([empty], geometry, counts_total=1e5)
    with pytest.raises(InputError, match="scatter fraction"):
        S.ScatterModel(fraction=-0.1)
    with pytest.raises(InputError, match="scatter_lower"):
        S.ScatterModel(lower=S.UPPER_SCATTER_WINDOW)


def _offset(mm):
    a = np.zeros((4, 4))
    a[0, 3] = mm
    return a


def test_geometry_from_image_grid_and_orbit_clearance():
    ph = P.mcat(size=N, supersample=1)
    g = S.acquisition_geometry(**S.image_detector(ph.activity), n_views=34, arc_deg=102.0, heads=2, radius_mm=260.0)
    assert (g.n_u, g.n_v, g.bin_mm, g.n_views) == (N, N, BIN, 68)
    assert g.head == (0,) * 34 + (1,) * 34
    np.testing.assert_allclose(g.image_affine(), ph.activity.affine)
    S.check_orbit_clearance([ph.activity, ph.mu_map_cm], g)
    tight = S.acquisition_geometry(**S.image_detector(ph.activity), n_views=4, arc_deg=360.0, radius_mm=120.0)
    with pytest.raises(InputError, match="radius of rotation above"):
        S.check_orbit_clearance([ph.mu_map_cm], tight)
    oblique = Volume(ph.activity.data, RigidMotion.from_euler((0, 0, 10)).matrix @ ph.activity.affine)
    with pytest.raises(InputError, match="axis-aligned"):
        S.image_detector(oblique)
    slab = Volume(np.zeros((N, N // 2, N), np.float32), image_affine((N, N // 2, N), BIN))
    with pytest.raises(InputError, match="n×n×m"):
        S.image_detector(slab)


def test_the_heart_is_projected_apart_only_for_counts_in_the_heart(mcat_states, geometry):
    for kw, calls, heart in (({"counts_heart": 1e5}, 2, True), ({"counts_total": 1e5}, 1, False)):
        log = []
        sim = S.simulate_acquisition(
            mcat_states[:1],
            geometry,
            projector_for=sum_projector_factory(geometry, log),
            noise=False,
            **kw,
        )
        assert len(log) == 1 and len(log[0].calls) == calls
        assert (sim.heart_counts is not None) == heart
