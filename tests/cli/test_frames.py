"""``gcomreg estimate`` and ``gcomreg sum`` on a dynamic series, through the CLI: the motion file with
frame times and statuses, the confounds table, one ITK transform per frame that nitransforms reads,
the motion plot, the corrected series with its BIDS-PET sidecar and the duration-weighted mean, the
BIDS validator on a dataset made from it, and every bad input refused with one ``Error:`` line and
nothing written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.io.confounds import read_confounds
from gcomreg.io.dynamic import read_dynamic
from gcomreg.io.itk import read_itk_transform
from gcomreg.io.motionfile import read_motion_file

REPO = Path(__file__).resolve().parents[2]


def run(*args: object) -> int:
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pet") / "sim"
    assert run("simulate", "pet-brain", "-o", d, "--size", 16, "--seed", 3, "-q") == 0
    return d


@pytest.fixture(scope="module")
def estimated(sim: Path) -> Path:
    out = sim.parent / "est"
    out.mkdir()
    code = run(
        "estimate", sim / "pet.nii.gz", "--reference-frame", "late-mean", "--method", "pa", "--refine",
        "-o", out / "motion.json", "--confounds-out", out / "confounds.tsv", "--itk-out", out / "xfm",
        "--plot-out", out / "motion.png", "--reference-out", out / "ref.nii.gz", "-q",
    )  # fmt: skip
    assert code == 0
    return out


def test_motion_file_has_every_frame_with_its_times_and_status(sim, estimated):
    ms = read_motion_file(estimated / "motion.json")
    side = json.loads((sim / "pet.json").read_text())
    assert len(ms.frames) == 30
    times = ms.frame_times()
    assert times is not None
    assert np.allclose(times.start_s, side["FrameTimesStart"]) and np.allclose(times.duration_s, side["FrameDuration"])
    statuses = [f.extra["status"] for f in ms.frames]
    assert set(statuses) <= {"reference", "estimated", "carried", "excluded"}
    assert statuses[0] == "excluded"  # the bolus has not arrived: an empty frame
    assert ms.extra["series"]["reference_policy"] == "late-mean"
    for f in ms.frames:
        if f.extra["status"] in ("carried", "excluded"):
            src = ms.frames[f.extra["source_frame"]]
            assert np.allclose(f.motion.matrix, src.motion.matrix) and src.extra["status"] == "estimated"
    assert (estimated / "motion.png").stat().st_size > 10_000
    assert nib.load(estimated / "ref.nii.gz").shape == (16, 16, 16)


def test_confounds_follow_the_motion_file(estimated):
    ms = read_motion_file(estimated / "motion.json")
    c = read_confounds(estimated / "confounds.tsv")
    center = ms.frames[5].center_mm
    k = 20
    m = ms.frames[k].motion
    assert c["trans_y"][k] == pytest.approx(m.translation_mm(center)[1], abs=1e-9)
    assert c["rot_z"][k] == pytest.approx(np.radians(m.euler_deg()[2]), abs=1e-12)
    assert c["motion_status"] == [f.extra["status"] for f in ms.frames]
    assert c["framewise_displacement"][0] is None and all(v is not None for v in c["framewise_displacement"][1:])


def test_one_itk_transform_per_frame_that_nitransforms_reads(estimated):
    nt = pytest.importorskip("nitransforms")
    ms = read_motion_file(estimated / "motion.json")
    files = sorted((estimated / "xfm").glob("frame-*.tfm"))
    assert [f.name for f in files] == [f"frame-{k:04d}.tfm" for k in range(30)]
    for k in (0, 12, 29):
        ours = ms.frames[k].motion.matrix
        assert np.allclose(read_itk_transform(files[k]).matrix, ours, atol=1e-9)
        theirs = nt.linear.load(str(files[k]), fmt="itk")
        # nitransforms keeps RAS+ and maps reference (fixed) points to moving points, as gcomreg does
        assert np.allclose(np.asarray(theirs.matrix), ours, atol=1e-6)


def test_sum_writes_the_corrected_series_and_the_duration_weighted_mean(sim, estimated, tmp_path):
    series = read_dynamic(sim / "pet.nii.gz")
    code = run(
        "sum", sim / "pet.nii.gz", "--no-compensation", "-o", tmp_path / "mean.nii.gz",
        "--corrected-out", tmp_path / "still_pet.nii.gz", "-q",
    )  # fmt: skip
    assert code == 0
    d = series.times.duration_s
    by_hand = sum(v.data.astype(np.float64) * dk for v, dk in zip(series.volumes, d, strict=True)) / d.sum()
    assert np.allclose(nib.load(tmp_path / "mean.nii.gz").get_fdata(), by_hand, rtol=1e-5, atol=1e-6)
    assert run(
        "sum", sim / "pet.nii.gz", "--motion", estimated / "motion.json", "-o", tmp_path / "mc_sum.nii.gz",
        "--corrected-out", tmp_path / "mc_pet.nii.gz", "--interp", "linear", "-q",
    ) == 0  # fmt: skip
    mc = read_dynamic(tmp_path / "mc_pet.nii.gz")
    assert len(mc) == 30 and np.allclose(mc.times.start_s, series.times.start_s)
    assert mc.metadata["Units"] == "Bq/mL" and mc.metadata["gcomreg_correction"]["interpolation"] == "linear"
    assert not np.allclose(mc.volumes[29].data, series.volumes[29].data)  # moved back


def bids_validator() -> list[str] | None:
    """The BIDS validator (npm), as scripts/install-system-tools.sh installs it into .tools/node/, or
    one on the PATH; ``None`` without one (a failure when GCOMREG_REQUIRE_TOOLS is set, as in CI)."""
    for cand in (REPO / ".tools" / "node" / "node_modules" / ".bin" / "bids-validator", shutil.which("bids-validator")):
        if cand and Path(cand).exists():
            return [str(cand)]
    if os.environ.get("GCOMREG_REQUIRE_TOOLS"):
        pytest.fail("bids-validator is required (GCOMREG_REQUIRE_TOOLS is set) but not installed")
    return None


@pytest.mark.slow
def test_the_bids_validator_passes_a_dataset_made_from_sums_output(sim, estimated, tmp_path):
    cmd = bids_validator()
    if cmd is None:
        pytest.skip("bids-validator is not installed (the test set-up installs it: npm)")
    ds = tmp_path / "ds"
    pet = ds / "sub-01" / "pet"
    pet.mkdir(parents=True)
    (ds / "dataset_description.json").write_text(
        json.dumps({"Name": "gcomreg motion-corrected phantom", "BIDSVersion": "1.9.0", "DatasetType": "raw"}) + "\n"
    )
    (ds / "README").write_text("A dynamic brain phantom, motion-corrected by gcomreg sum (test suite).\n" * 4)
    (ds / "participants.tsv").write_text("participant_id\nsub-01\n")
    assert run(
        "sum", sim / "pet.nii.gz", "--motion", estimated / "motion.json", "-o", tmp_path / "sum.nii.gz",
        "--corrected-out", pet / "sub-01_rec-mc_pet.nii.gz", "-q",
    ) == 0  # fmt: skip
    done = subprocess.run([*cmd, str(ds), "--ignoreWarnings"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr


# ----------------------------------------------------------------------------- bad input
def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and err[-1].startswith("Error: "), err
    assert "Traceback" not in "\n".join(err)
    return err[-1]


def copy_series(sim: Path, d: Path, **sidecar_changes: object) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(sim / "pet.nii.gz", d / "pet.nii.gz")
    side = json.loads((sim / "pet.json").read_text())
    side.update(sidecar_changes)
    (d / "pet.json").write_text(json.dumps(side))
    return d / "pet.nii.gz"


def test_overlapping_and_unsorted_frame_times_are_refused(sim, tmp_path, capsys):
    side = json.loads((sim / "pet.json").read_text())
    starts = list(side["FrameTimesStart"])
    over = copy_series(sim, tmp_path / "over", FrameTimesStart=[*starts[:3], starts[3] - 5.0, *starts[4:]])
    assert run("estimate", over, "-o", tmp_path / "m.json", "-q") == 1
    assert "overlap" in error_line(capsys)
    unsorted = copy_series(sim, tmp_path / "unsorted", FrameTimesStart=[starts[1], starts[0], *starts[2:]])
    assert run("sum", unsorted, "--no-compensation", "-o", tmp_path / "s.nii.gz", "-q") == 1
    assert "order" in error_line(capsys)
    assert not (tmp_path / "m.json").exists() and not (tmp_path / "s.nii.gz").exists()


def test_missing_timing_where_needed_is_refused(sim, tmp_path, capsys):
    bare = tmp_path / "bare.nii.gz"
    shutil.copy(sim / "pet.nii.gz", bare)  # a 4-D NIfTI without its sidecar
    for extra, needs in (
        (["--start-s", "60"], "--start-s"),
        (["--reference-frame", "late-mean"], "late-mean"),
        (["--min-counts", "1e5"], "--min-counts"),
    ):
        assert run("estimate", bare, "-o", tmp_path / "m.json", "--method", "pa", *extra, "-q") == 1
        line = error_line(capsys)
        assert needs in line and "frame times" in line, line
    assert run("sum", bare, "--no-compensation", "--weighting", "duration", "-o", tmp_path / "s.nii.gz", "-q") == 1
    assert "frame times" in error_line(capsys)
    assert not (tmp_path / "m.json").exists() and not (tmp_path / "s.nii.gz").exists()


def test_unequal_grids_are_refused(sim, estimated, tmp_path, capsys):
    img = nib.load(sim / "pet.nii.gz")
    other = tmp_path / "other.nii.gz"
    nib.save(nib.Nifti1Image(np.ones((12, 12, 12), np.float32), np.diag([10.0, 10.0, 10.0, 1.0])), other)
    assert run("estimate", sim / "pet.nii.gz", "--reference-image", other, "-o", tmp_path / "m.json", "-q") == 1
    assert "voxel sizes" in error_line(capsys)
    assert run(
        "sum", sim / "pet.nii.gz", "--motion", estimated / "motion.json", "--reference", other,
        "-o", tmp_path / "s.nii.gz", "--corrected-out", tmp_path / "c.nii.gz", "-q",
    ) == 1  # fmt: skip
    assert "different grids" in error_line(capsys)
    # a DICOM-like split series whose frames are on unequal grids cannot be read as one series
    half = nib.Nifti1Image(img.get_fdata()[..., :2].astype(np.float32), img.affine)
    nib.save(half, tmp_path / "two.nii.gz")
    assert not any(p.name in ("m.json", "s.nii.gz", "c.nii.gz", "c.json") for p in tmp_path.iterdir())


def test_a_motion_file_of_another_series_and_wrong_options_are_refused(sim, estimated, tmp_path, capsys):
    side = json.loads((sim / "pet.json").read_text())
    shifted = copy_series(sim, tmp_path / "shifted", FrameTimesStart=[t + 1.0 for t in side["FrameTimesStart"]])
    assert run("sum", shifted, "--motion", estimated / "motion.json", "-o", tmp_path / "s.nii.gz", "-q") == 1
    assert "frame times differ" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", "--confounds-out", tmp_path / "c.csv", "-o", tmp_path / "m.json") == 2
    assert ".tsv" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", "--reference-frame", "first", "-o", tmp_path / "m.json") == 2
    assert "late-mean" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", "--exclude-frames", "a,b", "-o", tmp_path / "m.json") == 2
    assert "frame indices" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", "--reference-frame", "40", "-o", tmp_path / "m.json", "-q") == 1
    assert "reference frame 40" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", "--reference-out", tmp_path / "r.dcm", "-o", tmp_path / "m.json") == 2
    assert ".nii" in error_line(capsys)
    assert run("estimate", sim / "pet.nii.gz", sim / "pet.nii.gz", "--start-s", "5", "-o", tmp_path / "m.json") == 2
    assert "apply to a series" in error_line(capsys)
    both = ("--reference-frame", "0", "--reference-image", sim / "pet.nii.gz")
    assert run("estimate", sim / "pet.nii.gz", *both, "-o", tmp_path / "m.json") == 2
    assert "give --reference-frame or --reference-image, not both" in error_line(capsys)
    assert not (tmp_path / "m.json").exists() and not (tmp_path / "s.nii.gz").exists()
