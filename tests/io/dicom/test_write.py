"""Writing NM RECON TOMO volumes: quantisation, NIfTI → DICOM → NIfTI round trips, identifiers,
folders and atomic output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydicom
import pytest
from pydicom.data import get_testdata_file

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.dicom import quantize_uint16, write_dicom_image
from gcomreg.io.dicom import writing as dicom_writing
from gcomreg.io.images import read_series, read_volume, write_image
from gcomreg.io.nifti import write_nifti
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine

SHAPE = (14, 11, 9)


def _phantom(affine: np.ndarray, scale: float = 1000.0) -> Volume:
    v = blob_phantom(SHAPE, affine=affine)
    return v.with_data(v.data * scale)


def _tolerance(v: Volume) -> float:
    """Half a quantisation step (the slope is max/65535) plus float32 rounding."""
    top = float(np.abs(v.data).max())
    return top / 65535 / 2 * 1.0001 + top * 2.0**-23


@pytest.mark.parametrize("scale", [1e-3, 1.0, 37.0, 2.5e6])
def test_quantisation_error_is_at_most_half_a_slope(scale: float) -> None:
    rng = np.random.default_rng(20)
    data = rng.gamma(2.0, scale, size=(30, 20, 10))
    q = quantize_uint16(data)
    assert q.values.dtype == np.uint16 and int(q.values.max()) <= 65535
    assert q.slope == float(q.slope_text) and len(q.slope_text) <= 16
    err = np.abs(q.values * q.slope - data).max()
    assert err <= q.slope / 2 * (1 + 1e-9)
    assert q.values.max() > 65000  # the range is used, not wasted


def test_decimal_strings_fit_and_keep_precision() -> None:
    from gcomreg.io.dicom.common import ds_str

    rng = np.random.default_rng(22)
    values = np.concatenate([rng.standard_normal(500) * 10.0**e for e in range(-12, 12, 3)])
    for v in [*values, 9.999999999999998, -0.7071067811865476, 1e-300, 65535.0]:
        text = ds_str(v)
        assert len(text) <= 16
        assert abs(float(text) - v) <= 1e-9 * abs(v)


def test_integer_counts_are_stored_exactly() -> None:
    counts = np.random.default_rng(21).poisson(40, size=(8, 8, 8)).astype(np.float32)
    q = quantize_uint16(counts)
    assert q.slope_text == "1"
    np.testing.assert_array_equal(q.values, counts)


def test_negative_values_are_clipped_with_a_warning_and_nan_refused() -> None:
    with pytest.warns(MethodWarning, match="negative"):
        q = quantize_uint16(np.array([-2.0, 0.0, 10.5]))
    assert q.values[0] == 0
    with pytest.raises(InputError, match="NaN"):
        quantize_uint16(np.array([1.0, np.nan]))


@pytest.mark.parametrize(
    "affine",
    [
        grid_affine(SHAPE, 4.0),
        grid_affine(SHAPE, 3.3, oblique_deg=(12.0, -25.0, 40.0)),
        grid_affine(SHAPE, 4.0, flip=True),
        grid_affine(SHAPE, 2.5, oblique_deg=(0.0, 30.0, 100.0), flip=True),
    ],
    ids=["axial", "oblique", "flipped", "oblique-flipped"],
)
def test_nifti_dicom_nifti_round_trip(tmp_path: Path, affine: np.ndarray) -> None:
    vol = _phantom(affine)
    write_nifti(tmp_path / "in.nii.gz", vol)
    write_image(tmp_path / "img.dcm", read_volume(tmp_path / "in.nii.gz"))
    write_image(tmp_path / "out.nii.gz", read_volume(tmp_path / "img.dcm"))
    back = read_volume(tmp_path / "out.nii.gz")
    slope = float(pydicom.dcmread(str(tmp_path / "img.dcm")).RescaleSlope)
    np.testing.assert_allclose(back.affine, vol.affine, atol=1e-6)
    f32 = float(np.abs(vol.data).max()) * 2.0**-23  # float32 rounding of the rescaled values
    assert np.abs(back.data - vol.data).max() <= slope / 2 + f32
    assert slope <= vol.data.max() / 65535 * 1.0001


def test_left_handed_grid_keeps_every_voxel_in_place(tmp_path: Path) -> None:
    """A left-handed NIfTI grid (det < 0) is stored with its rows reversed: the same voxel
    values at the same world positions."""
    a = np.diag([-3.0, 3.0, 3.0, 1.0])  # radiological-style NIfTI, det < 0
    a[:3, 3] = [20.0, -15.0, -10.0]
    vol = _phantom(a, scale=1.0)
    write_image(tmp_path / "lh.dcm", vol)
    back = read_volume(tmp_path / "lh.dcm")
    np.testing.assert_allclose(back.data[:, ::-1, :], vol.data, rtol=0, atol=_tolerance(vol))
    ijk = np.array([[0, 0, 0], [3, 5, 2], [13, 10, 8]], dtype=float)
    flipped = ijk.copy()
    flipped[:, 1] = SHAPE[1] - 1 - ijk[:, 1]
    np.testing.assert_allclose(
        flipped @ back.affine[:3, :3].T + back.affine[:3, 3],
        ijk @ a[:3, :3].T + a[:3, 3],
        atol=1e-6,
    )


def test_sheared_grid_is_refused(tmp_path: Path) -> None:
    a = grid_affine(SHAPE, 4.0)
    a[0, 2] = 1.5  # the slice axis leans: not perpendicular to the planes
    with pytest.raises(InputError, match="sheared"):
        write_image(tmp_path / "s.dcm", _phantom(a))
    assert not (tmp_path / "s.dcm").exists()


def test_like_carries_patient_study_and_frame_of_reference(tmp_path: Path) -> None:
    ct = pydicom.dcmread(get_testdata_file("CT_small.dcm"))
    write_image(
        tmp_path / "r.dcm",
        _phantom(grid_affine(SHAPE, 4.0)),
        like=ct,
        series_description="OSEM recon",
    )
    ds = pydicom.dcmread(str(tmp_path / "r.dcm"))
    for key in ("PatientName", "PatientID", "StudyInstanceUID", "FrameOfReferenceUID", "StudyDate"):
        assert ds[key].value == ct[key].value, key
    assert ds.SeriesInstanceUID != ct.SeriesInstanceUID
    assert ds.Modality == "NM" and ds.SeriesDescription == "OSEM recon"
    assert list(ds.ImageType)[2] == "RECON TOMO"


def test_new_identifiers_without_like(tmp_path: Path) -> None:
    vol = _phantom(grid_affine(SHAPE, 4.0))
    write_image(tmp_path / "a.dcm", vol)
    write_image(tmp_path / "b.dcm", vol)
    a, b = (pydicom.dcmread(str(tmp_path / n)) for n in ("a.dcm", "b.dcm"))
    for key in ("StudyInstanceUID", "SeriesInstanceUID", "SOPInstanceUID", "FrameOfReferenceUID"):
        assert a[key].value != b[key].value
        assert pydicom.uid.UID(a[key].value).is_valid


def test_series_to_a_folder_and_back(tmp_path: Path) -> None:
    vols = [_phantom(grid_affine(SHAPE, 4.0), scale=s) for s in (1.0, 2.0, 3.0)]
    out = write_image(tmp_path / "gates", vols)
    files = sorted(out.glob("*.dcm"))
    assert [f.name for f in files] == ["0001.dcm", "0002.dcm", "0003.dcm"]
    assert sorted(f.name for f in out.iterdir()) == [".gcomreg-output.json", *[f.name for f in files]]
    assert len({pydicom.dcmread(str(f)).SeriesInstanceUID for f in files}) == 1
    back = read_series(out)
    assert len(back) == 3
    for v, b in zip(vols, back, strict=True):
        np.testing.assert_allclose(b.data, v.data, rtol=0, atol=_tolerance(v))
    with pytest.raises(InputError, match=r"a \.dcm file holds one volume"):
        write_image(tmp_path / "x.dcm", vols)


def test_folder_output_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    vols = [_phantom(grid_affine(SHAPE, 4.0)) for _ in range(3)]
    write_image(tmp_path / "out", vols[:1])
    before = sorted(p.name for p in (tmp_path / "out").iterdir())
    calls = {"n": 0}
    real = dicom_writing.save_dataset

    def failing(ds, path):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("disk full")
        real(ds, path)

    monkeypatch.setattr(dicom_writing, "save_dataset", failing)
    with pytest.raises(OSError, match="disk full"):
        write_image(tmp_path / "out", vols)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary left


def test_folder_with_other_files_is_not_replaced(tmp_path: Path) -> None:
    (tmp_path / "mixed").mkdir()
    (tmp_path / "mixed" / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not gcomreg's DICOM output"):
        write_image(tmp_path / "mixed", _phantom(grid_affine(SHAPE, 4.0)))
    assert (tmp_path / "mixed" / "notes.txt").read_text() == "keep me"


def test_format_choice_and_nifti_unchanged(tmp_path: Path) -> None:
    vol = _phantom(grid_affine(SHAPE, 4.0))
    write_image(tmp_path / "plain.nii.gz", vol, like=None, series_description="ignored")
    np.testing.assert_array_equal(read_volume(tmp_path / "plain.nii.gz").data, vol.data)
    out = write_image(tmp_path / "dicomdir", vol, image_format="dicom")
    assert (out / "0001.dcm").exists()
    with pytest.raises(FileFormatError, match="DICOM output needs"):
        write_image(tmp_path / "a.nii.gz", vol, image_format="dicom")
    with pytest.raises(TypeError, match="unknown options"):
        write_image(tmp_path / "a.nii.gz", vol, colour="red")
    with pytest.raises(FileFormatError, match="unknown output format"):
        write_image(tmp_path / "a.txt", vol)


def test_write_dicom_image_returns_the_path(tmp_path: Path) -> None:
    p = write_dicom_image(tmp_path / "one.dcm", _phantom(grid_affine(SHAPE, 4.0)), series_number=42)
    assert p == tmp_path / "one.dcm" and pydicom.dcmread(str(p)).SeriesNumber == 42


def test_pet_series_round_trip_with_a_slope_per_slice(tmp_path: Path) -> None:
    vols = [_phantom(grid_affine(SHAPE, 3.0, oblique_deg=(5.0, 0.0, 30.0)), scale=s) for s in (1.0, 4.0)]
    out = write_image(tmp_path / "pet", vols, modality="PT")
    headers = [pydicom.dcmread(str(f)) for f in sorted(out.glob("*.dcm"))]
    assert len(headers) == 2 * SHAPE[2] and {h.Modality for h in headers} == {"PT"}
    slopes = [float(h.RescaleSlope) for h in headers[: SHAPE[2]]]
    assert len(set(slopes)) > 1  # one slope per slice file
    back = read_series(out)
    assert len(back) == 2
    for v, b in zip(vols, back, strict=True):
        np.testing.assert_allclose(b.affine, v.affine, atol=1e-6)
        np.testing.assert_allclose(b.data, v.data, rtol=0, atol=_tolerance(v))
    with pytest.raises(InputError, match="one file per slice"):
        write_image(tmp_path / "pet.dcm", vols[0], modality="PT")
