"""SPECT projections as NM TOMO: the DICOM angle convention, frame order, pixel orientation,
and projections → NM TOMO → projections round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydicom
import pytest
from pydicom.tag import Tag

from gcomreg.errors import FileFormatError, InputError
from gcomreg.geometry import (
    PHOTOPEAK,
    AcquisitionGeometry,
    Collimator,
    EnergyWindow,
    ProjectionData,
    orbit,
)
from gcomreg.io.dicom import lps_ras, read_dicom_projections, write_dicom_projections
from gcomreg.io.images import read_projection_file, write_projection_file
from tests.helpers.dicom import item, nm_multiframe, save, seq

VECTORS = [Tag(k) for k in ("EnergyWindowVector", "DetectorVector", "RotationVector", "AngularViewVector")]


def _data(angles, head, *, windows=(PHOTOPEAK,), n_u=12, n_v=9, counts=True, seed=40):
    g = AcquisitionGeometry(
        angles_deg=angles,
        radius_mm=tuple(180.0 + 2 * np.arange(len(angles))),
        head=head,
        n_u=n_u,
        n_v=n_v,
        bin_mm=4.42,
        collimator=Collimator(5.1, 0.04, "LEHR test"),
        windows=windows,
    )
    rng = np.random.default_rng(seed)

    def make():
        a = rng.gamma(3.0, 40.0, (g.n_views, n_u, n_v))
        return (np.round(a) if counts else a).astype(np.float32)

    return ProjectionData(g, {w.name: make() for w in windows}, {"phantom": "test", "seed": seed})


@pytest.mark.parametrize("start", [0.0, 357.0])
def test_round_trip_keeps_geometry_and_counts(tmp_path: Path, start: float) -> None:
    angles, head = orbit(n_views=10, arc_deg=102.0, heads=2, start_deg=start)
    data = _data(angles, head, windows=(PHOTOPEAK, EnergyWindow("scatter_lower", 118.0, 12.0)))
    back = read_dicom_projections(write_dicom_projections(tmp_path / "p.dcm", data))
    g, h = data.geometry, back.geometry
    np.testing.assert_allclose(np.unwrap(np.deg2rad(h.angles_deg)), np.unwrap(np.deg2rad(g.angles_deg)), atol=1e-9)
    np.testing.assert_allclose(h.radius_mm, g.radius_mm)
    assert h.head == g.head and (h.n_u, h.n_v) == (g.n_u, g.n_v)
    assert h.bin_mm == pytest.approx(g.bin_mm) and h.collimator == g.collimator
    assert [w.name for w in h.windows] == [w.name for w in g.windows]
    for w, v in zip(g.windows, h.windows, strict=True):
        assert v.center_kev == pytest.approx(w.center_kev) and v.width_kev == pytest.approx(w.width_kev)
    for name in data.windows:
        np.testing.assert_array_equal(back.windows[name], data.windows[name])  # integer counts: exact
    assert back.metadata == data.metadata


def test_round_trip_through_the_nifti_projection_format(tmp_path: Path) -> None:
    angles, head = orbit(n_views=8, arc_deg=360.0)
    data = _data(angles, head, counts=False)
    write_projection_file(tmp_path / "p.nii.gz", data)
    write_projection_file(tmp_path / "p.dcm", read_projection_file(tmp_path / "p.nii.gz"))
    write_projection_file(tmp_path / "q.nii.gz", read_projection_file(tmp_path / "p.dcm"))
    back = read_projection_file(tmp_path / "q.nii.gz")
    slope = float(pydicom.dcmread(str(tmp_path / "p.dcm")).RescaleSlope)
    err = np.abs(back.photopeak - data.photopeak).max()
    assert err <= slope / 2 + float(data.photopeak.max()) * 2.0**-23
    np.testing.assert_allclose(back.geometry.angles_deg, data.geometry.angles_deg, atol=1e-9)


def _tomo_file(tmp_path: Path, *, direction: str, step: float = 30.0, iop=None, radial=True) -> Path:
    """Two heads (start 0 and 180), 3 views each, one window; pixel value = 100·head + view."""
    frames = np.zeros((6, 5, 4), dtype=np.uint16)
    for h in range(2):
        for k in range(3):
            frames[3 * h + k] = 100 * h + k
    frames[0, 0, 0] = 999  # head 1, first view: the top-left pixel
    dets = []
    for start in (0.0, 180.0):
        d = item(StartAngle=str(start), CollimatorType="PARA", FocalDistance="0")
        if radial:
            d.RadialPosition = ["200", "210", "220"]
        if iop is not None:
            d.ImageOrientationPatient = list(iop)
        dets.append(d)
    ds = nm_multiframe(
        frames,
        image_type="TOMO",
        spacing=(3.0, 3.0),
        FrameIncrementPointer=VECTORS,
        EnergyWindowVector=[1] * 6,
        DetectorVector=[1, 1, 1, 2, 2, 2],
        RotationVector=[1] * 6,
        AngularViewVector=[1, 2, 3, 1, 2, 3],
        NumberOfEnergyWindows=1,
        NumberOfDetectors=2,
        NumberOfRotations=1,
        EnergyWindowInformationSequence=seq(
            item(
                EnergyWindowName="EM",
                EnergyWindowRangeSequence=seq(item(EnergyWindowLowerLimit="126", EnergyWindowUpperLimit="154")),
            )
        ),
        DetectorInformationSequence=seq(*dets),
        RotationInformationSequence=seq(
            item(
                StartAngle="0",
                AngularStep=str(step),
                RotationDirection=direction,
                ScanArc="90",
                ActualFrameDuration=1000,
                NumberOfFramesInRotation=3,
            )
        ),
    )
    return save(ds, tmp_path / f"tomo_{direction}.dcm")


@pytest.mark.parametrize(
    ("direction", "angles"),
    [
        ("CC", (0.0, 30.0, 60.0, 180.0, 210.0, 240.0)),  # CC = increasing angle
        ("CW", (0.0, 330.0, 300.0, 180.0, 150.0, 120.0)),  # CW = decreasing angle
    ],
)
def test_dicom_angles_map_to_gcomreg_angles(tmp_path: Path, direction: str, angles) -> None:
    data = read_dicom_projections(_tomo_file(tmp_path, direction=direction))
    g = data.geometry
    np.testing.assert_allclose(g.angles_deg, angles)
    assert g.head == (0, 0, 0, 1, 1, 1)
    np.testing.assert_allclose(g.radius_mm, (200, 210, 220) * 2)
    assert g.windows[0].name == "photopeak" and g.windows[0].center_kev == pytest.approx(140.0)
    # frames are sorted by detector and view: pixel values 100·head + view
    np.testing.assert_array_equal(data.photopeak[4], np.full((4, 5), 101))


def test_angle_convention_matches_the_standards_words() -> None:
    """PS3.3 C.8.4.12: zero degrees = detector normal towards the patient's back; the angle
    increases (CC) with the normal turning towards the patient's left, seen from the feet.
    gcomreg's detector direction d(θ) points from the axis to the detector, so the normal
    (detector → axis) is −d(θ)."""
    g = AcquisitionGeometry(angles_deg=(0.0, 90.0, 180.0, 270.0), radius_mm=(200.0,), n_u=4, n_v=4, bin_mm=4.0)
    normal_lps = lps_ras(-g.detector_direction())
    np.testing.assert_allclose(normal_lps[0], [0, 1, 0], atol=1e-12)  # towards the back (+y LPS)
    np.testing.assert_allclose(normal_lps[1], [1, 0, 0], atol=1e-12)  # towards the left (+x LPS)
    np.testing.assert_allclose(normal_lps[2], [0, -1, 0], atol=1e-12)  # towards the front
    # a positive (right-handed) turn about +z looks counter-clockwise from the head, so the
    # counter-clockwise turn seen from the feet is negative about +z: back → left, in both frames
    assert np.cross(normal_lps[0], normal_lps[1])[2] < 0
    d = g.detector_direction()
    assert np.cross(d[0], d[1])[2] < 0  # gcomreg: anterior → right, counter-clockwise from the feet


def test_pixel_orientation(tmp_path: Path) -> None:
    """The top-left pixel of the anterior view is the patient's right, superior corner: gcomreg
    bin (n_u − 1, n_v − 1), at u > 0 (patient's right at θ = 0) and v > 0 (superior)."""
    data = read_dicom_projections(_tomo_file(tmp_path, direction="CC"))
    a, b = np.unravel_index(np.argmax(data.photopeak[0]), data.photopeak[0].shape)
    g = data.geometry
    assert (a, b) == (g.n_u - 1, g.n_v - 1)
    u_world = g.detector_u()[0] * (a - (g.n_u - 1) / 2) * g.bin_mm
    assert u_world[0] > 0  # RAS +x: the patient's right
    # a file whose detector rows run the other way (towards the patient's right) is flipped
    flipped = read_dicom_projections(_tomo_file(tmp_path / "f", direction="CC", iop=(-1, 0, 0, 0, 0, -1)))
    a2, b2 = np.unravel_index(np.argmax(flipped.photopeak[0]), flipped.photopeak[0].shape)
    assert (a2, b2) == (0, g.n_v - 1)


def test_written_orientation_is_the_documented_one(tmp_path: Path) -> None:
    angles, head = orbit(n_views=4, arc_deg=360.0, start_deg=90.0)
    ds = pydicom.dcmread(str(write_dicom_projections(tmp_path / "p.dcm", _data(angles, head))))
    iop = [float(v) for v in ds.DetectorInformationSequence[0].ImageOrientationPatient]
    # first view at 90 degrees (detector on the patient's right): rows run anterior (−y LPS)
    np.testing.assert_allclose(iop, [0, -1, 0, 0, 0, -1], atol=1e-12)
    assert ds.RotationInformationSequence[0].RotationDirection == "CC"
    assert float(ds.DetectorInformationSequence[0].StartAngle) == 90.0
    assert [ds.FrameIncrementPointer[i] for i in range(4)] == VECTORS


def test_radius_missing(tmp_path: Path) -> None:
    path = _tomo_file(tmp_path, direction="CC", radial=False)
    with pytest.raises(FileFormatError, match="Radial Position"):
        read_dicom_projections(path)
    assert read_dicom_projections(path, radius_mm=250.0).geometry.radius_mm == (250.0,) * 6


def test_unequal_steps_cannot_be_written(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not equally spaced"):
        write_dicom_projections(tmp_path / "x.dcm", _data((0.0, 3.0, 7.0), (0, 0, 0)))
    assert not (tmp_path / "x.dcm").exists()


def test_recon_is_not_projections(tmp_path: Path) -> None:
    ds = nm_multiframe(np.zeros((2, 3, 3)), image_type="RECON TOMO")
    with pytest.raises(FileFormatError, match="not TOMO"):
        read_dicom_projections(save(ds, tmp_path / "r.dcm"))
