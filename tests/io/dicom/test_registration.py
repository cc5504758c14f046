"""Motions as DICOM Spatial Registration: the direction of the stored matrix, round trips, and
an end-to-end check with SimpleITK resampling the moving image by the stored matrix alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.io.dicom import (
    DicomSource,
    RegisteredSeries,
    motions_from_registration,
    read_dicom_registration,
    write_dicom_image,
    write_dicom_registration,
)
from gcomreg.io.motionfile import read_motion_file
from gcomreg.motion import RigidMotion
from tests.helpers.phantoms import blob_phantom, grid_affine

SHAPE = (40, 40, 40)
MOTION = RigidMotion.from_euler((4.0, -6.0, 9.0), translation_mm=(5.0, -3.0, 4.0), center_mm=(2.0, 1.0, -3.0))


def _pair(tmp_path: Path, *, shared_frame: bool = False) -> tuple[Path, Path]:
    a = grid_affine(SHAPE, 4.0)
    ref = write_dicom_image(tmp_path / "ref.dcm", blob_phantom(SHAPE, affine=a))
    like = ref if shared_frame else None
    mov = write_dicom_image(tmp_path / "mov.dcm", blob_phantom(SHAPE, affine=a, motion=MOTION), like=like)
    return ref, mov


def _register(tmp_path: Path, ref: Path, mov: Path) -> Path:
    """``reg.dcm``: MOTION registering ``mov`` to ``ref``."""
    return write_dicom_registration(
        tmp_path / "reg.dcm",
        DicomSource.from_path(ref),
        [RegisteredSeries(DicomSource.from_path(mov), MOTION)],
    )


def _stored_matrix(ds: pydicom.Dataset) -> np.ndarray:
    """The 4×4 FrameOfReferenceTransformationMatrix of the moving item, as stored (LPS)."""
    item = ds.RegistrationSequence[1].MatrixRegistrationSequence[0].MatrixSequence[0]
    return np.array([float(v) for v in item.FrameOfReferenceTransformationMatrix]).reshape(4, 4)


def test_matrix_maps_moving_points_to_reference_points(tmp_path: Path) -> None:
    """PS3.3 C.20.2.1.1: the matrix maps item (moving) coordinates to registered (reference)
    coordinates, LPS. gcomreg's M maps reference x to moving M·x (RAS)."""
    ref, mov = _pair(tmp_path)
    reg = _register(tmp_path, ref, mov)
    ds = pydicom.dcmread(str(reg))
    t = _stored_matrix(ds)
    x_ras = np.array([[10.0, -20.0, 30.0], [-5.0, 7.0, 0.0], [0.0, 0.0, 0.0]])
    y_ras = MOTION.apply(x_ras)
    x_lps, y_lps = x_ras * [-1, -1, 1], y_ras * [-1, -1, 1]  # by hand, not through gcomreg
    np.testing.assert_allclose(y_lps @ t[:3, :3].T + t[:3, 3], x_lps, atol=1e-9)
    assert ds.FrameOfReferenceUID == pydicom.dcmread(str(ref)).FrameOfReferenceUID
    assert ds.RegistrationSequence[1].FrameOfReferenceUID == pydicom.dcmread(str(mov)).FrameOfReferenceUID
    assert ds.Modality == "REG"


def test_round_trip(tmp_path: Path) -> None:
    ref, mov = _pair(tmp_path)
    reg = _register(tmp_path, ref, mov)
    items = read_dicom_registration(reg)
    assert items[0].motion.allclose(RigidMotion.identity(), atol=1e-12)
    assert items[1].motion.allclose(MOTION, atol=1e-9)
    back = motions_from_registration(items, source=str(reg))
    assert len(back.frames) == 1 and back.frames[0].motion.allclose(MOTION, atol=1e-9)


def test_simpleitk_lands_the_moving_image_with_the_stored_matrix(tmp_path: Path) -> None:
    ref, mov = _pair(tmp_path)
    reg = _register(tmp_path, ref, mov)
    ds = pydicom.dcmread(str(reg))
    t = _stored_matrix(ds)
    # Resample samples the moving image at transform(reference point): moving = T⁻¹ · reference
    inv = np.linalg.inv(t)
    tx = sitk.AffineTransform(3)
    tx.SetMatrix(inv[:3, :3].ravel().tolist())
    tx.SetTranslation(inv[:3, 3].tolist())
    fixed, moving = sitk.ReadImage(str(ref)), sitk.ReadImage(str(mov))
    landed = sitk.GetArrayFromImage(sitk.Resample(moving, fixed, tx, sitk.sitkLinear, 0.0))
    target = sitk.GetArrayFromImage(fixed)
    inner = (slice(8, -8),) * 3
    before = np.sqrt(np.mean((sitk.GetArrayFromImage(moving) - target)[inner] ** 2))
    after = np.sqrt(np.mean((landed - target)[inner] ** 2))
    assert after < 0.1 * before


def test_shared_frame_of_reference_is_named_by_images(tmp_path: Path) -> None:
    ref, mov = _pair(tmp_path, shared_frame=True)
    reg = _register(tmp_path, ref, mov)
    ds = pydicom.dcmread(str(reg))
    item = ds.RegistrationSequence[1]
    assert "FrameOfReferenceUID" not in item
    assert item.ReferencedImageSequence[0].ReferencedSOPInstanceUID == pydicom.dcmread(str(mov)).SOPInstanceUID
    referenced = {r.ReferencedSOPInstanceUID for s in ds.ReferencedSeriesSequence for r in s.ReferencedInstanceSequence}
    assert len(referenced) == 2
    assert read_dicom_registration(reg)[1].motion.allclose(MOTION, atol=1e-9)


def test_estimate_on_dicom_then_convert_to_a_registration(tmp_path: Path, capsys) -> None:
    ref, mov = _pair(tmp_path)
    assert (
        main(
            [
                "estimate",
                str(ref),
                str(mov),
                "-o",
                str(tmp_path / "m.json"),
                "--method",
                "pa",
                "--quiet",
            ]
        )
        == 0
    )
    ms = read_motion_file(tmp_path / "m.json")
    assert ms.frames[0].motion.rotation_angle_deg == pytest.approx(MOTION.rotation_angle_deg, abs=1.0)
    assert main(["convert", str(tmp_path / "m.json"), str(tmp_path / "reg.dcm"), "-q"]) == 0
    items = read_dicom_registration(tmp_path / "reg.dcm")
    assert items[1].motion.allclose(ms.frames[0].motion, atol=1e-6)
    assert main(["convert", str(tmp_path / "reg.dcm"), str(tmp_path / "back.json"), "-q"]) == 0
    assert read_motion_file(tmp_path / "back.json").frames[0].motion.allclose(ms.frames[0].motion, atol=1e-6)


def test_a_reference_without_dicom_is_refused(tmp_path: Path, capsys) -> None:
    (tmp_path / "m.json").write_text(
        '{"schema": "gcomreg-motion/1", "reference": "ref.nii.gz", "frames": '
        '[{"moving": "mov.nii.gz", "matrix": [[1,0,0,1],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}'
    )
    assert main(["convert", str(tmp_path / "m.json"), str(tmp_path / "r.dcm")]) == 1
    assert "not a DICOM file or folder" in capsys.readouterr().err
    assert not (tmp_path / "r.dcm").exists()


def test_no_moving_series() -> None:
    with pytest.raises(InputError, match="no moving"):
        write_dicom_registration("x.dcm", DicomSource("1", "2", "3", (), pydicom.Dataset()), [])


def test_gated_series_motions_reference_each_gate(tmp_path: Path) -> None:
    a = grid_affine(SHAPE, 4.0)
    second = RigidMotion.from_euler((0.0, 0.0, -7.0), translation_mm=(-4.0, 2.0, 0.0))
    gates = write_dicom_image(
        tmp_path / "gates",
        [blob_phantom(SHAPE, affine=a, motion=m) for m in (RigidMotion.identity(), MOTION, second)],
    )
    motion_file = tmp_path / "m.json"
    assert main(["estimate", str(gates), "-o", str(motion_file), "--method", "pa", "--quiet"]) == 0
    assert main(["convert", str(motion_file), str(tmp_path / "reg.dcm"), "-q"]) == 0
    ds = pydicom.dcmread(str(tmp_path / "reg.dcm"))
    uids = [pydicom.dcmread(str(f)).SOPInstanceUID for f in sorted(gates.glob("*.dcm"))]
    items = ds.RegistrationSequence
    assert len(items) == 3  # the reference gate and the two others (the baseline is left out)
    assert items[0].ReferencedImageSequence[0].ReferencedSOPInstanceUID == uids[0]
    for k in (1, 2):
        assert "FrameOfReferenceUID" not in items[k]  # the same frame as the reference
        assert items[k].ReferencedImageSequence[0].ReferencedSOPInstanceUID == uids[k]
    got = read_dicom_registration(tmp_path / "reg.dcm")
    assert got[1].motion.rotation_angle_deg == pytest.approx(MOTION.rotation_angle_deg, abs=1.0)
    assert got[2].motion.rotation_angle_deg == pytest.approx(7.0, abs=1.0)
