"""`gcomreg estimate` end to end, in-process: exit codes, messages, files."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.io.itk import read_itk_transform
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine

SIGMAS = ["--sigmas-vox", "0,1,2"]  # a short grid keeps the tests quick


@pytest.fixture()
def pair(tmp_path, smooth_pair):
    ref, mov = smooth_pair
    write_nifti(tmp_path / "ref.nii.gz", ref)
    write_nifti(tmp_path / "mov.nii.gz", mov)
    return tmp_path


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_estimate_writes_motion_file_and_table(pair, capsys, true_motion):
    code, out, err = run(["estimate", pair / "ref.nii.gz", pair / "mov.nii.gz", "-o", pair / "m.json", *SIGMAS], capsys)
    assert code == 0, err
    assert "Estimated motion" in out
    ms = read_motion_file(pair / "m.json")
    assert len(ms.frames) == 1 and ms.frames[0].method == "gcom"
    fr = json.loads((pair / "m.json").read_text())["frames"][0]
    assert set(fr) >= {"matrix", "center_mm", "rotation_deg", "translation_mm", "rmsd", "relative_rmsd", "gcom"}
    assert fr["gcom"]["sigma_vox"] in (0.0, 1.0, 2.0)
    assert np.abs(ms.frames[0].motion.matrix - true_motion.matrix)[:3, :3].max() < 0.02


def test_stdout_json_for_pipelines(pair, capsys):
    code, out, err = run(["estimate", pair / "ref.nii.gz", pair / "mov.nii.gz", "-o", "-", "--method", "pa"], capsys)
    assert code == 0, err
    doc = json.loads(out)  # nothing but the JSON on stdout
    assert doc["schema"] == "gcomreg-motion/1" and doc["frames"][0]["method"] == "pa"
    assert "Estimated motion" in err  # the table goes to stderr when stdout carries the JSON


def test_refine_itk_and_options(pair, capsys):
    code, out, err = run(
        [
            "estimate",
            pair / "ref.nii.gz",
            pair / "mov.nii.gz",
            "-o",
            pair / "m.json",
            "--refine",
            "--itk-out",
            pair / "t.tfm",
            "--points",
            "all",
            "--powers",
            "4",
            *SIGMAS,
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    assert out == ""
    ms = read_motion_file(pair / "m.json")
    fr = ms.frames[0]
    assert fr.method == "gcom+refine"
    assert fr.extra["gcom"]["powers"] == [1, 2, 3, 4]
    assert fr.extra["refine"]["objective_end"] <= fr.extra["refine"]["objective_start"]
    assert read_itk_transform(pair / "t.tfm").allclose(fr.motion, atol=1e-9)


def test_several_moving_images_and_itk_names(pair, capsys):
    inputs = [pair / "ref.nii.gz", pair / "mov.nii.gz", pair / "ref.nii.gz"]
    code, _, err = run(
        ["estimate", *inputs, "-o", pair / "m.json", "--method", "pa", "--itk-out", pair / "t.tfm", "-q"], capsys
    )
    assert code == 0, err
    ms = read_motion_file(pair / "m.json")
    assert [f.index for f in ms.frames] == [0, 1]
    assert (pair / "t_1.tfm").exists() and (pair / "t_2.tfm").exists()
    assert ms.frames[1].motion.allclose(ms.frames[1].motion.identity(), atol=1e-6)


def test_4d_reference_estimates_every_frame_against_frame_0(tmp_path, capsys, true_motion):
    ref = blob_phantom((40, 40, 40))
    mov = blob_phantom((40, 40, 40), motion=true_motion)
    write_nifti(tmp_path / "gates.nii.gz", [ref, mov, ref])
    code, _, err = run(
        ["estimate", tmp_path / "gates.nii.gz", "-o", tmp_path / "m.json", "--method", "pa", "-q"], capsys
    )
    assert code == 0, err
    ms = read_motion_file(tmp_path / "m.json")
    assert [f.index for f in ms.frames] == [0, 1, 2]
    assert ms.frames[0].method == "baseline"
    assert ms.frames[0].motion.allclose(ms.frames[0].motion.identity())
    assert np.abs(ms.frames[1].motion.matrix - true_motion.matrix).max() < 0.5


@pytest.mark.parametrize(
    ("make", "args", "message", "status"),
    [
        ("none", ["missing.nii.gz", "mov.nii.gz"], "no such file", 1),
        ("binary", ["bin.nii.gz", "bin.nii.gz"], "binary.*--method pa", 1),
        ("zero", ["zero.nii.gz", "mov.nii.gz"], "no positive voxel", 1),
        ("voxel", ["ref.nii.gz", "big.nii.gz"], "different voxel sizes", 1),
        ("none", ["ref.nii.gz"], "give MOVING images", 1),
        ("none", ["ref.nii.gz", "mov.nii.gz", "--sigmas-vox", "a:b"], "START:STOP:STEP", 2),
        ("none", ["ref.nii.gz", "mov.nii.gz", "--method", "icp"], "icp", 2),
    ],
)
def test_bad_input_one_error_line_nothing_written(pair, capsys, make, args, message, status):
    a = grid_affine((40, 40, 40), 4.0)
    if make == "binary":
        d = np.zeros((40, 40, 40), np.float32)
        d[10:20, 12:30, 8:15] = 5.0
        write_nifti(pair / "bin.nii.gz", Volume(d, a))
    elif make == "zero":
        write_nifti(pair / "zero.nii.gz", Volume(np.zeros((40, 40, 40), np.float32), a))
    elif make == "voxel":
        write_nifti(pair / "big.nii.gz", Volume(np.ones((40, 40, 40), np.float32), grid_affine((40, 40, 40), 5.0)))
    code, _, err = run(
        ["estimate", *[pair / x if x.endswith(".nii.gz") else x for x in args], "-o", pair / "m.json"], capsys
    )
    assert code == status
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("Warning:")]
    assert len(lines) == 1 and lines[0].startswith("Error:"), err
    assert __import__("re").search(message, lines[0]), lines[0]
    assert "Traceback" not in err
    assert not (pair / "m.json").exists()
    assert not [p for p in pair.iterdir() if ".tmp" in p.name]


def test_warnings_are_one_line_each(pair, capsys, smooth_pair):
    ref, _ = smooth_pair
    d = ref.data.copy()
    d[:, :, 0] = d.max()
    write_nifti(pair / "edge.nii.gz", ref.with_data(d))
    code, _, err = run(
        ["estimate", pair / "edge.nii.gz", pair / "mov.nii.gz", "-o", pair / "m.json", "--method", "pa", "-q"], capsys
    )
    assert code == 0
    warn = [ln for ln in err.splitlines() if ln.startswith("Warning:")]
    assert any("edge of the field of view" in w for w in warn)
    assert len(warn) == len(set(warn))


@pytest.mark.slow
def test_console_script_exit_status(pair):
    # The installed entry point, in a real subprocess: non-zero status and one Error: line.
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcomreg.cli.main",
            "estimate",
            str(pair / "nope.nii"),
            str(pair / "mov.nii.gz"),
            "-o",
            str(pair / "m.json"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    assert r.stderr.startswith("Error:") and "Traceback" not in r.stderr
