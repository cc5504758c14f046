"""Every kind of DICOM file gcomreg writes passes dciodvfy without errors, dcmdump reads it,
and SimpleITK places written volumes exactly where it places the NIfTI of the same data."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk
from pydicom.data import get_testdata_file

from gcomreg.geometry import PHOTOPEAK, AcquisitionGeometry, EnergyWindow, ProjectionData, orbit
from gcomreg.io.dicom import (
    DicomSource,
    RegisteredSeries,
    write_dicom_image,
    write_dicom_projections,
    write_dicom_registration,
)
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import RigidMotion
from tests.helpers.dicom import dciodvfy, require_tool
from tests.helpers.phantoms import blob_phantom, grid_affine

SHAPE = (16, 12, 10)

#: pydicom warns (UserWarning) about values that break their VR: none may occur here
pytestmark = pytest.mark.filterwarnings("error::UserWarning")

#: The warnings dciodvfy may give on gcomreg's files, and why they are accepted:
ACCEPTED_WARNINGS = (
    # no template: the patient and study are unknown, so these type 2 attributes are empty
    "needed to build DICOMDIR - Patient ID",
    "needed to build DICOMDIR - Study ID",
    # Laterality (type 2C) is empty = unknown when the body part is not known
    "attribute <Laterality>",
    # the NM IOD has no Rescale Slope / Intercept; gcomreg writes them so counts survive 16 bits
    "(0x0028,0x1052) DS Rescale Intercept",
    "(0x0028,0x1053) DS Rescale Slope",
    "this is a Standard Extended SOP Class",
)


def _check(path: Path) -> None:
    errors, warnings = dciodvfy(path)
    assert errors == [], "\n".join(errors)
    unexpected = [w for w in warnings if not any(a in w for a in ACCEPTED_WARNINGS)]
    assert unexpected == [], "\n".join(unexpected)
    exe = require_tool("dcmdump")
    res = subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "(0008,0016)" in res.stdout and "(0008,0018)" in res.stdout


def _volume(oblique=(0.0, 0.0, 0.0), flip=False, scale=500.0):
    v = blob_phantom(SHAPE, affine=grid_affine(SHAPE, 3.0, oblique_deg=oblique, flip=flip))
    return v.with_data(v.data * scale)


def _projections(*, heads: int, windows: int, clockwise: bool = False) -> ProjectionData:
    angles, head = orbit(n_views=6, arc_deg=90 if heads == 2 else 180, heads=heads, start_deg=10.0)
    if clockwise:
        angles = tuple((20.0 - a) % 360.0 for a in angles)
    wins = (PHOTOPEAK, EnergyWindow("scatter_lower", 120.0, 14.0))[:windows]
    g = AcquisitionGeometry(angles_deg=angles, radius_mm=(230.0,), head=head, n_u=10, n_v=8, bin_mm=4.8, windows=wins)
    rng = np.random.default_rng(30)
    return ProjectionData(g, {w.name: rng.poisson(30.0, (g.n_views, 10, 8)).astype(np.float32) for w in wins})


def test_nm_recon_tomo_passes_dciodvfy(tmp_path: Path) -> None:
    _check(write_dicom_image(tmp_path / "plain.dcm", _volume(oblique=(10, 20, 30))))


def test_nm_recon_tomo_from_templates_passes_dciodvfy(tmp_path: Path) -> None:
    ct = get_testdata_file("CT_small.dcm")
    _check(write_dicom_image(tmp_path / "like_ct.dcm", _volume(), like=ct))
    nm = write_dicom_projections(tmp_path / "proj.dcm", _projections(heads=1, windows=1))
    _check(write_dicom_image(tmp_path / "like_nm.dcm", _volume(), like=nm))


def test_nm_recon_series_folder_passes_dciodvfy(tmp_path: Path) -> None:
    out = write_dicom_image(tmp_path / "gates", [_volume(scale=s) for s in (1.0, 3.0)])
    for f in sorted(out.glob("*.dcm")):
        _check(f)


@pytest.mark.parametrize(("heads", "windows", "clockwise"), [(1, 1, False), (2, 2, False), (2, 1, True)])
def test_nm_tomo_passes_dciodvfy(tmp_path: Path, heads: int, windows: int, clockwise: bool) -> None:
    _check(write_dicom_projections(tmp_path / "p.dcm", _projections(heads=heads, windows=windows, clockwise=clockwise)))


def test_spatial_registration_passes_dciodvfy(tmp_path: Path) -> None:
    ref = write_dicom_image(tmp_path / "ref.dcm", _volume())
    other = write_dicom_image(tmp_path / "other.dcm", _volume())  # its own frame of reference
    same = write_dicom_image(tmp_path / "same", [_volume(), _volume()], like=ref)  # shares it
    m = RigidMotion.from_euler((3.0, -2.0, 5.0), translation_mm=(1.0, 2.0, -3.0))
    reg = write_dicom_registration(
        tmp_path / "reg.dcm",
        DicomSource.from_path(ref),
        [
            RegisteredSeries(DicomSource.from_path(other), m),
            RegisteredSeries(DicomSource.from_path(same), m.inverse(), volume=1),
        ],
    )
    _check(reg)


@pytest.mark.parametrize(
    ("oblique", "flip"),
    [
        ((0.0, 0.0, 0.0), False),
        ((15.0, -10.0, 35.0), False),
        ((0.0, 0.0, 0.0), True),
        ((-20.0, 5.0, 120.0), True),
    ],
    ids=["axial", "oblique", "flipped", "oblique-flipped"],
)
def test_simpleitk_places_dicom_like_nifti(tmp_path: Path, oblique, flip) -> None:
    vol = _volume(oblique=oblique, flip=flip)
    write_nifti(tmp_path / "v.nii.gz", vol)
    write_dicom_image(tmp_path / "v.dcm", vol)
    a = sitk.ReadImage(str(tmp_path / "v.dcm"))
    b = sitk.ReadImage(str(tmp_path / "v.nii.gz"))
    assert a.GetSize() == b.GetSize()
    np.testing.assert_allclose(a.GetOrigin(), b.GetOrigin(), atol=1e-4)
    np.testing.assert_allclose(a.GetSpacing(), b.GetSpacing(), atol=1e-5)
    np.testing.assert_allclose(a.GetDirection(), b.GetDirection(), atol=1e-6)
    top = float(vol.data.max())
    np.testing.assert_allclose(
        sitk.GetArrayFromImage(a),
        sitk.GetArrayFromImage(b),
        rtol=0,
        atol=top / 65535 / 2 * 1.0001 + top * 2.0**-23,
    )


def test_pet_slices_pass_dciodvfy_and_simpleitk_places_them(tmp_path: Path) -> None:
    vol = _volume(oblique=(10.0, -5.0, 25.0))
    out = write_dicom_image(tmp_path / "pet", [vol, vol.with_data(vol.data * 2)], modality="PT")
    files = sorted(out.glob("*.dcm"))
    assert len(files) == 2 * SHAPE[2]
    for f in (files[0], files[-1]):
        _check(f)
    write_nifti(tmp_path / "v.nii.gz", vol)
    reader = sitk.ImageSeriesReader()
    reader.SetFileNames([str(f) for f in files[: SHAPE[2]]])
    a, b = reader.Execute(), sitk.ReadImage(str(tmp_path / "v.nii.gz"))
    np.testing.assert_allclose(a.GetOrigin(), b.GetOrigin(), atol=1e-4)
    np.testing.assert_allclose(a.GetSpacing(), b.GetSpacing(), atol=1e-5)
    np.testing.assert_allclose(a.GetDirection(), b.GetDirection(), atol=1e-6)
