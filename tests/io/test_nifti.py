"""NIfTI reading and writing: affines (oblique, flipped), 4-D series, bad files, atomicity."""

from __future__ import annotations

import gzip
import os

import nibabel as nib
import numpy as np
import pytest

from gcomreg.errors import FileFormatError
from gcomreg.io.images import read_series, read_volume, write_image
from gcomreg.io.nifti import write_nifti
from gcomreg.volume import Volume
from tests.helpers.phantoms import grid_affine


@pytest.mark.parametrize(
    "affine",
    [
        grid_affine((8, 9, 10), 3.0),
        grid_affine((8, 9, 10), 2.5, oblique_deg=(12.0, -7.0, 25.0)),
        grid_affine((8, 9, 10), 2.0, flip=True),  # LPS-like: i and j axes point to -x and -y
    ],
    ids=["axis-aligned", "oblique", "flipped"],
)
def test_round_trip_keeps_data_and_affine(tmp_path, affine):
    rng = np.random.default_rng(0)
    vol = Volume(rng.random((8, 9, 10), dtype=np.float32), affine)
    path = write_nifti(tmp_path / "a.nii.gz", vol)
    back = read_volume(path)
    np.testing.assert_array_equal(back.data, vol.data)
    np.testing.assert_allclose(back.affine, affine, atol=1e-5)
    img = nib.load(str(path))
    assert img.get_data_dtype() == np.float32
    assert int(img.header["qform_code"]) == 1 and int(img.header["sform_code"]) == 1
    np.testing.assert_allclose(img.get_qform(), affine, atol=1e-4)
    np.testing.assert_allclose(img.get_sform(), affine, atol=1e-5)


def test_series_round_trip(tmp_path):
    a = grid_affine((6, 6, 6), 4.0)
    frames = [Volume(np.full((6, 6, 6), float(t + 1), np.float32), a) for t in range(3)]
    write_image(tmp_path / "s.nii", frames)
    back = read_series(tmp_path / "s.nii")
    assert [float(f.data.mean()) for f in back] == [1.0, 2.0, 3.0]
    with pytest.raises(FileFormatError, match="expected a 3-D image, got 3 frames"):
        read_volume(tmp_path / "s.nii")


def test_unreadable_file(tmp_path):
    p = tmp_path / "bad.nii.gz"
    p.write_bytes(gzip.compress(b"not a nifti file at all" * 20))
    with pytest.raises(FileFormatError, match="cannot read as NIfTI"):
        read_volume(p)
    with pytest.raises(FileFormatError, match="no such file"):
        read_volume(tmp_path / "missing.nii.gz")
    with pytest.raises(FileFormatError, match="unknown image format"):
        (tmp_path / "x.png").write_bytes(b"x")
        read_volume(tmp_path / "x.png")


def test_wrong_dimensionality(tmp_path):
    nib.save(nib.Nifti1Image(np.ones((4, 5), np.float32), np.eye(4)), str(tmp_path / "2d.nii"))
    with pytest.raises(FileFormatError, match="3-D or 4-D"):
        read_volume(tmp_path / "2d.nii")


def test_nan_and_inf_refused(tmp_path):
    d = np.ones((4, 4, 4), np.float32)
    d[1, 2, 3] = np.nan
    d[0, 0, 0] = np.inf
    nib.save(nib.Nifti1Image(d, np.eye(4)), str(tmp_path / "nan.nii"))
    with pytest.raises(FileFormatError, match="2 voxel"):
        read_volume(tmp_path / "nan.nii")


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    vol = Volume(np.ones((4, 4, 4), np.float32), np.eye(4))
    target = tmp_path / "out.nii.gz"

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(nib, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        write_nifti(target, vol)
    assert os.listdir(tmp_path) == []


def test_volume_validation():
    with pytest.raises(ValueError, match="3-D"):
        Volume(np.ones((4, 4), np.float32), np.eye(4))
    with pytest.raises(ValueError, match="singular"):
        Volume(np.ones((4, 4, 4), np.float32), np.zeros((4, 4)))
