"""DICOM through the whole pipeline: simulate → project (NM TOMO) → reconstruct → estimate → sum."""

from __future__ import annotations

import subprocess

import numpy as np

from gcomreg.cli.main import main
from gcomreg.io.images import read_volume
from tests.helpers.tools import require_tool


def run(args, capsys):
    code = main([str(a) for a in args])
    _, err = capsys.readouterr()
    assert code == 0, err


def test_dicom_end_to_end(tmp_path, capsys):
    d = tmp_path
    for k in (1, 2):
        run(
            [
                "simulate",
                "phantom",
                "mcat",
                "-o",
                d / f"ph{k}",
                "--size",
                "24",
                "--position",
                k,
                "--format",
                "dicom",
                "-q",
            ],
            capsys,
        )
        assert (d / f"ph{k}" / "activity.dcm").exists()
        run(
            [
                "simulate",
                "project",
                d / f"ph{k}" / "activity.dcm",
                "--mu",
                d / f"ph{k}" / "mu.dcm",
                "--heart",
                d / f"ph{k}" / "heart.dcm",
                "--views",
                "16",
                "--counts-heart",
                "1M",
                "--noise-free",
                "-o",
                d / f"proj{k}.dcm",
                "-q",
            ],
            capsys,
        )
        run(
            [
                "reconstruct",
                d / f"proj{k}.dcm",
                "--mu",
                d / f"ph{k}" / "mu.dcm",
                "--iterations",
                "2",
                "--subsets",
                "4",
                "-o",
                d / f"recon{k}.dcm",
                "-q",
            ],
            capsys,
        )
    # The DICOM reconstruction equals the NIfTI one to 16-bit quantisation.
    run(
        [
            "reconstruct",
            d / "proj1.dcm",
            "--mu",
            d / "ph1" / "mu.dcm",
            "--iterations",
            "2",
            "--subsets",
            "4",
            "-o",
            d / "recon1.nii.gz",
            "-q",
        ],
        capsys,
    )
    a, b = read_volume(d / "recon1.dcm"), read_volume(d / "recon1.nii.gz")
    np.testing.assert_allclose(a.affine, b.affine, atol=1e-3)
    assert np.abs(a.data - b.data).max() <= b.data.max() / 65535 * 0.51 + 1e-6
    run(["estimate", d / "recon1.dcm", d / "recon2.dcm", "-o", d / "m.json", "--method", "pa", "-q"], capsys)
    run(["sum", d / "recon1.dcm", d / "recon2.dcm", "--motion", d / "m.json", "-o", d / "sum.dcm", "-q"], capsys)
    tool = require_tool("dciodvfy")
    for f in ("recon1.dcm", "sum.dcm", "proj1.dcm", "ph1/activity.dcm"):
        r = subprocess.run([tool, str(d / f)], capture_output=True, text=True)
        assert "Error" not in (r.stdout + r.stderr), (f, r.stderr[-2000:])
