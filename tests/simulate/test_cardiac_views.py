"""Issue 16: cardiac standard views (SA, VLA, HLA) in the guideline orientation, the LV found in a
torso (not the liver), and figure scaling (shared / each / total) with letters and colour bars."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread
from scipy import ndimage as ndi

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.io.images import write_image
from gcomreg.motion import RigidMotion
from gcomreg.report.cardiac import cardiac_views, find_lv_geometry, find_lv_region, lv_center_mm
from gcomreg.report.figures import (
    PLANE_LETTERS,
    cardiac_figure,
    display_scaling,
    grid_figure,
    heart_point_mm,
    slices_figure,
)
from gcomreg.report.polar import find_lv
from gcomreg.simulate import phantoms
from tests.helpers.phantoms import lv_shell

HEART_AXIS = np.asarray(phantoms.HEART_AXES[2])
HEART_CENTER = np.asarray(phantoms.heart_center_mm())
ROT30 = RigidMotion.from_euler((30.0, 0.0, 0.0), center_mm=tuple(HEART_CENTER))  # 30° about x through the heart


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


@pytest.fixture(scope="module", params=["mcat", "mcat rotated 30°"])
def mcat_lv(request):
    """The MCAT torso at 48³ (5 mm voxels), blurred like a reconstruction, and its LV wall mask."""
    motion = RigidMotion.identity() if request.param == "mcat" else ROT30
    ph = phantoms.mcat(size=48, voxel_mm=5.0, motion=motion, supersample=2)
    vol = ph.activity.with_data(ndi.gaussian_filter(ph.activity.data, 1.2))
    return request.param, vol, ph.mask("lv_wall"), motion


def _views(vol, mask):
    g = find_lv_geometry(vol, mask=mask)
    return g, cardiac_views(vol, g, n_short_axis=7, n_long_axis=5)


def test_the_lv_frame_follows_the_phantom_and_its_rotation(mcat_lv):
    _, vol, mask, motion = mcat_lv
    g, _ = _views(vol, mask)
    true_axis = motion.matrix[:3, :3] @ HEART_AXIS
    assert _angle_deg(g.apex_dir, true_axis) < 4.0
    # The phantom's centre is midway between base and *outer* apex, ours midway to the apex
    # mid-wall (2.5 mm nearer the base); the rest is the 5 mm voxels.
    assert np.linalg.norm(lv_center_mm(g) - motion.apply(HEART_CENTER[None])[0]) < 8.0


def test_short_axis_runs_from_the_apex_to_the_base(mcat_lv):
    _, vol, mask, _ = mcat_lv
    _, v = _views(vol, mask)
    sa = v["short_axis"]
    assert np.all(np.diff(sa.offsets_mm) < 0)  # along the apex direction, decreasing: apex first
    c = sa.slices.shape[1] // 2
    centre = sa.slices[:, c - 1 : c + 2, c - 1 : c + 2].mean(axis=(1, 2))
    peak = sa.slices.max(axis=(1, 2))
    # The first slice cuts the apical wall (counts at the centre); mid and basal slices the
    # cavity (a ring with a cold centre).
    assert centre[0] > 0.6 * peak[0]
    assert np.all(centre[3:6] < 0.35 * peak[3:6])


def test_long_axis_views_put_the_apex_right_vla_and_top_hla(mcat_lv):
    _, vol, mask, _ = mcat_lv
    _, v = _views(vol, mask)
    vla = v["vertical_long_axis"].slices[2]  # middle slice: through the long axis
    hla = v["horizontal_long_axis"].slices[2]
    n = vla.shape[0]
    c = n // 2
    row = vla[c - 1 : c + 2].mean(axis=0)  # along the long axis, base (left) to apex (right)
    col = hla[:, c - 1 : c + 2].mean(axis=1)  # along the long axis, apex (top) to base (bottom)
    assert int(np.argmax(row)) > c and row[int(np.argmax(row))] > 0.5 * vla.max()
    assert row[: c // 2].max() < 0.3 * row.max()  # the open base: no wall crossed on the axis
    assert int(np.argmax(col)) < c and col[int(np.argmax(col))] > 0.5 * hla.max()
    assert col[c + c // 2 :].max() < 0.3 * col.max()


@pytest.mark.parametrize(
    ("defect", "view", "cold_side"),
    [
        ((60, 120, 0.2, 0.9, 0.3), "short_axis", "top"),  # anterior wall: at the top of SA
        ((60, 120, 0.2, 0.9, 0.3), "vertical_long_axis", "top"),
        ((150, 210, 0.2, 0.9, 0.3), "short_axis", "left"),  # septal wall: left of SA
        ((150, 210, 0.2, 0.9, 0.3), "horizontal_long_axis", "left"),
    ],
)
def test_walls_are_where_the_guideline_puts_them(defect, view, cold_side):
    vol, mask = lv_shell((40, 40, 40), voxel_mm=5.0, defect=defect, supersample=2)
    g = find_lv(vol, mask=mask)
    v = cardiac_views(vol, g)[view]
    mid = v.slices[len(v.slices) // 2] if view != "short_axis" else v.slices[3]
    h, w = mid.shape[0] // 2, mid.shape[0] // 12  # narrow bands from the centre to each edge
    band = slice(h - w, h + w + 1)
    bands = {"top": mid[:h, band], "bottom": mid[h + 1 :, band], "left": mid[band, :h], "right": mid[band, h + 1 :]}
    other = {"top": "bottom", "left": "right"}[cold_side]
    assert bands[cold_side].max() < 0.8 * bands[other].max()  # the wall's peak count in that band


def test_the_lv_is_found_in_a_torso_not_the_liver():
    # The smoothed liver peaks above the thin LV wall: find_lv's own default takes the liver.
    ph = phantoms.mcat(size=48, voxel_mm=5.0, supersample=2)
    vol = ph.activity.with_data(ndi.gaussian_filter(ph.activity.data, 1.5))
    liver = ph.mask("liver")
    assert np.linalg.norm(lv_center_mm(find_lv(vol)) - HEART_CENTER) > 60.0  # the old default: the liver
    region = find_lv_region(vol)
    assert not (region & liver).any()
    g = find_lv_geometry(vol)
    assert np.linalg.norm(lv_center_mm(g) - HEART_CENTER) < 15.0
    assert _angle_deg(g.apex_dir, HEART_AXIS) < 15.0  # without a mask the axis is rougher
    np.testing.assert_allclose(heart_point_mm(vol), lv_center_mm(g))
    with pytest.raises(InputError, match="hollow"):
        find_lv_region(ph.activity.with_data(ndi.gaussian_filter(liver.astype(np.float32), 1.0)))


# ------------------------------------------------------------------------------ scaling and labels
def _panels(fig):
    return [ax.images[0].get_array() for ax in fig.axes if ax.images and ax.get_label() != "<colorbar>"]


@pytest.fixture(scope="module")
def three_totals():
    vol, mask = lv_shell((32, 32, 32), voxel_mm=5.0, supersample=1, blur_vox=1.0)
    return [vol, vol.with_data(2.0 * vol.data), vol.with_data(0.5 * vol.data)], mask


@pytest.mark.slow
def test_scale_total_gives_panels_with_equal_sums(three_totals):
    vols, mask = three_totals
    s = display_scaling(vols, scale="total")
    sums = [f * float(v.data.sum(dtype=np.float64)) for f, v in zip(s.factors, vols, strict=True)]
    np.testing.assert_allclose(sums, sums[0], rtol=1e-6)
    # slices_figure: rows of panels, the three images side by side in each row.
    ortho = [
        float(np.sum(p, dtype=np.float64))
        for p in _panels(slices_figure(vols, ["a", "b", "c"], scale="total", plane="orthogonal"))
    ]
    rows = np.asarray(ortho).reshape(3, 3)
    np.testing.assert_allclose(rows, np.broadcast_to(rows[:, :1], rows.shape), rtol=1e-5)
    # cardiac_figure: per view, one row of slices per image (7 short-axis, 5 + 5 long-axis slices).
    card = [
        float(np.sum(p, dtype=np.float64))
        for p in _panels(cardiac_figure(vols, ["a", "b", "c"], lv_mask=mask, scale="total"))
    ]
    assert len(card) == 3 * (7 + 5 + 5)
    start = 0
    for n_sl in (7, 5, 5):
        g = np.asarray(card[start : start + 3 * n_sl]).reshape(3, n_sl)
        np.testing.assert_allclose(g, np.broadcast_to(g[0], g.shape), rtol=1e-5)
        assert g[0].min() > 0
        start += 3 * n_sl
    assert "total" in s.note


def test_auto_scale_is_total_when_totals_differ_and_shared_when_not(three_totals):
    vols, _ = three_totals
    assert display_scaling(vols, scale="auto").mode == "total"
    same = [vols[0], vols[0].with_data(vols[0].data * 1.05)]
    auto = display_scaling(same, scale="auto")
    assert auto.mode == "shared" and "chosen" in auto.note
    each = slices_figure(vols, ["a", "b", "c"], scale="each")
    assert [round(float(np.max(p)), 3) for p in _panels(each)] == [100.0] * 3
    with pytest.raises(InputError):
        display_scaling(vols, scale="bogus")


def _texts(ax):
    return {t.get_text() for t in ax.texts}


@pytest.mark.slow
def test_every_slice_panel_has_orientation_letters_and_a_colour_bar(three_totals):
    vols, mask = three_totals
    fig = slices_figure(vols, ["a", "b", "c"], plane="orthogonal")
    image_axes = [ax for ax in fig.axes if ax.images and ax.get_label() != "<colorbar>"]
    planes = ["transaxial"] * 3 + ["coronal"] * 3 + ["sagittal"] * 3
    for ax, pl in zip(image_axes, planes, strict=True):
        assert set(PLANE_LETTERS[pl]) <= _texts(ax)
    assert any(ax.get_label() == "<colorbar>" for ax in fig.axes)
    card = cardiac_figure(vols[:1], ["a"], lv_mask=mask)
    for ax in [a for a in card.axes if a.images and a.get_label() != "<colorbar>"]:
        assert {"ANT", "INF", "SEPT", "LAT"} <= _texts(ax) or {"APEX", "BASE"} <= _texts(ax)
    assert sum(ax.get_label() == "<colorbar>" for ax in card.axes) == 1
    grid = grid_figure([vols[:2], vols[1:]], row_titles=["r1", "r2"], col_titles=["c1", "c2"], lv_mask=mask)
    assert sum(ax.get_label() == "<colorbar>" for ax in grid.axes) == 2  # one per column
    for ax in [a for a in grid.axes if a.images and a.get_label() != "<colorbar>"]:
        assert set(PLANE_LETTERS["transaxial"]) <= _texts(ax)


# ------------------------------------------------------------------------------ the command
def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_compare_slices_cardiac_and_at_heart(tmp_path, capsys, three_totals):
    vols, mask = three_totals
    write_image(tmp_path / "a.nii.gz", vols[0])
    write_image(tmp_path / "b.nii.gz", vols[1])
    write_image(tmp_path / "m.nii.gz", vols[0].with_data(mask.astype(np.float32)))
    code, _, err = run(
        [
            "compare",
            "slices",
            tmp_path / "a.nii.gz",
            tmp_path / "b.nii.gz",
            "-o",
            tmp_path / "c.png",
            "--cardiac",
            "--lv-mask",
            tmp_path / "m.nii.gz",
            "--scale",
            "total",
            "--sa-slices",
            "4",
        ],
        capsys,
    )
    assert code == 0, err
    assert imread(tmp_path / "c.png").shape[0] > 300
    for at in (["--at", "heart"], ["--at=heart"], ["--at", "-3.5", "2", "1"]):
        code, _, err = run(
            ["compare", "slices", tmp_path / "a.nii.gz", "-o", tmp_path / "h.png", *at, "--plane", "orthogonal"], capsys
        )
        assert code == 0, err
    for bad, msg in (
        (["--at", "1", "2"], "requires 3"),
        (["--lv-label", "lv_wall"], "--lv-mask"),
        (["--cardiac", "--at", "1", "2", "3"], "does not apply"),
    ):
        code, _, err = run(["compare", "slices", tmp_path / "a.nii.gz", "-o", tmp_path / "x.png", *bad], capsys)
        assert code != 0 and err.startswith("Error:") and msg in err
        assert not (tmp_path / "x.png").exists()


def test_figures_take_the_slice_point_as_an_array_or_heart(three_totals):
    # Regression: the study reports pass a numpy point; comparing it with 'heart' was ambiguous.
    vols, mask = three_totals
    at = np.asarray(heart_point_mm(vols[0], lv_mask=mask))
    for a in (at, "heart", None):
        grid_figure([vols[:2]], row_titles=["r"], col_titles=["a", "b"], at_mm=a, lv_mask=mask)
        slices_figure(vols[:2], ["a", "b"], at_mm=a, lv_mask=mask)
    with pytest.raises(InputError):
        slices_figure(vols[:1], ["a"], at_mm="liver")
