"""`gcomreg motion invert|compose|export`, and the ITK/ANTs .mat transform (checked with SimpleITK)."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import FileFormatError
from gcomreg.io.itk import read_itk_mat, read_itk_transform, write_itk_mat
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample_volume
from tests.helpers.phantoms import blob_phantom, grid_affine

A = RigidMotion.from_euler((4.0, 12.0, -6.0), translation_mm=(9.0, -6.0, 5.0), center_mm=(3, 1, -2))
B = RigidMotion.from_euler((-7.0, 2.0, 10.0), translation_mm=(-2.0, 4.0, 1.0))


def motion_file(path, motions):
    write_motion_file(
        path,
        MotionSet(
            frames=[
                MotionRecord(motion=m, index=k, moving=f"m{k}.nii.gz", center_mm=(1.0, 2.0, 3.0))
                for k, m in enumerate(motions)
            ],
            reference="ref.nii.gz",
        ),
    )
    return path


def run(args, capsys):
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def test_invert_and_compose(tmp_path, capsys):
    motion_file(tmp_path / "a.json", [A, B])
    motion_file(tmp_path / "b.json", [B])
    assert run(["motion", "invert", tmp_path / "a.json", "-o", tmp_path / "inv.json"], capsys)[0] == 0
    inv = read_motion_file(tmp_path / "inv.json")
    assert inv.frames[0].motion.allclose(A.inverse(), atol=1e-12)
    assert inv.frames[1].motion.allclose(B.inverse(), atol=1e-12)
    np.testing.assert_allclose(inv.frames[0].center_mm, A.apply([1.0, 2.0, 3.0]), atol=1e-9)
    # compose: first applied first; the one-frame file pairs with both frames
    assert (
        run(["motion", "compose", tmp_path / "a.json", tmp_path / "b.json", "-o", tmp_path / "c.json"], capsys)[0] == 0
    )
    c = read_motion_file(tmp_path / "c.json")
    p = np.array([[10.0, -20.0, 5.0]])
    np.testing.assert_allclose(c.frames[0].motion.apply(p), B.apply(A.apply(p)), atol=1e-9)
    np.testing.assert_allclose(c.frames[1].motion.apply(p), B.apply(B.apply(p)), atol=1e-9)
    # a motion composed with its inverse is the identity
    assert (
        run(["motion", "compose", tmp_path / "a.json", tmp_path / "inv.json", "-o", tmp_path / "i.json"], capsys)[0]
        == 0
    )
    for fr in read_motion_file(tmp_path / "i.json").frames:
        assert fr.motion.allclose(RigidMotion.identity(), atol=1e-9)


def test_motion_errors(tmp_path, capsys):
    motion_file(tmp_path / "a.json", [A, B])
    motion_file(tmp_path / "c.json", [A, B, A])
    code, err = run(["motion", "compose", tmp_path / "a.json", tmp_path / "c.json", "-o", tmp_path / "x.json"], capsys)
    assert code == 1 and err.startswith("Error:") and "pair 2 frames with 3" in err
    assert not (tmp_path / "x.json").exists()
    code, err = run(["motion", "invert", tmp_path / "a.json", "--frame", "5", "-o", tmp_path / "x.json"], capsys)
    assert code == 1 and "out of range" in err
    code, err = run(["motion", "export", tmp_path / "a.json", "--elastix-out", tmp_path / "tp.txt"], capsys)
    assert code == 2 and "--reference" in err
    code, err = run(["motion", "export", tmp_path / "a.json", "--ants-out", tmp_path / "a.txt"], capsys)
    assert code == 2


def test_itk_mat_round_trip_and_bad_file(tmp_path):
    write_itk_mat(tmp_path / "t.mat", A)
    assert read_itk_mat(tmp_path / "t.mat").allclose(A, atol=1e-12)
    (tmp_path / "bad.mat").write_bytes(b"not a mat file at all")
    with pytest.raises(FileFormatError):
        read_itk_mat(tmp_path / "bad.mat")
    with pytest.raises(FileFormatError):
        write_itk_mat(tmp_path / "t.tfm", A)


def test_export_ants_mat_read_by_simpleitk_lands_moving(tmp_path, capsys):
    sitk = pytest.importorskip("SimpleITK")
    shape = (24, 24, 24)
    affine = grid_affine(shape, 4.0, oblique_deg=(0.0, 8.0, -5.0), flip=True)
    ref = blob_phantom(shape, affine=affine)
    mov = blob_phantom(shape, affine=affine, motion=A)
    write_nifti(tmp_path / "ref.nii.gz", ref)
    write_nifti(tmp_path / "mov.nii.gz", mov)
    motion_file(tmp_path / "a.json", [B, A])
    code, err = run(
        [
            "motion",
            "export",
            tmp_path / "a.json",
            "--frame",
            "1",
            "--ants-out",
            tmp_path / "a.mat",
            "--itk-out",
            tmp_path / "a.tfm",
            "--elastix-out",
            tmp_path / "tp.txt",
            "--reference",
            tmp_path / "ref.nii.gz",
        ],
        capsys,
    )
    assert code == 0, err
    assert read_itk_transform(tmp_path / "a.tfm").allclose(A, atol=1e-9)
    tx = sitk.ReadTransform(str(tmp_path / "a.mat"))
    out = sitk.Resample(
        sitk.ReadImage(str(tmp_path / "mov.nii.gz")),
        sitk.ReadImage(str(tmp_path / "ref.nii.gz")),
        tx,
        sitk.sitkLinear,
        0.0,
    )
    landed = sitk.GetArrayFromImage(out).transpose(2, 1, 0)
    ours = resample_volume(
        mov.data, moving_affine=affine, reference_shape=shape, reference_affine=affine, motion=A, interp="linear"
    )
    inner = (slice(5, -5),) * 3
    peak = float(ref.data.max())
    assert np.abs(landed[inner] - ours[inner]).max() < 1e-5 * peak
    assert np.abs(mov.data[inner] - ref.data[inner]).max() > 0.5 * peak  # the motion matters
    # several frames without --frame: one file per frame
    code, err = run(["motion", "export", tmp_path / "a.json", "--ants-out", tmp_path / "f.mat"], capsys)
    assert code == 0, err
    assert read_itk_mat(tmp_path / "f_0.mat").allclose(B, atol=1e-12)
    assert read_itk_mat(tmp_path / "f_1.mat").allclose(A, atol=1e-12)
