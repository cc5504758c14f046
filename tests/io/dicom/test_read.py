"""Reading DICOM images: real third-party files (pydicom's and nibabel's test data) and series
built by hand, each checked against geometry computed here from the header tags."""

from __future__ import annotations

import gzip
import shutil
import warnings
from pathlib import Path

import nibabel
import numpy as np
import pydicom
import pytest
import SimpleITK as sitk
from pydicom.data import get_testdata_file

from gcomreg.errors import FileFormatError, MethodWarning
from gcomreg.io.dicom import read_dicom_series
from gcomreg.io.images import read_series, read_volume
from tests.helpers.dicom import (
    affine_from_tags,
    item,
    nm_multiframe,
    save,
    seq,
    write_mr_series,
)

NIBABEL_DATA = Path(nibabel.__file__).parent / "nicom" / "tests" / "data"
AXIAL = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def pydicom_file(name: str) -> Path:
    path = get_testdata_file(name)
    assert path is not None, f"pydicom no longer ships {name}"
    return Path(path)


def nibabel_file(name: str, tmp_path: Path) -> Path:
    src = NIBABEL_DATA / name
    assert src.exists(), f"nibabel no longer ships {name}"
    if name.endswith(".gz"):
        out = tmp_path / name[:-3]
        with gzip.open(src) as f, out.open("wb") as g:
            shutil.copyfileobj(f, g)
        return out
    return src


def _normal(iop) -> np.ndarray:
    return np.cross(np.asarray(iop[:3], float), np.asarray(iop[3:], float))


# ----------------------------------------------------------------------------- pydicom's files
@pytest.mark.parametrize("name", ["CT_small.dcm", "MR_small.dcm"])
def test_single_slices_from_pydicom(name: str) -> None:
    path = pydicom_file(name)
    ds = pydicom.dcmread(str(path))
    step = float(ds.get("SpacingBetweenSlices") or ds.SliceThickness)
    vol = read_volume(path)
    want = affine_from_tags(
        ds.ImagePositionPatient,
        ds.ImageOrientationPatient,
        ds.PixelSpacing,
        _normal(ds.ImageOrientationPatient) * step,
    )
    np.testing.assert_allclose(vol.affine, want, atol=1e-9)
    assert vol.shape == (ds.Columns, ds.Rows, 1)
    slope, intercept = float(ds.get("RescaleSlope", 1)), float(ds.get("RescaleIntercept", 0))
    np.testing.assert_array_equal(vol.data[:, :, 0], (ds.pixel_array * slope + intercept).T)
    # the first voxel sits at Image Position (Patient), converted to RAS by hand
    x, y, z = (float(v) for v in ds.ImagePositionPatient)
    np.testing.assert_allclose(vol.affine[:3, 3], [-x, -y, z])


def test_ct_small_numbers() -> None:
    """CT_small.dcm states IPP (-158.135803, -179.035797, -75.699997), spacing 0.661468 mm,
    5 mm slices, axial, intercept -1024: the same numbers, in RAS."""
    vol = read_volume(pydicom_file("CT_small.dcm"))
    np.testing.assert_allclose(vol.affine[:3, 3], [158.135803, 179.035797, -75.699997])
    np.testing.assert_allclose(vol.spacing_mm, [0.661468, 0.661468, 5.0])
    np.testing.assert_allclose(vol.affine[:3, :3] / vol.spacing_mm, np.diag([-1.0, -1.0, 1.0]))
    raw = pydicom.dcmread(str(pydicom_file("CT_small.dcm"))).pixel_array
    assert vol.data.min() == raw.min() - 1024


def test_rtdose_multiframe_grid() -> None:
    path = pydicom_file("rtdose.dcm")
    ds = pydicom.dcmread(str(path))
    offsets = np.array([float(v) for v in ds.GridFrameOffsetVector])
    vol = read_volume(path)
    assert vol.shape == (ds.Columns, ds.Rows, int(ds.NumberOfFrames))
    want = affine_from_tags(
        ds.ImagePositionPatient,
        ds.ImageOrientationPatient,
        ds.PixelSpacing,
        _normal(ds.ImageOrientationPatient) * (offsets[1] - offsets[0]),
    )
    np.testing.assert_allclose(vol.affine, want, atol=1e-9)
    dose = ds.pixel_array.astype(float) * float(ds.DoseGridScaling)  # (frames, rows, cols)
    np.testing.assert_allclose(vol.data, np.transpose(dose, (2, 1, 0)), rtol=1e-6)
    # the last frame lies at the last grid offset
    k = vol.shape[2] - 1
    z = vol.affine @ [0, 0, k, 1]
    assert z[2] == pytest.approx(float(ds.ImagePositionPatient[2]) + offsets[-1])


def test_rtdose_and_ct_agree_with_simpleitk() -> None:
    for name in ("CT_small.dcm", "rtdose.dcm"):
        path = pydicom_file(name)
        vol = read_volume(path)
        img = sitk.ReadImage(str(path))
        np.testing.assert_allclose(img.GetOrigin(), (vol.affine @ [0, 0, 0, 1])[:3] * [-1, -1, 1], atol=1e-4)
        np.testing.assert_allclose(img.GetSpacing(), vol.spacing_mm, atol=1e-4)
        arr = sitk.GetArrayFromImage(img).transpose(2, 1, 0)
        scale = float(pydicom.dcmread(str(path)).get("DoseGridScaling", 1.0))
        np.testing.assert_allclose(vol.data, arr * scale, rtol=1e-6, atol=1e-6)


def test_compressed_pixels_decode_or_name_the_transfer_syntax() -> None:
    """JPEG-LS: if a decoder is installed the pixels equal MR_small's; otherwise the error
    names the transfer syntax."""
    path = pydicom_file("MR_small_jpeg_ls_lossless.dcm")
    try:
        vol = read_volume(path)
    except FileFormatError as exc:
        assert "JPEG-LS Lossless" in str(exc)
        assert "1.2.840.10008.1.2.4.80" in str(exc)
    else:
        np.testing.assert_array_equal(vol.data, read_volume(pydicom_file("MR_small.dcm")).data)


def test_rle_decodes_like_uncompressed() -> None:
    np.testing.assert_array_equal(
        read_volume(pydicom_file("MR_small_RLE.dcm")).data,
        read_volume(pydicom_file("MR_small.dcm")).data,
    )


def test_missing_geometry_is_refused() -> None:
    with pytest.raises(FileFormatError, match="missing geometry"):
        read_volume(pydicom_file("JPEG2000.dcm"))  # secondary capture: no position/orientation


# ----------------------------------------------------------------------------- nibabel's files
def test_nibabel_oblique_with_rescale(tmp_path: Path) -> None:
    path = nibabel_file("decimal_rescale.dcm", tmp_path)
    ds = pydicom.dcmread(str(path))
    vol = read_volume(path)
    want = affine_from_tags(
        ds.ImagePositionPatient,
        ds.ImageOrientationPatient,
        ds.PixelSpacing,
        _normal(ds.ImageOrientationPatient) * float(ds.SliceThickness),
    )
    np.testing.assert_allclose(vol.affine, want, atol=1e-9)
    stored = ds.pixel_array.astype(float).T
    np.testing.assert_allclose(vol.data[:, :, 0], stored * float(ds.RescaleSlope) + float(ds.RescaleIntercept))
    assert float(ds.RescaleIntercept) == -4096 and np.all(vol.data == -4096)


def test_nibabel_jpeg2000_oblique_without_thickness(tmp_path: Path) -> None:
    path = nibabel_file("slicethickness_empty_string.dcm", tmp_path)
    ds = pydicom.dcmread(str(path))
    with pytest.warns(MethodWarning, match="1 mm assumed"):
        vol = read_volume(path)
    want = affine_from_tags(
        ds.ImagePositionPatient,
        ds.ImageOrientationPatient,
        ds.PixelSpacing,
        _normal(ds.ImageOrientationPatient) * 1.0,
    )
    np.testing.assert_allclose(vol.affine, want, atol=1e-9)
    arr = sitk.GetArrayFromImage(sitk.ReadImage(str(path)))[0].T  # GDCM's own decoder
    np.testing.assert_array_equal(vol.data[:, :, 0], arr)


@pytest.mark.slow
def test_nibabel_enhanced_multiframe(tmp_path: Path) -> None:
    path = nibabel_file("philips_mprage.dcm.gz", tmp_path)
    ds = pydicom.dcmread(str(path))
    per = ds.PerFrameFunctionalGroupsSequence
    pos = np.array([[float(v) for v in fg.PlanePositionSequence[0].ImagePositionPatient] for fg in per])
    iop = [float(v) for v in per[0].PlaneOrientationSequence[0].ImageOrientationPatient]
    sp = [float(v) for v in per[0].PixelMeasuresSequence[0].PixelSpacing]
    s = pos @ _normal(iop)
    first, last = pos[np.argmin(s)], pos[np.argmax(s)]
    want = affine_from_tags(first, iop, sp, (last - first) / (len(per) - 1))
    vol = read_volume(path)
    assert vol.shape == (ds.Columns, ds.Rows, len(per))
    np.testing.assert_allclose(vol.affine, want, atol=1e-6)


def test_nibabel_siemens_mosaic(tmp_path: Path) -> None:
    """A 7x7 mosaic of 48 slices (128x128): geometry from the tags and the CSA header, and
    the same as nibabel's own MosaicWrapper (whose first two axes are row, column)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # nibabel calls its DICOM readers experimental
        from nibabel.nicom import csareader, dicomwrappers

    path = nibabel_file("siemens_dwi_0.dcm.gz", tmp_path)
    ds = pydicom.dcmread(str(path))
    csa = csareader.get_csa_header(ds, "image")
    n, normal = csareader.get_n_mosaic(csa), np.asarray(csareader.get_slice_normal(csa))
    assert n == 48 and (ds.Rows, ds.Columns) == (896, 896)
    iop = [float(v) for v in ds.ImageOrientationPatient]
    dr, dc = (float(v) for v in ds.PixelSpacing)
    first = (
        np.array([float(v) for v in ds.ImagePositionPatient])
        + np.array(iop[:3]) * dc * (896 - 128) / 2
        + np.array(iop[3:]) * dr * (896 - 128) / 2
    )
    want = affine_from_tags(first, iop, (dr, dc), normal * float(ds.SpacingBetweenSlices))
    vol = read_volume(path)
    assert vol.shape == (128, 128, 48)
    np.testing.assert_allclose(vol.affine, want, atol=1e-3)  # cosines stored to 1e-6 of unit
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # nibabel calls its DICOM readers experimental
        nib_lps = dicomwrappers.wrapper_from_data(ds).affine
    np.testing.assert_allclose(vol.affine, (np.diag([-1.0, -1.0, 1.0, 1.0]) @ nib_lps)[:, [1, 0, 2, 3]], atol=1e-3)


def test_nibabel_truncated_mosaic_is_refused(tmp_path: Path) -> None:
    """nibabel's 0.dcm is a mosaic header (48 slices) on a 256x256 image: no 7x7 tiling."""
    with pytest.raises(FileFormatError, match="does not tile"):
        read_volume(nibabel_file("0.dcm", tmp_path))


# ----------------------------------------------------------------------------- series built here
def _stored(n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, 4000, size=(n, 6, 5)).astype(np.uint16)


def _write_axial(folder: Path, stored: np.ndarray, z_mm) -> None:
    """One axial MR series of ``stored`` slices at LPS (0, 0, z) mm."""
    write_mr_series(folder, stored, positions_lps=[np.array([0, 0, v]) for v in z_mm], iop=AXIAL)


def test_shuffled_file_order_reads_identically(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    stored = _stored(7, rng)
    iop = (0.8, 0.6, 0.0, 0.0, 0.0, -1.0)  # an oblique coronal-ish plane
    n = _normal(iop)
    positions = [np.array([10.0, -20.0, 30.0]) + 3.5 * k * n for k in range(7)]
    write_mr_series(tmp_path / "ordered", stored, positions_lps=positions, iop=iop)
    perm = rng.permutation(7)
    # shuffled: file names and instance numbers no longer follow the position
    write_mr_series(
        tmp_path / "shuffled",
        stored[perm],
        positions_lps=[positions[i] for i in perm],
        iop=iop,
        names=[f"z{rng.integers(1e6)}_{k}.dcm" for k in range(7)],
    )
    a, b = read_volume(tmp_path / "ordered"), read_volume(tmp_path / "shuffled")
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_allclose(a.affine, b.affine)
    want = affine_from_tags(positions[0], iop, (2.0, 1.5), 3.5 * n)
    np.testing.assert_allclose(a.affine, want, atol=1e-5)
    np.testing.assert_array_equal(a.data, np.transpose(stored, (2, 1, 0)).astype(np.float32))


def test_descending_positions_give_the_same_volume(tmp_path: Path) -> None:
    """Slices written from head to feet (negative spacing along the normal) are re-sorted."""
    stored = _stored(5, np.random.default_rng(4))
    up = [np.array([0.0, 0.0, 2.0 * k]) for k in range(5)]
    write_mr_series(tmp_path / "up", stored, positions_lps=up, iop=AXIAL)
    write_mr_series(tmp_path / "down", stored[::-1], positions_lps=up[::-1], iop=AXIAL)
    a, b = read_volume(tmp_path / "up"), read_volume(tmp_path / "down")
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_allclose(a.affine, b.affine)
    assert a.affine[2, 2] == pytest.approx(2.0)


def test_rescale_per_slice(tmp_path: Path) -> None:
    stored = _stored(3, np.random.default_rng(5))
    folder = tmp_path / "s"
    uid = "1.2.826.0.1.3680043.8.498.77"
    for k, slope in enumerate((0.5, 2.0, 1.25)):
        write_mr_series(
            folder,
            stored[k : k + 1],
            positions_lps=[np.array([0, 0, 4.0 * k])],
            iop=AXIAL,
            names=[f"{k}.dcm"],
            slope=slope,
            intercept=-10,
            series_uid=uid,
        )
    vol = read_volume(folder)
    for k, slope in enumerate((0.5, 2.0, 1.25)):
        np.testing.assert_allclose(vol.data[:, :, k], stored[k].T * slope - 10)


def test_two_series_are_named(tmp_path: Path) -> None:
    stored = _stored(2, np.random.default_rng(6))
    pos = [np.array([0, 0, 0.0]), np.array([0, 0, 3.0])]
    u1, u2 = (
        write_mr_series(
            tmp_path,
            stored,
            positions_lps=pos,
            iop=AXIAL,
            names=[f"{p}1.dcm", f"{p}2.dcm"],
            series_number=n,
            description=text,
        )
        for p, n, text in (("a", 3, "T1 axial"), ("b", 7, "NM recon"))
    )
    with pytest.raises(FileFormatError) as err:
        read_series(tmp_path)
    msg = str(err.value)
    for part in ("2 series", "#3", "T1 axial", u1, "#7", "NM recon", u2):
        assert part in msg


def test_missing_slice_is_refused(tmp_path: Path) -> None:
    stored = _stored(5, np.random.default_rng(7))
    z = [0.0, 3.0, 6.0, 12.0, 15.0]  # 9 mm lost
    _write_axial(tmp_path, stored, z)
    with pytest.raises(FileFormatError, match="missing slice"):
        read_series(tmp_path)


def test_uneven_spacing_is_refused_and_jitter_warned(tmp_path: Path) -> None:
    stored = _stored(4, np.random.default_rng(8))
    _write_axial(tmp_path / "uneven", stored, (0.0, 3.0, 7.0, 10.0))
    with pytest.raises(FileFormatError, match="uneven slice spacing"):
        read_series(tmp_path / "uneven")
    _write_axial(tmp_path / "jitter", stored, (0.0, 3.05, 6.0, 9.0))
    with pytest.warns(MethodWarning, match="slice spacing varies"):
        vol = read_volume(tmp_path / "jitter")
    assert vol.affine[2, 2] == pytest.approx(3.0)


def test_repeated_positions_are_several_volumes(tmp_path: Path) -> None:
    """Two passes over 3 positions are two volumes when an attribute (here Acquisition Number)
    says which pass each slice belongs to; without one they are refused (docs/dicom.md, rule 3),
    never split by counting "two of each"."""
    stored = _stored(6, np.random.default_rng(9))
    pos = [np.array([0, 0, 2.0 * (k % 3)]) for k in range(6)]  # two passes over 3 positions
    write_mr_series(tmp_path / "plain", stored, positions_lps=pos, iop=AXIAL)
    with pytest.raises(FileFormatError, match=r"slice_0\.dcm and .*slice_3\.dcm are different instances at the same"):
        read_series(tmp_path / "plain")
    write_mr_series(tmp_path / "numbered", stored, positions_lps=pos, iop=AXIAL)
    for k in range(6):
        f = tmp_path / "numbered" / f"slice_{k}.dcm"
        ds = pydicom.dcmread(str(f))
        ds.AcquisitionNumber = 2 - k // 3  # the second pass is acquisition 1: order by the attribute
        ds.save_as(str(f))
    vols = read_series(tmp_path / "numbered")
    assert len(vols) == 2
    np.testing.assert_array_equal(vols[0].data[:, :, 2], stored[5].T)
    np.testing.assert_array_equal(vols[1].data[:, :, 0], stored[0].T)


def _nm_recon(stored, **attrs):
    return nm_multiframe(
        stored,
        image_type="RECON TOMO",
        FrameIncrementPointer=pydicom.tag.Tag("SliceVector"),
        SliceVector=list(range(1, len(stored) + 1)),
        NumberOfSlices=len(stored),
        **attrs,
    )


def test_nm_recon_tomo_negative_spacing(tmp_path: Path) -> None:
    """Spacing Between Slices < 0: frame k lies at IPP + k·spacing·(row × column)."""
    stored = _stored(4, np.random.default_rng(10))
    iop = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    ipp = (-12.0, -10.0, 40.0)
    ds = _nm_recon(
        stored,
        SpacingBetweenSlices="-4.0",
        RescaleSlope="0.25",
        RescaleIntercept="0",
        DetectorInformationSequence=seq(item(ImagePositionPatient=list(ipp), ImageOrientationPatient=list(iop))),
    )
    vol = read_volume(save(ds, tmp_path / "nm.dcm"))
    # stacked from the last frame (z = 40 - 12) upwards
    want = affine_from_tags((-12.0, -10.0, 28.0), iop, (4.0, 4.0), (0, 0, 4.0))
    np.testing.assert_allclose(vol.affine, want, atol=1e-9)
    np.testing.assert_allclose(vol.data, np.transpose(stored[::-1], (2, 1, 0)) * 0.25)


def test_nm_recon_slice_thickness_fallback_and_missing_geometry(tmp_path: Path) -> None:
    stored = _stored(3, np.random.default_rng(11))
    det = seq(item(ImagePositionPatient=[0, 0, 0], ImageOrientationPatient=list(AXIAL)))
    ds = _nm_recon(stored, SliceThickness="4.5", DetectorInformationSequence=det)
    with pytest.warns(MethodWarning, match="Slice Thickness"):
        vol = read_volume(save(ds, tmp_path / "a.dcm"))
    assert vol.affine[2, 2] == pytest.approx(4.5)
    ds = _nm_recon(stored, SpacingBetweenSlices="4", DetectorInformationSequence=seq(item()))
    with pytest.raises(FileFormatError, match="missing geometry"):
        read_volume(save(ds, tmp_path / "b.dcm"))


def test_nm_recon_gated_gives_one_volume_per_time_slot(tmp_path: Path) -> None:
    stored = _stored(6, np.random.default_rng(12))
    ds = nm_multiframe(
        stored,
        image_type="RECON GATED TOMO",
        FrameIncrementPointer=[pydicom.tag.Tag("TimeSlotVector"), pydicom.tag.Tag("SliceVector")],
        TimeSlotVector=[1, 1, 1, 2, 2, 2],
        SliceVector=[1, 2, 3, 1, 2, 3],
        NumberOfSlices=3,
        SpacingBetweenSlices="4",
        DetectorInformationSequence=seq(item(ImagePositionPatient=[0, 0, 0], ImageOrientationPatient=list(AXIAL))),
    )
    vols = read_series(save(ds, tmp_path / "g.dcm"))
    assert len(vols) == 2
    np.testing.assert_array_equal(vols[1].data, np.transpose(stored[3:], (2, 1, 0)))


def test_nm_tomo_is_not_an_image(tmp_path: Path) -> None:
    ds = nm_multiframe(_stored(2, np.random.default_rng(13)), image_type="TOMO")
    with pytest.raises(FileFormatError, match="projections"):
        read_series(save(ds, tmp_path / "p.dcm"))


def test_file_list_input(tmp_path: Path) -> None:
    stored = _stored(3, np.random.default_rng(14))
    write_mr_series(tmp_path, stored, iop=AXIAL, positions_lps=[np.array([0, 0, 2.0 * k]) for k in range(3)])
    files = sorted(tmp_path.glob("*.dcm"), reverse=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vols = read_dicom_series(files)
    assert len(vols) == 1 and vols[0].shape == (5, 6, 3)


def test_nested_export_folder(tmp_path: Path) -> None:
    stored = _stored(3, np.random.default_rng(15))
    pos = [np.array([0, 0, 2.0 * k]) for k in range(3)]
    write_mr_series(
        tmp_path / "DICOM" / "S1" / "A",
        stored,
        positions_lps=pos,
        iop=AXIAL,
        names=["IM0", "IM1", "IM2"],
    )  # no suffix: found by their DICM marker
    (tmp_path / "DICOM" / "readme.txt").write_text("not DICOM")
    assert read_volume(tmp_path).shape == (5, 6, 3)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("nothing here")
    with pytest.raises(FileFormatError, match="no DICOM files"):
        read_series(tmp_path / "empty")
