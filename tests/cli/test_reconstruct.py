"""``gcomreg reconstruct`` and ``gcomreg recon-mc``: outputs, exit codes and messages."""

from __future__ import annotations

import nibabel as nib
import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.cli.reconstruct import iteration_path
from gcomreg.geometry import ProjectionData
from gcomreg.io.images import read_volume, write_image
from gcomreg.io.motionfile import MotionRecord, MotionSet, write_motion_file
from gcomreg.io.projections import sidecar_path, write_projections, write_schedule
from gcomreg.motion import RigidMotion
from gcomreg.schedule import alternating
from gcomreg.system.projector import SpectProjector
from gcomreg.volume import Volume
from tests.helpers.spect import TEW_WINDOWS, cylinder, ellipsoid, make_geometry

MOTION = RigidMotion.from_euler((0.0, 0.0, 6.0), translation_mm=(4.0, -4.0, 0.0))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("recon")
    g = make_geometry(n_u=16, n_v=8, bin_mm=6.0, n_views=8, arc_deg=360.0, radius_mm=120.0)
    act = ellipsoid(g, center_mm=(0, 0, 0), semi_axes_mm=(30, 24, 18), value=10.0)
    mu = cylinder(g, radius_mm=36.0, value=0.15)
    proj = SpectProjector(g, mu_map_cm=mu)
    y = proj.forward(act)
    write_projections(d / "proj.nii.gz", ProjectionData(geometry=g, windows={"photopeak": y}))
    write_image(d / "mu.nii.gz", Volume(mu, g.image_affine()))
    moved = 0.5 * y + 0.5 * proj.forward(
        ellipsoid(g, center_mm=(0, 0, 0), semi_axes_mm=(30, 24, 18), value=10.0, motion=MOTION)
    )
    write_projections(d / "mixed.nii.gz", ProjectionData(geometry=g, windows={"photopeak": moved}))
    write_schedule(d / "schedule.json", alternating((RigidMotion.identity(), MOTION), n_views=8))
    write_schedule(d / "schedule6.json", alternating((RigidMotion.identity(), MOTION), n_views=6))
    write_motion_file(
        d / "motion.json",
        MotionSet(
            frames=[
                MotionRecord(motion=RigidMotion.identity(), index=0, method="baseline"),
                MotionRecord(motion=MOTION, index=1, method="gcom"),
            ]
        ),
    )
    write_motion_file(d / "motion1.json", MotionSet(frames=[MotionRecord(motion=MOTION, index=1)]))
    write_motion_file(
        d / "motion3.json",
        MotionSet(frames=[MotionRecord(motion=MOTION, index=k) for k in range(3)]),
    )
    # A 3-window acquisition for TEW, and projections holding a NaN / a negative count.
    tew = {"photopeak": y, "scatter_lower": 0.05 * y, "scatter_upper": 0.02 * y}
    write_projections(d / "tew.nii.gz", ProjectionData(geometry=g.with_windows(TEW_WINDOWS), windows=tew))
    for name, value in (("nan", np.nan), ("neg", -1.0)):
        bad = y.copy()
        bad[3, 5, 4] = value
        write_projections(d / f"{name}.nii.gz", ProjectionData(geometry=g, windows={"photopeak": bad}))
    write_image(d / "mu_small.nii.gz", Volume(mu[:, :, :7], g.image_affine()))
    shifted = g.image_affine()
    shifted[0, 3] += 6.0
    write_image(d / "mu_shifted.nii.gz", Volume(mu, shifted))
    return d, g


def _run(capsys, args):
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _osem(iterations, subsets):
    return ["--iterations", iterations, "--subsets", subsets]


def _assert_error(code, err, match):
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error:"), err
    assert match in lines[0]
    assert "Traceback" not in err


def test_reconstruct_writes_an_image_on_the_acquisition_grid(files, capsys, tmp_path):
    d, g = files
    out = tmp_path / "recon.nii.gz"
    args = [
        "reconstruct",
        d / "proj.nii.gz",
        "--mu",
        d / "mu.nii.gz",
        "-o",
        out,
        *_osem(2, 4),
        "--postfilter-fwhm-mm",
        6,
    ]
    code, stdout, err = _run(capsys, args)
    assert code == 0, err
    vol = read_volume(out)
    assert vol.shape == g.image_shape
    assert np.allclose(vol.affine, g.image_affine())
    assert vol.data.min() >= 0 and vol.data.max() > 0
    assert "2 iterations x 4 subsets, AC, RR" in stdout


def test_save_every_writes_intermediate_iterations(files, capsys, tmp_path):
    d, _ = files
    out = tmp_path / "r.nii"
    args = ["reconstruct", d / "proj.nii.gz", "-o", out, *_osem(4, 2), "--save-every", 2, "--no-resolution-model", "-q"]
    code, _, err = _run(capsys, args)
    assert code == 0, err
    assert iteration_path(out, 2).name == "r_iter002.nii"
    assert iteration_path(out, 2).exists() and iteration_path(out, 4).exists()
    assert not iteration_path(out, 1).exists() and not iteration_path(out, 3).exists()
    # The last saved iteration is the final image (no post-filter here).
    assert np.allclose(read_volume(iteration_path(out, 4)).data, read_volume(out).data)


def test_no_ac_ignores_the_mu_map(files, capsys, tmp_path):
    d, _ = files
    out = tmp_path / "noac.nii.gz"
    args = ["reconstruct", d / "proj.nii.gz", "--mu", d / "mu.nii.gz", "--no-ac", "-o", out, *_osem(1, 2)]
    code, stdout, _ = _run(capsys, args)
    assert code == 0
    assert "no AC" in stdout


def test_tew_scatter_runs_on_three_windows(files, capsys, tmp_path):
    d, _ = files
    out = tmp_path / "tew.nii.gz"
    args = ["reconstruct", d / "tew.nii.gz", "--scatter-correction", "tew", "-o", out, *_osem(1, 2)]
    code, stdout, err = _run(capsys, args)
    assert code == 0, err
    assert "TEW scatter" in stdout


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--mu", "mu_small.nii.gz"], "different grids"),
        (["--mu", "mu_shifted.nii.gz"], "affines differ"),
        (["--scatter-correction", "dew"], "scatter_lower"),
        (["--subsets", "9"], "subsets"),
        (["--mu", "missing.nii.gz"], "no such file"),
    ],
)
def test_reconstruct_bad_input_is_one_error_line_and_nothing_written(files, capsys, tmp_path, extra, match):
    d, _ = files
    out = tmp_path / "x.nii.gz"
    extra = [d / e if e.endswith(".nii.gz") else e for e in extra]
    code, _, err = _run(capsys, ["reconstruct", d / "proj.nii.gz", "-o", out, "--iterations", 1, *extra])
    _assert_error(code, err, match)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("name", "match"), [("nan", "NaN"), ("neg", "negative")])
def test_bad_counts_are_refused(files, capsys, tmp_path, name, match):
    d, _ = files
    out = tmp_path / "x.nii.gz"
    code, _, err = _run(capsys, ["reconstruct", d / f"{name}.nii.gz", "-o", out])
    _assert_error(code, err, match)
    assert not out.exists()


def test_missing_sidecar_and_bad_output_name(files, capsys, tmp_path):
    d, _ = files
    lonely = tmp_path / "lonely.nii.gz"
    nib.save(nib.Nifti1Image(np.ones((16, 8, 8), np.float32), np.eye(4)), str(lonely))
    code, _, err = _run(capsys, ["reconstruct", lonely, "-o", tmp_path / "o.nii.gz"])
    _assert_error(code, err, sidecar_path(lonely).name)
    code, _, err = _run(capsys, ["reconstruct", d / "proj.nii.gz", "-o", tmp_path / "o.png"])
    _assert_error(code, err, ".nii")


def test_recon_mc_runs_with_the_schedule_and_with_estimated_states(files, capsys, tmp_path):
    d, g = files
    images = []
    for k, extra in enumerate(
        [
            [],
            ["--states-from", d / "motion.json", "--interp", "linear"],
            ["--states-from", d / "motion1.json"],  # as from 'gcomreg estimate REF MOV'
        ]
    ):
        out = tmp_path / f"mc{k}.nii.gz"
        args = [
            "recon-mc",
            d / "mixed.nii.gz",
            "--schedule",
            d / "schedule.json",
            "--mu",
            d / "mu.nii.gz",
            "-o",
            out,
            *_osem(2, 2),
            *extra,
        ]
        code, stdout, err = _run(capsys, args)
        assert code == 0, err
        assert "2 motion states" in stdout
        vol = read_volume(out)
        assert vol.shape == g.image_shape and np.allclose(vol.affine, g.image_affine())
        images.append(vol.data)
    # One frame for two states: state 1 is the reference, so the states equal the schedule's.
    assert np.allclose(images[2], images[0], rtol=1e-4, atol=1e-4 * float(images[0].max()))
    assert not np.allclose(images[1], images[0], rtol=1e-3)  # trilinear differs from Gaussian


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--schedule", "schedule6.json"], "the schedule has 6 views"),
        (["--schedule", "schedule.json", "--states-from", "motion3.json"], "3 motion frames"),
        (["--schedule", "nope.json"], "no such schedule"),
        (["--schedule", "schedule.json", "--mu", "mu_small.nii.gz"], "different grids"),
    ],
)
def test_recon_mc_bad_input(files, capsys, tmp_path, extra, match):
    d, _ = files
    out = tmp_path / "mc.nii.gz"
    extra = [d / e if e.endswith((".json", ".nii.gz")) else e for e in extra]
    code, _, err = _run(capsys, ["recon-mc", d / "mixed.nii.gz", "-o", out, *extra])
    _assert_error(code, err, match)
    assert list(tmp_path.iterdir()) == []


def test_usage_errors_exit_2(files, capsys, tmp_path):
    d, _ = files
    code, _, err = _run(
        capsys, ["reconstruct", d / "proj.nii.gz", "-o", tmp_path / "o.nii", "--scatter-correction", "x"]
    )
    assert code == 2 and err.startswith("Error:")
    code, _, err = _run(capsys, ["recon-mc", d / "mixed.nii.gz", "-o", tmp_path / "o.nii"])
    assert code == 2 and "--schedule" in err


@pytest.mark.parametrize(("scale", "match"), [(10.0, "μ-maps are in cm⁻¹"), (0.1, "in mm⁻¹?")])
def test_reconstruct_warns_of_a_mu_map_in_the_wrong_unit_as_simulate_does(files, capsys, tmp_path, scale, match):
    d, _ = files
    mu = read_volume(d / "mu.nii.gz")
    write_image(tmp_path / "mu_bad.nii.gz", mu.with_data(mu.data * scale))
    for cmd in (
        ["reconstruct", d / "proj.nii.gz"],
        ["recon-mc", d / "mixed.nii.gz", "--schedule", d / "schedule.json"],
    ):
        args = [*cmd, "--mu", tmp_path / "mu_bad.nii.gz", "-o", tmp_path / "o.nii", *_osem(1, 2), "-q"]
        code, _, err = _run(capsys, args)
        assert code == 0, err
        assert err.startswith("Warning:") and match in err and "mu_bad.nii.gz" in err
    args = ["reconstruct", d / "proj.nii.gz", "--mu", d / "mu.nii.gz", "-o", tmp_path / "o.nii", *_osem(1, 2), "-q"]
    code, _, err = _run(capsys, args)
    assert code == 0 and "Warning" not in err  # a μ-map in cm⁻¹ passes quietly


def test_no_rr_is_the_old_name_of_no_resolution_model(files, capsys, tmp_path):
    d, _ = files
    images = []
    for flag in ("--no-resolution-model", "--no-rr", None):
        out = tmp_path / f"{flag}.nii"
        args = ["reconstruct", d / "proj.nii.gz", "-o", out, "--iterations", 2, "--subsets", 2, "-q"]
        code, _, err = _run(capsys, [*args, *([flag] if flag else [])])
        assert code == 0, err
        images.append(read_volume(out).data)
    assert np.array_equal(images[0], images[1])
    assert not np.allclose(images[0], images[2])  # the collimator response does change the image
