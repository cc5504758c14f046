"""``gcomreg convert``: NIfTI ↔ DICOM for images and projections, error policy, no half outputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydicom
import pytest
from pydicom.data import get_testdata_file

from gcomreg.cli.main import main
from gcomreg.geometry import AcquisitionGeometry, ProjectionData, orbit
from gcomreg.io.images import read_projection_file, read_series, read_volume
from gcomreg.io.nifti import write_nifti
from gcomreg.io.projections import write_projections
from tests.helpers.dicom import write_mr_series
from tests.helpers.phantoms import blob_phantom, grid_affine

SHAPE = (12, 10, 8)


def _nifti(tmp_path: Path, frames: int = 1) -> Path:
    a = grid_affine(SHAPE, 3.0, oblique_deg=(5.0, 10.0, -20.0))
    vols = [
        blob_phantom(SHAPE, affine=a).with_data(blob_phantom(SHAPE, affine=a).data * (k + 1)) for k in range(frames)
    ]
    return write_nifti(tmp_path / "img.nii.gz", vols if frames > 1 else vols[0])


def test_image_round_trip_with_like(tmp_path: Path, capsys) -> None:
    src = tmp_path / "img.nii.gz"
    _nifti(tmp_path)
    ct = get_testdata_file("CT_small.dcm")
    assert (
        main(
            [
                "convert",
                str(src),
                str(tmp_path / "img.dcm"),
                "--like",
                ct,
                "--series-description",
                "test recon",
            ]
        )
        == 0
    )
    assert "image, 1 volume(s)" in capsys.readouterr().err
    ds = pydicom.dcmread(str(tmp_path / "img.dcm"))
    assert ds.PatientID == pydicom.dcmread(ct).PatientID and ds.SeriesDescription == "test recon"
    assert main(["convert", str(tmp_path / "img.dcm"), str(tmp_path / "back.nii.gz"), "-q"]) == 0
    a, b = read_volume(src), read_volume(tmp_path / "back.nii.gz")
    np.testing.assert_allclose(b.affine, a.affine, atol=1e-6)
    assert np.abs(b.data - a.data).max() <= float(ds.RescaleSlope) / 2 + float(a.data.max()) * 2.0**-23


def test_series_to_folder_and_back(tmp_path: Path) -> None:
    src = tmp_path / "img.nii.gz"
    _nifti(tmp_path, frames=3)
    assert main(["convert", str(src), str(tmp_path / "gates"), "-q"]) == 0
    assert len(list((tmp_path / "gates").glob("*.dcm"))) == 3
    assert main(["convert", str(tmp_path / "gates"), str(tmp_path / "back.nii.gz"), "-q"]) == 0
    assert len(read_series(tmp_path / "back.nii.gz")) == 3


def test_projections_round_trip(tmp_path: Path) -> None:
    angles, head = orbit(n_views=6, arc_deg=180.0)
    g = AcquisitionGeometry(angles_deg=angles, radius_mm=(210.0,), head=head, n_u=8, n_v=6, bin_mm=5.0)
    counts = np.random.default_rng(50).poisson(20.0, (6, 8, 6)).astype(np.float32)
    write_projections(tmp_path / "p.nii.gz", ProjectionData(g, {"photopeak": counts}))
    assert main(["convert", str(tmp_path / "p.nii.gz"), str(tmp_path / "p.dcm"), "-q"]) == 0
    assert list(pydicom.dcmread(str(tmp_path / "p.dcm")).ImageType)[2] == "TOMO"
    assert main(["convert", str(tmp_path / "p.dcm"), str(tmp_path / "q.nii.gz"), "-q"]) == 0
    back = read_projection_file(tmp_path / "q.nii.gz")
    np.testing.assert_array_equal(back.photopeak, counts)
    np.testing.assert_allclose(back.geometry.angles_deg, angles, atol=1e-9)


def test_two_series_folder_is_one_error_line(tmp_path: Path, capsys) -> None:
    stored = np.zeros((2, 4, 4), dtype=np.uint16)
    pos = [np.zeros(3), np.array([0, 0, 2.0])]
    for name, number in (("a", 1), ("b", 2)):
        write_mr_series(
            tmp_path / "in",
            stored,
            positions_lps=pos,
            iop=(1, 0, 0, 0, 1, 0),
            names=[f"{name}{k}.dcm" for k in range(2)],
            series_number=number,
        )
    assert main(["convert", str(tmp_path / "in"), str(tmp_path / "out.nii.gz")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("Error:") and "2 series" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out.nii.gz").exists()


def test_bad_output_and_missing_input(tmp_path: Path, capsys) -> None:
    src = tmp_path / "img.nii.gz"
    _nifti(tmp_path)
    assert main(["convert", str(src), str(tmp_path / "img.txt")]) == 1
    assert "unknown output format" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "nope.dcm"), str(tmp_path / "x.nii.gz")]) == 1  # a missing file: 1
    assert capsys.readouterr().err.startswith("Error:")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img.nii.gz"]


@pytest.mark.parametrize("name", ["rtdose.dcm", "MR_small.dcm"])
def test_third_party_dicom_to_nifti(tmp_path: Path, name: str) -> None:
    src = get_testdata_file(name)
    assert main(["convert", src, str(tmp_path / "x.nii.gz"), "-q"]) == 0
    np.testing.assert_allclose(read_volume(tmp_path / "x.nii.gz").affine, read_volume(src).affine)


def test_format_option(tmp_path: Path, capsys) -> None:
    src = _nifti(tmp_path)
    assert main(["convert", str(src), str(tmp_path / "out"), "--format", "dicom", "-q"]) == 0
    assert (tmp_path / "out" / "0001.dcm").exists()
    assert main(["convert", str(src), str(tmp_path / "x.dcm"), "--format", "nifti"]) == 1
    assert "NIfTI output needs" in capsys.readouterr().err
