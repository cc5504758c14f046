"""Analytic phantoms: exact motion, partial volumes, μ values, volumes, the gated ED/ES model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage as ndi

from gcomreg.errors import InputError
from gcomreg.geometry import image_affine
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample_volume
from gcomreg.simulate import phantoms as P
from gcomreg.simulate.acquisition import center_of_mass_mm
from gcomreg.volume import grid_points_mm

#: An oblique motion that touches every axis (not a multiple of a voxel).
OBLIQUE = RigidMotion.from_euler((4.0, -7.0, 9.0), translation_mm=(11.0, -6.5, 8.3), center_mm=(5.0, 10.0, -3.0))


@pytest.fixture(scope="module")
def mcat40():
    return P.mcat(size=40)


@pytest.mark.parametrize("name", P.PHANTOM_NAMES)
@pytest.mark.parametrize("which", ["paper", "oblique"])
def test_centre_of_mass_moves_exactly_as_the_motion_says(name, which):
    motion = P.paper_states(name)[1][1] if which == "paper" else OBLIQUE
    ref = P.make_phantom(name, size=40)
    moved = P.make_phantom(name, size=40, motion=motion)
    voxel = 10.0
    err = motion.apply(center_of_mass_mm(ref.activity)) - center_of_mass_mm(moved.activity)
    # 3 sub-samples per axis: the residual is the partial-volume quantisation at the edges
    assert np.abs(err).max() < 0.05 * voxel, err
    assert moved.activity.data.sum() == pytest.approx(ref.activity.data.sum(), rel=0.01)


def test_translation_direction_follows_the_convention():
    """Reference point x is at M·x in the moved phantom: +20 mm in x moves the object to +x."""
    ref = P.gated(size=40)
    moved = P.gated(size=40, motion=RigidMotion.from_translation((20.0, 0.0, 0.0)))
    shift = center_of_mass_mm(moved.activity) - center_of_mass_mm(ref.activity)
    assert shift == pytest.approx([20.0, 0.0, 0.0], abs=0.3)


def test_moved_phantom_equals_reference_resampled_away_from_edges(mcat40):
    ref = mcat40
    moved = P.mcat(size=40, motion=OBLIQUE)
    a = ref.activity.affine
    # moved(y) = ref(M⁻¹ y): resample the reference with the inverse motion
    for field in ("activity", "mu_map_cm"):
        want = resample_volume(
            getattr(ref, field).data,
            moving_affine=a,
            reference_shape=ref.activity.shape,
            reference_affine=a,
            motion=OBLIQUE.inverse(),
            interp="linear",
        )
        got = getattr(moved, field).data
        lab = moved.labels.data
        interior = ndi.maximum_filter(lab, 5) == ndi.minimum_filter(lab, 5)  # ≥ 2 voxels from any edge
        assert interior.sum() > 0.3 * lab.size
        np.testing.assert_allclose(got[interior], want[interior], atol=1e-6)
        # everywhere else the two differ only by the interpolation blur of the edges
        assert np.abs(got - want).mean() < 0.05 * got.max()


def test_adaptive_supersampling_equals_full_supersampling():
    model = P.mcat_model()
    fast = P.evaluate(model, size=40, motion=OBLIQUE, supersample=2)
    full = P.evaluate(model, size=40, motion=OBLIQUE, supersample=2, adaptive=False, chunk_points=50_000)
    np.testing.assert_array_equal(fast.occupancy, full.occupancy)
    np.testing.assert_array_equal(fast.activity.data, full.activity.data)


def test_partial_volume_fractions_sum_to_one_and_grade_edges(mcat40):
    ph = mcat40
    k3 = ph.supersample**3
    inside = ph.occupancy.sum(axis=0)
    assert inside.max() <= k3
    air = k3 - inside
    total = inside + air
    assert np.all(total == k3)
    lv = ph.fraction("lv_wall")
    assert np.any((lv > 0) & (lv < 1)), "edges of the LV wall are partial volumes"
    assert set(np.unique(np.round(lv * k3)).astype(int)) <= set(range(k3 + 1))


@pytest.mark.parametrize("name", P.PHANTOM_NAMES)
def test_mu_and_activity_per_compartment(name):
    ph = P.make_phantom(name, size=48, voxel_mm=4.0, motion=OBLIQUE)  # fine enough for the 6 mm RV wall
    expected_mu = {"body": 0.15, "lung": 0.05, "bone": 0.25, "liver": 0.15, "heart": 0.15}
    for c in ph.compartments:
        full = ph.fraction(c.name) == 1.0
        assert full.sum() > 0, c.name
        assert c.mu_cm == expected_mu[c.organ]
        np.testing.assert_allclose(ph.mu_map_cm.data[full], c.mu_cm, rtol=1e-6)
        np.testing.assert_allclose(ph.activity.data[full], c.activity, rtol=1e-6)
        assert np.all(ph.labels.data[full] == P.LABELS[c.name])
    outside = ph.labels.data == 0
    assert outside.sum() > 0
    assert np.all(ph.mu_map_cm.data[ph.occupancy.sum(axis=0) == 0] == 0)
    assert np.all(ph.activity.data[ph.occupancy.sum(axis=0) == 0] == 0)


def test_mcat_sources_are_in_heart_and_liver_only(mcat40):
    ph = mcat40
    sources = {c.name for c in ph.compartments if c.activity > 0}
    assert sources == {"lv_wall", "rv_wall", "liver"}
    hot = ph.activity.data > 0
    assert np.all(ph.mask("lv_wall", "rv_wall", "liver", min_fraction=1e-9)[hot])
    heart = ph.activity_of(organs=("heart",)).data
    liver = ph.activity_of(organs=("liver",)).data
    np.testing.assert_allclose(heart + liver, ph.activity.data, rtol=1e-5, atol=1e-7)


def test_lv_long_axis_points_anterior_left_inferior():
    w = np.asarray(P.HEART_AXES[2])
    assert w[0] < 0 and w[1] > 0 and w[2] < 0  # RAS+: left is −x, anterior +y, inferior −z
    assert np.degrees(np.arcsin(-w[2])) == pytest.approx(30.0)
    axes = np.asarray(P.HEART_AXES)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)


def test_grid_is_the_reconstruction_grid():
    ph = P.anthropomorphic(size=32)
    assert ph.activity.shape == (32, 32, 32)
    np.testing.assert_allclose(ph.activity.affine, image_affine((32, 32, 32), 12.5))
    for v in (ph.mu_map_cm, ph.labels):
        np.testing.assert_array_equal(v.affine, ph.activity.affine)
    assert P.mcat(size=(24, 24, 16), voxel_mm=15.0).activity.shape == (24, 24, 16)


def test_torso_fits_a_400_mm_field_of_view_in_every_paper_pose():
    for name in P.PHANTOM_NAMES:
        for _, m in P.paper_states(name):
            ph = P.make_phantom(name, size=32, motion=m, supersample=1)
            src = ph.activity.data > 0
            assert not src[[0, -1]].any() and not src[:, [0, -1]].any() and not src[:, :, [0, -1]].any()


def test_volumes_match_the_analytic_solids():
    vols = P.compartment_volumes_ml(P.mcat_model())
    lv = P.LV_OUTER_MM, P.LV_INNER_MM
    half_shell = 2.0 / 3.0 * math.pi * (lv[0][0] * lv[0][1] * lv[0][2] - lv[1][0] * lv[1][1] * lv[1][2]) / 1000
    assert vols["lv_wall"] == pytest.approx(half_shell, rel=0.005)
    assert vols["lv_cavity"] == pytest.approx(P.Ellipsoid((0, 0, 0), lv[1], min_w_mm=0.0).volume_ml(), rel=0.005)
    model = P.anthropomorphic_model()
    avols = P.compartment_volumes_ml(model)
    comp = {c.name: c for c in model.compartments}
    wall = comp["lv_wall"].shape.volume_ml() - comp["lv_cavity"].shape.volume_ml()
    assert wall == pytest.approx(110.48, abs=0.01)
    assert avols["lv_wall"] == pytest.approx(wall, rel=0.005)
    assert avols["liver"] == pytest.approx(comp["liver"].shape.volume_ml(), rel=0.005)  # nothing paints over it
    assert avols["spine"] == pytest.approx(comp["spine"].shape.volume_ml(), rel=0.01)  # a thin upright cylinder
    # painted volumes add up to the body outline
    assert sum(avols.values()) == pytest.approx(comp["body"].shape.volume_ml(), rel=0.002)


def test_anthropomorphic_concentrations_follow_the_paper_activities():
    model = P.anthropomorphic_model()
    vols = P.compartment_volumes_ml(model)
    conc = {c.name: c.activity for c in model.compartments}
    assert conc["lv_wall"] == pytest.approx(1.0 * 37.0 / vols["lv_wall"])
    assert conc["liver"] == pytest.approx(10.2 * 37.0 / vols["liver"])
    assert conc["body"] == pytest.approx(6.3 * 37.0 / vols["body"])
    assert conc["lv_cavity"] == conc["lung_left"] == conc["spine"] == 0.0
    # The paper calls this "approximately 1.0, 0.1, 1.0" for heart, liver, body; with these
    # volumes it is about 1 : 0.9 : 0.09 (the liver and body figures look swapped).
    assert 0.85 < conc["liver"] / conc["lv_wall"] < 0.95
    assert 0.08 < conc["body"] / conc["lv_wall"] < 0.11
    # the images hold the paper's activities (MBq): concentration × volume
    ph = P.evaluate(model, size=64)
    ml = ph.activity.voxel_volume_ml
    for organ, mci in (("heart", 1.0), ("liver", 10.2), ("body", 6.3)):
        assert ph.activity_of(organs=(organ,)).data.sum() * ml == pytest.approx(mci * 37.0, rel=0.01)
    assert ph.activity_unit == "MBq/mL"


def test_anthropomorphic_activity_override():
    model = P.anthropomorphic_model(activity_mci={"heart": 2.0})
    base = P.anthropomorphic_model()
    get = {c.name: c.activity for c in model.compartments}
    ref = {c.name: c.activity for c in base.compartments}
    assert get["lv_wall"] == pytest.approx(2 * ref["lv_wall"])
    assert get["liver"] == ref["liver"]
    with pytest.raises(InputError, match="heart, liver and body"):
        P.anthropomorphic_model(activity_mci={"spleen": 1.0})


def _along_long_axis(model, w_mm):
    base = np.asarray(P.LV_BASE_CENTER_MM)
    pts = base[:, None] + np.asarray(P.HEART_AXES[2])[:, None] * w_mm[None, :]
    idx = model.index_at(pts)
    names = ["air"] + [c.name for c in model.compartments]
    return np.array([names[i] for i in idx])


def test_gated_end_systole_shortens_the_lv_and_thickens_its_wall():
    w = np.arange(0.0, 100.0, 0.05)
    ed, es = P.gated_model("ed"), P.gated_model("es")
    lab_ed, lab_es = _along_long_axis(ed, w), _along_long_axis(es, w)
    length_ed = w[lab_ed == "lv_wall"].max()
    length_es = w[lab_es == "lv_wall"].max()
    apex_ed = (lab_ed == "lv_wall").sum() * 0.05
    apex_es = (lab_es == "lv_wall").sum() * 0.05
    assert length_ed == pytest.approx(80.0, abs=0.1)
    assert length_es == pytest.approx(80.0 * (1 - P.ES_SHORTENING), abs=0.1)
    assert apex_ed == pytest.approx(10.0, abs=0.1)
    assert apex_es == pytest.approx(10.0 * P.ES_THICKENING, abs=0.1)
    v_ed, v_es = P.compartment_volumes_ml(ed), P.compartment_volumes_ml(es)
    assert v_es["lv_wall"] == pytest.approx(v_ed["lv_wall"], rel=0.005)  # myocardium conserved
    assert v_es["rv_wall"] == pytest.approx(v_ed["rv_wall"], rel=0.05)  # approximately (clipped by the LV)
    ejection = 1 - v_es["lv_cavity"] / v_ed["lv_cavity"]
    assert 0.5 < ejection < 0.7


def test_gated_ed_to_es_is_not_rigid():
    """A rigid motion keeps the inertia eigenvalues; ED → ES changes them."""

    def eig(ph):
        p = grid_points_mm(ph.activity)
        w = ph.activity.data.reshape(-1).astype(float)
        c = (p * w[:, None]).sum(0) / w.sum()
        d = p - c
        return np.sort(np.linalg.eigvalsh((d * w[:, None]).T @ d / w.sum()))

    ed, es = P.gated(size=64), P.gated(size=64, cardiac_state="es")
    ed_moved = P.gated(size=64, motion=OBLIQUE)
    np.testing.assert_allclose(eig(ed_moved), eig(ed), rtol=0.01)
    assert np.abs(eig(es) / eig(ed) - 1).max() > 0.05
    assert es.activity.data.sum() == pytest.approx(ed.activity.data.sum(), rel=0.02)
    assert es.cardiac_state == "es" and ed.cardiac_state == "ed"


def test_gated_motion_moves_the_heart_centre_by_the_paper_translation():
    c = np.asarray(P.heart_center_mm())
    assert P.GATED_MOTION.apply(c) - c == pytest.approx([25.0, 30.0, 20.0])
    assert P.GATED_MOTION.euler_deg() == pytest.approx([0.0, 15.0, 0.0])
    es = P.gated(size=40, cardiac_state="es")
    es_moved = P.gated(size=40, cardiac_state="es", motion=P.GATED_MOTION)
    err = P.GATED_MOTION.apply(center_of_mass_mm(es.activity)) - center_of_mass_mm(es_moved.activity)
    assert np.abs(err).max() < 0.5


def test_paper_states():
    mcat = P.paper_states("mcat")
    assert [n for n, _ in mcat] == ["config1", "config2"]
    assert mcat[0][1].allclose(RigidMotion.identity())
    assert mcat[1][1].euler_deg() == pytest.approx([0.0, 15.0, 0.0])
    anth = P.paper_states("anthropomorphic")
    assert len(anth) == 4 and anth[0][1].allclose(RigidMotion.identity())
    for _, m in anth[1:]:
        assert 10.0 < np.linalg.norm(m.translation_mm()) < 50.0
    assert P.PAPER_ORBITS["anthropomorphic"] == {"n_views": 34, "arc_deg": 102.0, "heads": 2, "start_deg": 213.0}


def test_label_table_and_masks(mcat40):
    table = mcat40.label_table()
    assert table[0] == {
        "value": 0,
        "name": "air",
        "organ": "air",
        "concentration": 0.0,
        "mu_cm": 0.0,
    }
    names = {row["name"] for row in table}
    assert names == set(P.LABELS)
    lv = mcat40.mask("lv_wall")
    assert np.array_equal(lv, mcat40.fraction("lv_wall") >= 0.5)
    assert mcat40.mask("lv_wall", "lv_cavity").sum() > lv.sum()


def test_bad_requests_are_refused():
    with pytest.raises(InputError, match="unknown phantom"):
        P.make_phantom("xcat")
    with pytest.raises(InputError, match="gated phantom only"):
        P.make_phantom("mcat", cardiac_state="es")
    with pytest.raises(InputError, match="supersample"):
        P.mcat(size=16, supersample=0)
    with pytest.raises(InputError, match="voxel size"):
        P.mcat(size=16, voxel_mm=-1.0)
    with pytest.raises(InputError, match="grid size"):
        P.mcat(size=(16, 16))
    with pytest.raises(InputError, match=">= 0"):
        P.mcat_model(activity={"liver": -1.0})
    with pytest.raises(InputError, match="no compartment"):
        P.gated_model("ed", activity={"liver": 1.0})
    with pytest.raises(InputError, match="cavity"):
        P.gated_model("es", shortening=0.3, thickening=3.0)
    with pytest.raises(InputError, match="no compartment"):
        P.mcat(size=16).fraction("spleen")
