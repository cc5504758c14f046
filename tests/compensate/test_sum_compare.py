"""Issue 5: compensated sums, figures of merit, polar maps, figures, and their commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.image import imread

from gcomreg.cli.main import main
from gcomreg.compensate.summation import sum_frames
from gcomreg.errors import InputError
from gcomreg.io.motionfile import MotionRecord, MotionSet, match_motions, write_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.metrics import motion_error, relative_rmsd, rmsd
from gcomreg.motion import RigidMotion
from gcomreg.report.figures import polar_figure, slices_figure, to_ras
from gcomreg.report.polar import find_lv, polar_map, segment_of
from gcomreg.report.tables import ResultTable
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine, lv_shell


# ---------------------------------------------------------------- sums
@pytest.mark.parametrize("interp", ["gaussian", "linear", "cubic"])
def test_compensated_sum_restores_the_reference(true_motion, smooth_pair, interp):
    ref, mov = smooth_pair
    comp = sum_frames([ref, mov], [RigidMotion.identity(), true_motion], interp=interp)
    plain = sum_frames([ref, mov], None)
    target = 2.0 * ref.data
    r_comp, r_plain = rmsd(comp.image.data, target), rmsd(plain.image.data, target)
    assert r_plain >= 5.0 * r_comp, (r_plain, r_comp)
    # Counts are kept when the object stays inside the field of view.
    assert abs(comp.count_change) < 0.005
    assert comp.compensated and not plain.compensated


def test_sum_refuses_frames_on_other_grids(smooth_pair):
    ref, mov = smooth_pair
    other = Volume(mov.data, grid_affine(mov.shape, 4.0, oblique_deg=(0, 0, 5)))
    with pytest.raises(InputError, match="different grids"):
        sum_frames([ref, other], None)
    with pytest.raises(InputError, match="2 frames but 1 motions"):
        sum_frames([ref, mov], [RigidMotion.identity()])


def test_match_motions_by_name_reference_and_order(tmp_path):
    a, b = RigidMotion.from_translation((1, 0, 0)), RigidMotion.from_translation((0, 2, 0))
    ms = MotionSet(
        frames=[MotionRecord(motion=a, moving="x/m1.nii.gz"), MotionRecord(motion=b, moving="x/m2.nii.gz", index=1)],
        reference="x/ref.nii.gz",
    )
    got = match_motions(["x/ref.nii.gz", "x/m2.nii.gz", "x/m1.nii.gz"], ms)
    assert got[0].allclose(RigidMotion.identity()) and got[1].allclose(b) and got[2].allclose(a)
    assert [m.allclose(n) for m, n in zip(match_motions(["p", "q"], ms), [a, b], strict=True)] == [True, True]
    with pytest.raises(Exception, match="no frame for"):
        match_motions(["x/ref.nii.gz", "x/m1.nii.gz", "x/m3.nii.gz"], ms)
    # Unnamed: one frame fewer than images means the first image is the reference.
    three = match_motions(["p", "q", "r"], ms)
    assert three[0].allclose(RigidMotion.identity()) and three[1].allclose(a) and three[2].allclose(b)
    with pytest.raises(Exception, match="no frame for"):
        match_motions(["p", "q", "r", "s"], ms)  # two fewer: refused


# ---------------------------------------------------------------- metrics, by hand
def test_rmsd_and_relative_rmsd_small_case():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    b = np.array([1.0, 0.0, 3.0, 8.0])
    # differences 0, 2, 0, -4 -> mean square 20/4 = 5
    assert rmsd(b, a) == pytest.approx(np.sqrt(5.0))
    assert relative_rmsd(np.sqrt(5.0), a) == pytest.approx(np.sqrt(5.0) / 2.5)


def test_motion_error_small_case():
    pts = np.array([[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0]])
    truth = RigidMotion.from_translation((1.0, 0.0, 0.0))
    est = RigidMotion.from_euler((0.0, 0.0, 90.0), translation_mm=(1.0, 0.0, 0.0))
    e = motion_error(est, truth, points_mm=pts, center_mm=(0, 0, 0))
    assert e.rotation_error_deg == pytest.approx(90.0)
    assert e.translation_error_mm == pytest.approx(0.0, abs=1e-12)
    # (10,0,0) -> (1,10,0) instead of (11,0,0): distance sqrt(200); the same for the other point.
    assert e.mean_displacement_error_mm == pytest.approx(np.sqrt(200.0))
    assert e.rotation_deg[2] == pytest.approx(90.0)


def test_result_table_formats():
    t = ResultTable(title="T", columns=("a", "b (mm)"), rows=(("x", 1.5), ("y", float("nan"))))
    assert "| a | b (mm) |" in t.to_markdown()
    assert t.to_csv().splitlines() == ["a,b (mm)", "x,1.5", "y,nan"]
    assert json.loads(t.to_json())["rows"][1] == ["y", None]


# ---------------------------------------------------------------- polar maps
def test_segment_numbering():
    n_rings, cap = 8 + 24, 8
    assert segment_of(0, 10.0, n_rings=n_rings, cap_rings=cap) == 17
    apical, mid, basal = cap + 1, cap + 12, n_rings - 1
    assert segment_of(basal, 90.0, n_rings=n_rings, cap_rings=cap) == 1  # basal anterior at the top
    assert segment_of(basal, 150.0, n_rings=n_rings, cap_rings=cap) == 2  # anteroseptal
    assert segment_of(mid, 270.0, n_rings=n_rings, cap_rings=cap) == 10  # mid inferior
    assert segment_of(mid, 30.0, n_rings=n_rings, cap_rings=cap) == 12  # mid anterolateral
    assert segment_of(apical, 180.0, n_rings=n_rings, cap_rings=cap) == 14  # apical septal
    assert segment_of(apical, 0.0, n_rings=n_rings, cap_rings=cap) == 16  # apical lateral


def test_lv_axis_found_from_the_image():
    apex = np.array([-0.5, 0.55, -0.67])
    vol, _ = lv_shell(apex_dir=apex)
    g = find_lv(vol)
    assert g.apex_dir @ (apex / np.linalg.norm(apex)) > 0.99
    assert abs(g.anterior @ g.apex_dir) < 1e-9 and abs(g.septal @ g.apex_dir) < 1e-9


@pytest.mark.slow
def test_uniform_lv_gives_a_uniform_polar_map():
    vol, _ = lv_shell()
    means = np.array(list(polar_map(vol).segment_means().values()))
    assert np.all(np.abs(means / means.mean() - 1.0) < 0.05), means / means.mean()


@pytest.mark.parametrize(("psi", "segment"), [((250.0, 290.0), 10), ((60.0, 120.0), 7)])
@pytest.mark.slow
def test_defect_shows_in_its_segment(psi, segment):
    vol, _ = lv_shell(defect=(psi[0], psi[1], 0.55, 0.7, 0.3))
    means = polar_map(vol).segment_means()
    lowest = min(means, key=lambda s: means[s])
    assert lowest == segment, means
    others = np.mean([v for s, v in means.items() if s != segment])
    assert means[segment] < 0.93 * others


@pytest.mark.slow
def test_a_given_base_makes_maps_of_two_images_sample_the_same_rays():
    # Regression: with a shared geometry, polar_map still searched the base in each image, so a
    # map of an image with a faint basal half covered a shorter LV and its segments other rays.
    vol, _ = lv_shell()
    faint_base, _ = lv_shell(defect=(0.0, 360.0, 0.5, 1.0, 0.5))
    ref = polar_map(vol)
    searched = polar_map(faint_base, geometry=ref.geometry)
    assert searched.geometry.length_mm < 0.8 * ref.geometry.length_mm
    shared = polar_map(faint_base, geometry=ref.geometry, base_mm=ref.geometry.length_mm)
    assert shared.geometry.length_mm == ref.geometry.length_mm
    np.testing.assert_array_equal(shared.rho, ref.rho)
    means = shared.segment_means()
    assert max(means[s] for s in range(1, 7)) < 0.75 * min(means[s] for s in range(13, 18))  # faint base
    with pytest.raises(InputError):
        polar_map(vol, base_mm=0.0)


# ---------------------------------------------------------------- figures
def test_to_ras_reorients_flipped_grids():
    vol = blob_phantom((20, 22, 24))
    flipped = Volume(vol.data[::-1, ::-1, :].copy(), grid_affine((20, 22, 24), 4.0, flip=True))
    a, _, _ = to_ras(vol)
    b, _, _ = to_ras(flipped)
    np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_figures_have_the_expected_pixel_size(tmp_path, smooth_pair):
    from gcomreg.io.tables import save_figure

    ref, mov = smooth_pair
    fig = slices_figure([ref, mov], ["ref", "mov"], panel_inches=2.0)
    save_figure(tmp_path / "s.png", fig, dpi=50)
    w, h = fig.get_size_inches() * 50
    img = imread(tmp_path / "s.png")
    assert img.shape[:2] == (round(h), round(w))
    vol, _ = lv_shell()
    fig2 = polar_figure([polar_map(vol)], ["lv"])
    save_figure(tmp_path / "p.png", fig2, dpi=80)
    w2, h2 = fig2.get_size_inches() * 80
    assert imread(tmp_path / "p.png").shape[:2] == (round(h2), round(w2))


# ---------------------------------------------------------------- commands
def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def files(tmp_path, smooth_pair, true_motion):
    ref, mov = smooth_pair
    write_nifti(tmp_path / "ref.nii.gz", ref)
    write_nifti(tmp_path / "mov.nii.gz", mov)
    write_nifti(tmp_path / "gates.nii.gz", [ref, mov])
    truth = MotionSet(
        frames=[MotionRecord(motion=true_motion, moving=str(tmp_path / "mov.nii.gz"), method="truth")],
        reference=str(tmp_path / "ref.nii.gz"),
    )
    write_motion_file(tmp_path / "truth.json", truth)
    return tmp_path


def test_sum_command_and_4d_input(files, capsys, smooth_pair):
    ref, _ = smooth_pair
    d = files
    code, _, err = run(
        ["sum", d / "ref.nii.gz", d / "mov.nii.gz", "--motion", d / "truth.json", "-o", d / "s.nii.gz"], capsys
    )
    assert code == 0, err
    code, _, err = run(
        ["sum", d / "ref.nii.gz", d / "mov.nii.gz", "--no-compensation", "-o", d / "u.nii.gz", "-q"], capsys
    )
    assert code == 0, err
    from gcomreg.io.images import read_volume

    s, u = read_volume(d / "s.nii.gz"), read_volume(d / "u.nii.gz")
    assert rmsd(u.data, 2 * ref.data) > 5 * rmsd(s.data, 2 * ref.data)
    # A 4-D file's frames are path#0, path#1: a motion file naming them is matched.
    tm = json.loads((d / "truth.json").read_text())
    tm["frames"][0]["moving"] = str(d / "gates.nii.gz#1")
    tm["reference"] = str(d / "gates.nii.gz#0")
    (d / "t4.json").write_text(json.dumps(tm))
    code, _, err = run(["sum", d / "gates.nii.gz", "--motion", d / "t4.json", "-o", d / "s4.nii.gz", "-q"], capsys)
    assert code == 0, err
    np.testing.assert_allclose(read_volume(d / "s4.nii.gz").data, s.data, atol=1e-4)


@pytest.mark.slow
def test_compare_commands_write_tables_and_figures(files, capsys):
    d = files
    code, out, err = run(
        [
            "compare",
            "images",
            d / "ref.nii.gz",
            d / "mov.nii.gz",
            d / "ref.nii.gz",
            "--md",
            d / "t.md",
            "--csv",
            d / "t.csv",
            "--json",
            d / "t.json",
        ],
        capsys,
    )
    assert code == 0, err
    assert "relative RMSD" in out
    rows = json.loads((d / "t.json").read_text())["rows"]
    assert rows[1][1] == 0.0 and rows[0][1] > 0
    assert (d / "t.csv").read_text().startswith("image,RMSD")
    est = MotionSet(
        frames=[MotionRecord(motion=RigidMotion.identity(), moving=str(d / "mov.nii.gz"))],
        reference=str(d / "ref.nii.gz"),
    )
    write_motion_file(d / "est.json", est)
    code, out, err = run(
        ["compare", "motion", d / "est.json", "--truth", d / "truth.json", "--json", d / "m.json"], capsys
    )
    assert code == 0, err
    rec = dict(
        zip(
            json.loads((d / "m.json").read_text())["columns"],
            json.loads((d / "m.json").read_text())["rows"][0],
            strict=True,
        )
    )
    assert rec["rotation error (deg)"] == pytest.approx(15.0 + 0.0, abs=1.5)
    assert rec["Tx (cm)"] == pytest.approx(rec["Tx (mm)"] / 10)
    code, _, err = run(
        ["compare", "slices", d / "ref.nii.gz", d / "mov.nii.gz", "-o", d / "f.png", "--plane", "orthogonal"], capsys
    )
    assert code == 0, err
    assert (d / "f.png").stat().st_size > 1000
    vol, _ = lv_shell()
    write_nifti(d / "lv.nii.gz", vol)
    code, _, err = run(
        [
            "compare",
            "polar",
            d / "lv.nii.gz",
            d / "lv.nii.gz",
            "-o",
            d / "p.png",
            "--segments-csv",
            d / "seg.csv",
            "--titles",
            "a,b",
        ],
        capsys,
    )
    assert code == 0, err
    assert len((d / "seg.csv").read_text().splitlines()) == 18


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["sum", "ref.nii.gz", "odd.nii.gz", "--no-compensation", "-o", "OUT.nii.gz"], "different grids"),
        (
            ["sum", "ref.nii.gz", "mov.nii.gz", "ref2.nii.gz", "--motion", "truth.json", "-o", "OUT.nii.gz"],
            "no frame for",
        ),
        (["sum", "ref.nii.gz", "mov.nii.gz", "-o", "OUT.nii.gz"], "--motion"),
        (["compare", "images", "ref.nii.gz", "small.nii.gz", "--json", "OUT.json"], "different grids"),
        (["compare", "slices", "ref.nii.gz", "mov.nii.gz", "-o", "OUT.png", "--titles", "one"], "1 titles for 2"),
    ],
)
def test_bad_input_gives_one_error_and_writes_nothing(files, capsys, args, message, smooth_pair):
    d = files
    ref, _ = smooth_pair
    write_nifti(d / "odd.nii.gz", Volume(ref.data, grid_affine(ref.shape, 4.0, oblique_deg=(0, 0, 3))))
    write_nifti(d / "small.nii.gz", Volume(ref.data[:40], ref.affine))
    write_nifti(d / "ref2.nii.gz", ref)
    code, _, err = run([d / a if a.endswith((".nii.gz", ".json", ".png")) else a for a in args], capsys)
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error:") and message in lines[0], err
    assert not list(d.glob("OUT*")) and not list(d.glob(".*tmp*"))
