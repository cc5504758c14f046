"""Motion files (gcomreg-motion/1) and ITK transform export, checked with SimpleITK."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcomreg.errors import FileFormatError
from gcomreg.io.itk import read_itk_transform, write_itk_transform
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample_volume
from tests.helpers.phantoms import blob_phantom, grid_affine


def test_motion_file_round_trip_and_views(tmp_path):
    m = RigidMotion.from_euler((1.0, 15.0, -2.0), translation_mm=(5.0, -3.0, 2.0), center_mm=(10, 20, 30))
    rec = MotionRecord(
        motion=m,
        index=0,
        moving="mov.nii.gz",
        method="gcom",
        center_mm=(10, 20, 30),
        rmsd=1.5,
        relative_rmsd=0.1,
        extra={"gcom": {"sigma_vox": 2.0, "powers": [1, 2, 3]}},
    )
    write_motion_file(tmp_path / "m.json", MotionSet(frames=[rec], reference="ref.nii.gz"))
    raw = json.loads((tmp_path / "m.json").read_text())
    assert raw["schema"] == "gcomreg-motion/1"
    fr = raw["frames"][0]
    np.testing.assert_allclose(fr["rotation_deg"], [1.0, 15.0, -2.0], atol=1e-9)
    np.testing.assert_allclose(fr["translation_mm"], [5.0, -3.0, 2.0], atol=1e-9)
    back = read_motion_file(tmp_path / "m.json")
    assert back.frames[0].motion.allclose(m, atol=1e-12)
    assert back.frames[0].extra["gcom"]["powers"] == [1, 2, 3]
    assert back.reference == "ref.nii.gz"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "not a readable JSON"),
        ('{"schema": "other/1", "frames": []}', "schema"),
        ('{"schema": "gcomreg-motion/1", "frames": []}', "non-empty"),
        ('{"schema": "gcomreg-motion/1", "frames": [{"index": 0}]}', "no 'matrix'"),
        (
            '{"schema": "gcomreg-motion/1", "frames": [{"matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}',
            "bad matrix",
        ),
    ],
)
def test_bad_motion_files(tmp_path, content, message):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(FileFormatError, match=message):
        read_motion_file(p)


def test_itk_text_round_trip(tmp_path):
    m = RigidMotion.from_euler((5.0, -10.0, 20.0), translation_mm=(3.0, 4.0, -5.0), center_mm=(1, 2, 3))
    write_itk_transform(tmp_path / "t.tfm", m)
    assert read_itk_transform(tmp_path / "t.tfm").allclose(m, atol=1e-9)


@pytest.mark.parametrize("flip", [False, True], ids=["ras-grid", "lps-like-grid"])
def test_simpleitk_resample_lands_moving_on_reference(tmp_path, flip):
    sitk = pytest.importorskip("SimpleITK")
    shape = (40, 40, 40)
    affine = grid_affine(shape, 4.0, oblique_deg=(0.0, 8.0, -5.0), flip=flip)
    truth = RigidMotion.from_euler((4.0, 12.0, -6.0), translation_mm=(9.0, -6.0, 5.0))
    ref = blob_phantom(shape, affine=affine)
    mov = blob_phantom(shape, affine=affine, motion=truth)
    write_nifti(tmp_path / "ref.nii.gz", ref)
    write_nifti(tmp_path / "mov.nii.gz", mov)
    write_itk_transform(tmp_path / "t.tfm", truth)
    fixed = sitk.ReadImage(str(tmp_path / "ref.nii.gz"))
    moving = sitk.ReadImage(str(tmp_path / "mov.nii.gz"))
    out = sitk.Resample(moving, fixed, sitk.ReadTransform(str(tmp_path / "t.tfm")), sitk.sitkLinear, 0.0)
    landed = sitk.GetArrayFromImage(out).transpose(2, 1, 0)  # sitk arrays are (k, j, i)
    inner = (slice(6, -6),) * 3
    # Identical (to float32 round-off) to gcomreg's own resampling with the same motion ...
    ours = resample_volume(
        mov.data, moving_affine=affine, reference_shape=shape, reference_affine=affine, motion=truth, interp="linear"
    )
    assert np.abs(landed[inner] - ours[inner]).max() < 1e-5 * ref.data.max()
    # ... and on the reference up to trilinear interpolation error of this small-blob phantom.
    err = np.abs(landed[inner] - ref.data[inner]).max() / ref.data.max()
    unmoved = np.abs(mov.data[inner] - ref.data[inner]).max() / ref.data.max()
    assert err < 0.15, err
    assert unmoved > 0.5  # the check would catch a wrong direction
    # The inverse transform (wrong direction) must not land it.
    bad = sitk.Resample(moving, fixed, sitk.ReadTransform(str(tmp_path / "t.tfm")).GetInverse(), sitk.sitkLinear, 0.0)
    bad_err = np.abs(sitk.GetArrayFromImage(bad).transpose(2, 1, 0)[inner] - ref.data[inner]).max()
    assert bad_err / ref.data.max() > 0.5
