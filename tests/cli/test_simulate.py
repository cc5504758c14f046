"""`gcomreg simulate` end to end, in-process: files, exit codes, messages.

The projecting commands run with the stand-in projector of tests/helpers/projector_double.py
(monkeypatched in); one test runs them with the real ``gcomreg.system.projector.SpectProjector``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.io.images import read_volume
from gcomreg.io.labels import read_labels
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.projections import read_projections, read_schedule
from gcomreg.motion import RigidMotion
from gcomreg.simulate import acquisition as core_simulate
from gcomreg.simulate import phantoms as P
from gcomreg.simulate.acquisition import center_of_mass_mm
from tests.helpers.projector_double import sum_projector_factory

SMALL = ["--size", "16", "--voxel-subsamples", "1"]


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def project(ph, *, mu=None, heart=True):
    """``simulate project`` of the phantom folder ``ph`` (its μ-map unless ``mu``; its heart mask with ``heart``)."""
    return ["simulate", "project", ph / "activity.nii.gz", "--mu", mu or ph / "mu.nii.gz"] + (
        ["--heart", ph / "heart.nii.gz"] if heart else []
    )


@pytest.fixture()
def stand_in(monkeypatch):
    monkeypatch.setattr(core_simulate, "spect_projector_factory", lambda geometry: sum_projector_factory(geometry))


@pytest.fixture()
def mcat_dir(tmp_path, capsys):
    code, _, err = run(["simulate", "phantom", "mcat", "-o", tmp_path / "ph", "--size", "24", "-q"], capsys)
    assert code == 0, err
    return tmp_path / "ph"


def test_help_lists_the_commands(capsys):
    code, out, _ = run(["simulate", "--help"], capsys)
    assert code == 0
    for cmd in ("phantom", "project", "acquisition"):
        assert cmd in out


def test_phantom_writes_images_labels_and_true_motion(tmp_path, capsys):
    d = tmp_path / "ph"
    code, out, err = run(
        [
            "simulate",
            "phantom",
            "mcat",
            "-o",
            d,
            "--size",
            "24",
            "--rotate-deg",
            "0",
            "15",
            "0",
            "--translate-mm",
            "8",
            "-6",
            "10",
        ],
        capsys,
    )
    assert code == 0, err
    assert "mcat phantom" in out
    motion = RigidMotion.from_euler((0, 15, 0), translation_mm=(8, -6, 10))
    want = P.mcat(size=24, motion=motion)
    act = read_volume(d / "activity.nii.gz")
    np.testing.assert_array_equal(act.data, want.activity.data)
    np.testing.assert_allclose(act.affine, want.activity.affine)
    np.testing.assert_array_equal(read_volume(d / "mu.nii.gz").data, want.mu_map_cm.data)
    np.testing.assert_allclose(read_volume(d / "heart.nii.gz").data, want.activity_of(organs=("heart",)).data)
    labels = read_labels(d / "labels.nii.gz")
    np.testing.assert_array_equal(labels.mask("lv_wall"), want.labels.data == P.LABELS["lv_wall"])
    entry = {e["name"]: e for e in labels.table}["liver"]
    assert entry["organ"] == "liver" and entry["concentration"] == 0.75 and entry["mu_cm"] == 0.15
    assert entry["volume_ml"] == pytest.approx(1493, rel=0.01)
    assert labels.metadata["phantom"] == "mcat" and labels.metadata["activity_unit"].startswith("relative")
    ms = read_motion_file(d / "motion.json")
    fr = ms.frames[0]
    assert fr.method == "truth" and fr.moving == "activity.nii.gz"
    assert fr.motion.allclose(motion, atol=1e-9)
    ref_com = center_of_mass_mm(P.mcat(size=24).activity)
    np.testing.assert_allclose(fr.center_mm, ref_com, atol=0.5)


def test_phantom_paper_position_and_cardiac_state(tmp_path, capsys):
    d = tmp_path / "es"
    code, out, err = run(
        ["simulate", "phantom", "gated", "--cardiac-phase", "es", "--position", "2", "-o", d, *SMALL, "-q"],
        capsys,
    )
    assert code == 0, err
    assert out == ""
    ms = read_motion_file(d / "motion.json")
    assert ms.frames[0].motion.allclose(P.GATED_MOTION, atol=1e-9)
    assert ms.extra["cardiac_state"] == "es"
    assert read_labels(d / "labels.nii.gz").metadata["pose"] == "moved"


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["mcat", "--position", "2", "--rotate-deg", "0", "1", "0"], 2, "--position replaces"),
        (["mcat", "--cardiac-phase", "es"], 2, "gated phantom only"),
        (["mcat", "--position", "3"], 2, "positions 1 to 2"),
        (["xcat"], 2, "Invalid value"),
        (["mcat", "--size", "4"], 2, "--size"),
        (["mcat", "--voxel-subsamples", "9"], 2, "--voxel-subsamples"),
    ],
)
def test_phantom_errors(tmp_path, capsys, args, code, message):
    got, _, err = run(["simulate", "phantom", *args, "-o", tmp_path / "out", "-q"], capsys)
    assert got == code
    assert err.startswith("Error:") and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_project_writes_projections_and_sidecar(mcat_dir, tmp_path, capsys, stand_in):
    out_p = tmp_path / "p.nii.gz"
    code, out, err = run(
        [*project(mcat_dir), "--counts-heart", "1e5", "--seed", "4", "--views", "8", "-o", out_p], capsys
    )
    assert code == 0, err
    assert "Wrote" in out and "seed 4" in out
    data = read_projections(out_p)
    g = data.geometry
    assert (g.n_views, g.n_u, g.n_v) == (8, 24, 24) and g.bin_mm == pytest.approx(400.0 / 24)  # float32 affine
    assert data.photopeak.shape == (8, 24, 24)
    md = data.metadata
    assert md["seed"] == 4 and md["noise"] == "poisson" and md["counts_heart_requested"] == 1e5
    assert md["expected_primary_counts_heart"] == pytest.approx(1e5)
    assert md["heart"].endswith("heart.nii.gz") and md["projector"] == "gcomreg.system.projector.SpectProjector"
    assert np.array_equal(data.photopeak, np.round(data.photopeak))


def test_project_noise_free_total_counts_and_scatter_windows(mcat_dir, tmp_path, capsys, stand_in):
    out_p = tmp_path / "p.nii"
    code, _, err = run(
        [
            *project(mcat_dir, heart=False),
            "--counts-total",
            "2e6",
            "--noise-free",
            "--scatter-model",
            "--upper-window",
            "--upper-to-lower",
            "0.1",
            "--views",
            "6",
            "--heads",
            "2",
            "--arc-deg",
            "90",
            "-o",
            out_p,
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    data = read_projections(out_p)
    assert [w.name for w in data.geometry.windows] == [
        "photopeak",
        "scatter_lower",
        "scatter_upper",
    ]
    assert data.photopeak.sum(dtype=np.float64) == pytest.approx(2e6, rel=1e-5)
    assert data.windows["scatter_upper"].sum() > 0
    assert data.geometry.head == (0,) * 6 + (1,) * 6
    assert data.metadata["seed"] is None and data.metadata["noise"] == "none"
    assert json.loads((tmp_path / "p.json").read_text())["metadata"]["scatter"]["upper_to_lower"] == 0.1


def test_project_errors(mcat_dir, tmp_path, capsys, stand_in):
    act, mu, heart = mcat_dir / "activity.nii.gz", mcat_dir / "mu.nii.gz", mcat_dir / "heart.nii.gz"
    out_p = tmp_path / "p.nii.gz"
    code, _, err = run(["simulate", "phantom", "mcat", "-o", tmp_path / "other", "--size", "16", "-q"], capsys)
    assert code == 0, err
    cases = [
        (["--mu", mu, "-o", out_p], 2, "give the counts"),
        (["--mu", mu, "--counts-heart", "1e5", "-o", out_p], 2, "--counts-heart needs --heart"),
        (
            [
                "--mu",
                mu,
                "--heart",
                heart,
                "--counts-heart",
                "1",
                "--counts-total",
                "1",
                "-o",
                out_p,
            ],
            2,
            "not both",
        ),
        (["--mu", mu, "--counts-total", "1e5", "-o", tmp_path / "p.txt"], 1, ".nii or .nii.gz"),  # a file name: 1
        (
            ["--mu", tmp_path / "other" / "mu.nii.gz", "--counts-total", "1e5", "-o", out_p],
            1,
            "different grids",
        ),
        (
            ["--mu", mu, "--counts-total", "1e5", "--radius-mm", "100", "-o", out_p],
            1,
            "radius of rotation above",
        ),
        (
            ["--mu", tmp_path / "missing.nii.gz", "--counts-total", "1e5", "-o", out_p],
            1,
            "no such file",
        ),
        (
            ["--mu", mu, "--counts-total", "1e5", "--upper-window", "-o", out_p],
            2,
            "--upper-window needs --scatter-model",
        ),
        (["--mu", mu, "--counts-total", "-3", "-o", out_p], 2, "--counts-total"),
    ]
    for args, want, message in cases:
        code, _, err = run(["simulate", "project", act, *args], capsys)
        assert code == want, (args, err)
        assert err.startswith("Error:") and message in err, (args, err)
        assert not out_p.exists() and not (tmp_path / "p.json").exists()


def test_project_warns_about_a_mu_map_in_mm(mcat_dir, tmp_path, capsys, stand_in):
    from gcomreg.io.images import write_image

    mu = read_volume(mcat_dir / "mu.nii.gz")
    write_image(tmp_path / "mu_mm.nii.gz", mu.with_data(mu.data / 10.0))
    code, _, err = run(
        [
            *project(mcat_dir, heart=False, mu=tmp_path / "mu_mm.nii.gz"),
            "--counts-total",
            "1e5",
            "--views",
            "4",
            "-o",
            tmp_path / "p.nii.gz",
            "-q",
        ],
        capsys,
    )
    assert code == 0
    assert err.startswith("Warning:") and "mm⁻¹" in err


def test_acquisition_mcat_writes_projections_schedule_and_tracker(tmp_path, capsys, stand_in):
    out_p = tmp_path / "mixed.nii.gz"
    code, out, err = run(["simulate", "acquisition", "mcat", "-o", out_p, *SMALL, "--seed", "1"], capsys)
    assert code == 0, err
    assert "alternating schedule" in out
    data = read_projections(out_p)
    assert data.geometry.n_views == 60 and data.geometry.angles_deg[:2] == (
        225.0,
        228.0,
    )  # the paper's 60 views over 180°
    md = data.metadata
    assert md["counts_heart_requested"] == 1e6 and md["phantom"] == "mcat"
    assert md["schedule_file"] == "mixed_schedule.json" and md["tracker_file"] == "mixed_tracker.json"
    sched = read_schedule(tmp_path / "mixed_schedule.json")
    assert sched.names == ("config1", "config2")
    np.testing.assert_array_equal(sched.weights, np.full((60, 2), 0.5))
    assert sched.states[1].allclose(P.MCAT_MOTION, atol=1e-9)
    tracker = read_motion_file(tmp_path / "mixed_tracker.json")
    assert [f.method for f in tracker.frames] == ["baseline", "tracker"]
    assert tracker.frames[0].motion.allclose(RigidMotion.identity())
    assert tracker.frames[1].motion.allclose(P.MCAT_MOTION, atol=1e-9)  # no jitter asked for
    assert tracker.reference == "config1" and tracker.frames[1].moving == "config2"
    assert tracker.extra["jitter"]["rotation_sd_deg"] == 0.0


def test_acquisition_anthropomorphic_periodic_with_jitter_and_scatter(tmp_path, capsys, stand_in):
    out_p = tmp_path / "anthro.nii.gz"
    code, _, err = run(
        [
            "simulate",
            "acquisition",
            "anthropomorphic",
            "-o",
            out_p,
            *SMALL,
            "--seed",
            "3",
            "--tracker-jitter",
            "0.1",
            "0.1",
            "--scatter-model",
            "--counts-total",
            "1e6",
            "-q",
            "--tracker-out",
            tmp_path / "polaris.json",
        ],
        capsys,
    )
    assert code == 0, err
    data = read_projections(out_p)
    assert data.geometry.n_views == 68 and set(data.geometry.head) == {0, 1}
    assert [w.name for w in data.geometry.windows] == ["photopeak", "scatter_lower"]
    sched = read_schedule(tmp_path / "anthro_schedule.json")
    steps = np.r_[np.arange(34), np.arange(34)]
    np.testing.assert_array_equal(sched.weights.argmax(axis=1), steps % 4)
    tracker = read_motion_file(tmp_path / "polaris.json")
    assert len(tracker.frames) == 4
    for fr, (_, truth) in zip(tracker.frames[1:], P.paper_states("anthropomorphic")[1:], strict=True):
        err_motion = truth.inverse() @ fr.motion
        assert 0 < err_motion.rotation_angle_deg < 1.0
        assert np.allclose(fr.extra["truth_matrix"], truth.matrix, atol=1e-9)
    assert tracker.extra["jitter"]["seed"] == [3, 1]


def test_acquisition_single_position_and_states_file(tmp_path, capsys, stand_in):
    code, _, err = run(
        [
            "simulate",
            "acquisition",
            "mcat",
            "--position",
            "2",
            "-o",
            tmp_path / "c2.nii.gz",
            *SMALL,
            "--views",
            "8",
            "--noise-free",
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    sched = read_schedule(tmp_path / "c2_schedule.json")
    assert sched.names == ("config2",) and np.all(sched.weights == 1.0)
    # a states file: the motion file of 'simulate phantom'
    code, _, err = run(
        ["simulate", "phantom", "mcat", "--position", "2", "-o", tmp_path / "ph", *SMALL, "-q"],
        capsys,
    )
    assert code == 0, err
    code, _, err = run(
        [
            "simulate",
            "acquisition",
            "mcat",
            "--states",
            tmp_path / "ph" / "motion.json",
            "--schedule-kind",
            "periodic",
            "-o",
            tmp_path / "s.nii.gz",
            *SMALL,
            "--views",
            "8",
            "-q",
            "--noise-free",
        ],
        capsys,
    )
    assert code == 0, err
    same = read_projections(tmp_path / "s.nii.gz").photopeak
    np.testing.assert_allclose(same, read_projections(tmp_path / "c2.nii.gz").photopeak, rtol=1e-6)


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["mcat", "--cardiac-phase", "es"], 2, "gated phantom only"),
        (["mcat", "--position", "1", "--states", "x.json"], 2, "not both"),
        (["mcat", "--upper-window"], 2, "--upper-window needs --scatter-model"),
        (["mcat", "--radius-mm", "150"], 1, "radius of rotation above"),
        (["mcat", "--position", "7"], 2, "positions 1 to 2"),
        (["mcat", "--states", "missing.json"], 1, "no such motion file"),
        (["mcat", "--counts-heart", "1", "--counts-total", "1"], 2, "not both"),
        (["mcat", "--step-at-views", "3"], 2, "--step-at-views needs --schedule-kind step"),
        (["mcat", "--schedule-kind", "step"], 2, "--schedule-kind step needs --step-at-views"),
        (["mcat", "--schedule-kind", "step", "--step-at-views", "3,x"], 2, "not a comma-separated list"),
    ],
)
def test_acquisition_errors(tmp_path, capsys, stand_in, args, code, message):
    out_p = tmp_path / "a.nii.gz"
    got, _, err = run(["simulate", "acquisition", *args, "-o", out_p, *SMALL, "--views", "4"], capsys)
    assert got == code, err
    assert err.startswith("Error:") and message in err
    assert list(tmp_path.iterdir()) == []


def test_acquisition_refuses_a_bad_output_name(tmp_path, capsys, stand_in):
    got, _, err = run(["simulate", "acquisition", "mcat", "-o", tmp_path / "a.json", *SMALL], capsys)
    assert got == 1 and ".nii or .nii.gz" in err  # a file name, not an option: an input error (1)


def test_project_and_acquisition_with_the_real_spect_projector(mcat_dir, tmp_path, capsys):
    out_p = tmp_path / "p.nii.gz"
    code, _, err = run(
        [*project(mcat_dir), "--counts-heart", "1e5", "--views", "8", "--noise-free", "-o", out_p, "-q"], capsys
    )
    assert code == 0, err
    data = read_projections(out_p)
    assert data.photopeak.shape == (8, 24, 24) and data.photopeak.min() >= 0
    assert data.metadata["expected_primary_counts_heart"] == pytest.approx(1e5)
    code, _, err = run(
        [
            "simulate",
            "acquisition",
            "mcat",
            "-o",
            tmp_path / "m.nii.gz",
            *SMALL,
            "--views",
            "8",
            "--seed",
            "1",
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    assert read_projections(tmp_path / "m.nii.gz").geometry.n_views == 8


def test_label_files_round_trip_and_refuse_bad_content(tmp_path):
    from gcomreg.errors import FileFormatError, InputError
    from gcomreg.io.images import write_image
    from gcomreg.io.labels import LabelImage, write_labels

    ph = P.gated(size=16, supersample=1)
    lab = LabelImage(volume=ph.labels, table=tuple(ph.label_table()), metadata={"phantom": "gated"})
    write_labels(tmp_path / "l.nii.gz", lab)
    back = read_labels(tmp_path / "l.nii.gz")
    np.testing.assert_array_equal(back.volume.data, ph.labels.data)
    assert back.table == lab.table and back.metadata == {"phantom": "gated"}
    assert back.value_of("lv_wall") == 9
    np.testing.assert_array_equal(back.mask("lv_wall", "rv_wall"), np.isin(ph.labels.data, [7, 9]))
    with pytest.raises(InputError, match="no label"):
        back.mask("liver")  # the gated phantom has none
    with pytest.raises(InputError, match="not in the label table"):
        LabelImage(volume=ph.labels, table=({"value": 0, "name": "air"},))
    with pytest.raises(InputError, match="integers"):
        LabelImage(volume=ph.labels.with_data(ph.labels.data + 0.5), table=lab.table)
    write_image(tmp_path / "bare.nii.gz", ph.labels)
    with pytest.raises(FileFormatError, match="sidecar"):
        read_labels(tmp_path / "bare.nii.gz")
    (tmp_path / "bare.json").write_text('{"schema": "other"}')
    with pytest.raises(FileFormatError, match="schema"):
        read_labels(tmp_path / "bare.nii.gz")
    (tmp_path / "bare.json").write_text('{"schema": "gcomreg-labels/1", "labels": [{"value": 0}]}')
    with pytest.raises(FileFormatError, match="bad label"):
        read_labels(tmp_path / "bare.nii.gz")
