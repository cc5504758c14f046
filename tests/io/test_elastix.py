"""elastix TransformParameters export: transformix lands the moving image on the reference grid."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from gcomreg.errors import FileFormatError
from gcomreg.io.elastix import read_elastix_transform, write_elastix_transform
from gcomreg.io.nifti import read_nifti_series, write_nifti
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample_onto, resample_volume
from gcomreg.volume import grid_points_mm, voxel_to_world
from tests.helpers.phantoms import blob_phantom, grid_affine
from tests.helpers.tools import require_tool

TRUTH = RigidMotion.from_euler((4.0, 12.0, -6.0), translation_mm=(9.0, -6.0, 5.0))


def test_elastix_round_trip(tmp_path):
    ref = blob_phantom((20, 22, 24), affine=grid_affine((20, 22, 24), 4.0, oblique_deg=(3, -7, 20), flip=True))
    write_elastix_transform(tmp_path / "tp.txt", TRUTH, ref)
    text = (tmp_path / "tp.txt").read_text()
    assert '(Transform "EulerTransform")' in text and "(Size 20 22 24)" in text
    assert read_elastix_transform(tmp_path / "tp.txt").allclose(TRUTH, atol=1e-8)


def test_elastix_default_euler_order_is_read(tmp_path):
    # An elastix file without ComputeZYX uses itk::Euler3DTransform's R = Rz·Rx·Ry.
    rx, ry, rz = 0.1, -0.2, 0.3
    (tmp_path / "tp.txt").write_text(
        '(Transform "EulerTransform")\n(NumberOfParameters 6)\n'
        f"(TransformParameters {rx} {ry} {rz} 1 2 3)\n(CenterOfRotationPoint 0 0 0)\n"
    )
    m = read_elastix_transform(tmp_path / "tp.txt")
    c, s = np.cos, np.sin
    rxm = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    rym = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    rzm = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    f = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(m.matrix[:3, :3], f @ (rzm @ rxm @ rym) @ f, atol=1e-12)
    np.testing.assert_allclose(m.matrix[:3, 3], f @ [1, 2, 3], atol=1e-12)


@pytest.mark.parametrize("text", ['(Transform "AffineTransform")\n', '(Transform "EulerTransform")\n'])
def test_elastix_bad_files(tmp_path, text):
    (tmp_path / "tp.txt").write_text(text)
    with pytest.raises(FileFormatError):
        read_elastix_transform(tmp_path / "tp.txt")


@pytest.mark.parametrize("flip", [False, True], ids=["ras-grid", "oblique-lps-like-grid"])
def test_transformix_lands_moving_on_reference(tmp_path, flip):
    exe = require_tool("transformix")
    ref_shape, mov_shape = (28, 26, 24), (24, 28, 26)
    ref_aff = grid_affine(ref_shape, 4.0, oblique_deg=(0.0, 8.0, -5.0) if flip else (0, 0, 0), flip=flip)
    mov_aff = grid_affine(mov_shape, 3.5, oblique_deg=(6.0, 0.0, 4.0))  # another grid
    ref = blob_phantom(ref_shape, affine=ref_aff)
    mov = blob_phantom(mov_shape, affine=mov_aff, motion=TRUTH)
    write_nifti(tmp_path / "mov.nii.gz", mov)
    write_elastix_transform(tmp_path / "tp.txt", TRUTH, ref)
    (tmp_path / "out").mkdir()
    subprocess.run(
        [exe, "-in", str(tmp_path / "mov.nii.gz"), "-tp", str(tmp_path / "tp.txt"), "-out", str(tmp_path / "out")],
        check=True,
        capture_output=True,
    )
    (landed,) = read_nifti_series(tmp_path / "out" / "result.nii.gz")
    assert landed.shape == ref_shape
    np.testing.assert_allclose(landed.affine, ref_aff, atol=1e-3)
    ours = resample_volume(
        mov.data,
        moving_affine=mov_aff,
        reference_shape=ref_shape,
        reference_affine=ref_aff,
        motion=TRUTH,
        interp="linear",
    )
    # Compare where M·x falls at least one voxel inside the moving grid (the two tools treat
    # the half-voxel rim at the edge of the field of view differently).
    world = grid_points_mm(ref)
    mijk = voxel_to_world(np.linalg.inv(mov_aff), TRUTH.apply(world))
    inner = np.all((mijk >= 1) & (mijk <= np.array(mov_shape) - 2), axis=1).reshape(ref_shape)
    assert inner.mean() > 0.3
    peak = float(ref.data.max())
    assert np.abs(landed.data[inner] - ours[inner]).max() < 1e-3 * peak
    assert np.abs(landed.data[inner] - ref.data[inner]).max() < 0.2 * peak
    # The inverse motion (wrong direction) does not land it.
    write_elastix_transform(tmp_path / "bad.txt", TRUTH.inverse(), ref)
    subprocess.run(
        [exe, "-in", str(tmp_path / "mov.nii.gz"), "-tp", str(tmp_path / "bad.txt"), "-out", str(tmp_path / "out")],
        check=True,
        capture_output=True,
    )
    (bad,) = read_nifti_series(tmp_path / "out" / "result.nii.gz")
    assert np.abs(bad.data[inner] - ref.data[inner]).max() > 0.5 * peak


def test_estimate_elastix_out_then_transformix(tmp_path, smooth_pair):
    from gcomreg.cli.main import main
    from gcomreg.io.motionfile import read_motion_file

    exe = require_tool("transformix")
    ref, mov = smooth_pair
    ref_p, mov_p, tp = tmp_path / "ref.nii.gz", tmp_path / "mov.nii.gz", tmp_path / "tp.txt"
    write_nifti(ref_p, ref)
    write_nifti(mov_p, mov)
    args = ["estimate", ref_p, mov_p, "-o", tmp_path / "m.json", "--method", "pa", "-q", "--elastix-out", tp]
    code = main([str(a) for a in args])
    assert code == 0
    est = read_motion_file(tmp_path / "m.json").frames[0].motion
    assert read_elastix_transform(tp).allclose(est, atol=1e-7)
    subprocess.run(
        [exe, "-in", str(mov_p), "-tp", str(tp), "-out", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    (landed,) = read_nifti_series(tmp_path / "result.nii.gz")
    ours = resample_onto(mov, ref, motion=est, interp="linear")
    inner = (slice(6, -6),) * 3
    assert np.abs(landed.data[inner] - ours[inner]).max() < 1e-3 * float(ref.data.max())
