"""DICOM series assembly (gcomreg/io/dicom/assembly.py, docs/dicom.md "Series assembly"): one test
per rule, on PET series built by hand (tests/helpers/pet_dicom.py), and the PT dynamic round
trip through gcomreg's own writer, frame times intact and dciodvfy-clean."""

from __future__ import annotations

import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pydicom
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import FileFormatError, MethodWarning
from gcomreg.io.dicom import read_dicom_series
from gcomreg.io.dynamic import DynamicSeries, read_dynamic, write_dynamic
from gcomreg.io.images import read_series
from gcomreg.timing import FrameTimes
from tests.helpers.dicom import dciodvfy, require_tool
from tests.helpers.pet_dicom import (
    F18_HALF_LIFE_S,
    SERIES_SECONDS,
    hms,
    mean_time_offset_s,
    pt_series,
    save_series,
    stored_frames,
)
from tests.helpers.phantoms import blob_phantom, grid_affine

STARTS = [0.0, 10.0, 20.0, 50.0, 110.0]
DURATIONS = [10.0, 10.0, 30.0, 60.0, 120.0]
SLOPE = 0.5


def _expected(stored: list[np.ndarray], t: int) -> np.ndarray:
    """Frame t's voxels as gcomreg reads them: (column, row, slice), rescaled."""
    return np.transpose(stored[t], (2, 1, 0)).astype(np.float32) * SLOPE


def _check_frames(series: DynamicSeries, stored: list[np.ndarray], starts=STARTS, durations=DURATIONS) -> None:
    assert len(series) == len(stored)
    for t in range(len(stored)):
        np.testing.assert_array_equal(series.volumes[t].data, _expected(stored, t))
    np.testing.assert_allclose(series.times.start_s, starts, atol=1e-6)
    np.testing.assert_allclose(series.times.duration_s, durations, atol=1e-6)


@pytest.fixture
def stored() -> list[np.ndarray]:
    return stored_frames(len(STARTS))


# ----------------------------------------------------------------------------- rule 3/4/5: frames and times
def test_dynamic_series_frames_times_and_metadata(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored, STARTS, DURATIONS), tmp_path)
    s = read_dynamic(tmp_path)
    assert s.source == "dicom"
    _check_frames(s, stored)
    assert s.metadata["TimeZero"] == "10:15:00" and s.metadata["ScanStart"] == 0.0
    assert s.metadata["InjectionStart"] == pytest.approx(-40.0)
    assert s.metadata["Units"] == "Bq/mL" and s.metadata["TracerRadionuclide"] == "F18"
    assert s.metadata["InjectedRadioactivity"] == pytest.approx(185.0)
    assert s.metadata["ImageDecayCorrected"] is True and s.metadata["ImageDecayCorrectionTime"] == 0.0


def test_frame_order_is_time_order_not_instance_numbers_or_names(tmp_path: Path, stored) -> None:
    """Philips Gemini exports number the instances against the time order (dcm2niix issue 184);
    file names say nothing either: only the timing attributes order the frames."""
    series = pt_series(stored, STARTS, DURATIONS)
    n = len(series)
    for t, row in enumerate(series):
        for ds in row:
            ds.InstanceNumber = (n - 1 - t) * len(row) + int(ds.ImageIndex) % len(row) + 1
            ds.ImageIndex = (n - 1 - t) * len(row) + (int(ds.ImageIndex) - 1) % len(row) + 1
    save_series(series, tmp_path, name=lambda t, k: f"IM_{(n - t) * 100 + k:05d}.dcm")
    _check_frames(read_dynamic(tmp_path), stored)


def test_without_image_index_frames_come_from_acquisition_time(tmp_path: Path, stored) -> None:
    series = pt_series(stored, STARTS, DURATIONS)
    for row in series:
        for ds in row:
            del ds.ImageIndex
    save_series(series, tmp_path)
    _check_frames(read_dynamic(tmp_path), stored)


def test_equal_acquisition_times_fall_back_to_frame_reference_time(tmp_path: Path, stored) -> None:
    """Exports whose Acquisition Time is the scan start in every frame: the starts come from the
    Frame Reference Time less the decay-weighted mean time of each frame (DICOM's definition)."""
    series = pt_series(stored, STARTS, DURATIONS)
    for row in series:
        for ds in row:
            ds.AcquisitionTime = hms(SERIES_SECONDS)
    save_series(series, tmp_path)
    _check_frames(read_dynamic(tmp_path), stored, starts=np.array(STARTS))
    # the decay weighting matters: taking the plain middle would put the last start 63 ms off,
    # far beyond the 1 µs the starts are checked to
    assert DURATIONS[-1] / 2 - mean_time_offset_s(DURATIONS[-1], F18_HALF_LIFE_S) > 0.05


def test_frame_reference_time_that_holds_frame_starts_is_recognised(tmp_path: Path, stored) -> None:
    """Some exports write the frame start in Frame Reference Time (PET2BIDS issue 379); with
    frames of different durations, read as mean times they would overlap: read as starts, with
    a warning."""
    series = pt_series(stored, STARTS, DURATIONS)
    for t, row in enumerate(series):
        for ds in row:
            ds.AcquisitionTime = hms(SERIES_SECONDS)
            ds.FrameReferenceTime = f"{STARTS[t] * 1000:.0f}"
    save_series(series, tmp_path)
    with pytest.warns(MethodWarning, match="Frame Reference Times are the frames' starts"):
        s = read_dynamic(tmp_path)
    _check_frames(s, stored)


def test_content_time_is_the_last_resort_with_a_warning(tmp_path: Path, stored) -> None:
    series = pt_series(stored, STARTS, DURATIONS)
    for t, row in enumerate(series):
        for ds in row:
            del ds.AcquisitionTime, ds.FrameReferenceTime
            ds.ContentTime = hms(SERIES_SECONDS + STARTS[t])
    save_series(series, tmp_path)
    with pytest.warns(MethodWarning, match="taken from the Content Time"):
        _check_frames(read_dynamic(tmp_path), stored)


def test_series_time_after_the_first_frame_gives_times_from_the_first_frame(tmp_path: Path, stored) -> None:
    """A series re-saved later carries a Series Time after its frames (the QIBA SUV procedure's
    case): times are then given from the first frame's start."""
    series = pt_series(stored, [s + 100.0 for s in STARTS], DURATIONS, series_seconds=SERIES_SECONDS)
    for row in series:
        for ds in row:
            ds.SeriesTime = hms(SERIES_SECONDS + 3600.0)
    save_series(series, tmp_path)
    with pytest.warns(MethodWarning, match="Series Time is .* after the first frame's start"):
        s = read_dynamic(tmp_path)
    _check_frames(s, stored)
    assert s.metadata["TimeZero"] == "10:16:40"


def test_late_static_window_keeps_its_start_after_the_scan_start(tmp_path: Path) -> None:
    """A static image reconstructed from the 50-70 min window of a longer scan (Siemens: Series
    Time = scan start, Acquisition Time = window start; dcm2niix issue 983)."""
    stored = stored_frames(1)
    save_series(pt_series(stored, [3000.0], [1200.0]), tmp_path)
    s = read_dynamic(tmp_path)
    assert s.times.start_s.tolist() == [3000.0] and s.times.duration_s.tolist() == [1200.0]
    assert s.metadata["TimeZero"] == "10:15:00"


def test_gated_series_has_no_times_and_says_why(tmp_path: Path) -> None:
    stored = stored_frames(3)
    save_series(pt_series(stored, [0.0] * 3, [600.0] * 3, series_type="GATED"), tmp_path)
    s = read_dynamic(tmp_path)
    assert len(s) == 3 and s.times is None and "GATED" in s.no_times_reason
    for t in range(3):
        np.testing.assert_array_equal(s.volumes[t].data, _expected(stored, t))


def test_frames_without_duration_have_no_times(tmp_path: Path, stored) -> None:
    series = pt_series(stored[:2], STARTS[:2], DURATIONS[:2])
    for row in series:
        for ds in row:
            del ds.ActualFrameDuration
    save_series(series, tmp_path)
    s = read_dynamic(tmp_path)
    assert s.times is None and "Actual Frame Duration" in s.no_times_reason
    with pytest.raises(Exception, match="--min-counts needs the frame times, but the DICOM files have no Actual"):
        s.require_times("--min-counts")


# ----------------------------------------------------------------------------- rule 2: duplicates
def test_copies_beside_each_file_are_one_instance_with_a_warning(tmp_path: Path, stored) -> None:
    paths = save_series(pt_series(stored, STARTS, DURATIONS), tmp_path)
    for p in paths:
        shutil.copy(p, p.with_name(p.stem + " (copy).dcm"))
    with pytest.warns(MethodWarning, match=rf"{len(paths)} duplicate file\(s\) ignored: {len(paths)} instance"):
        s = read_dynamic(tmp_path)
    _check_frames(s, stored)


def test_backup_folder_beside_the_dicom_folder(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored, STARTS, DURATIONS), tmp_path / "DICOM")
    shutil.copytree(tmp_path / "DICOM", tmp_path / "DICOM_backup")
    with pytest.warns(MethodWarning, match="duplicate file") as rec:
        s = read_dynamic(tmp_path)
    _check_frames(s, stored)
    assert "DICOM_backup" in str(rec[0].message)  # the copy named is the backup's
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check_frames(read_dynamic(tmp_path / "DICOM"), stored)


def test_same_sop_instance_uid_with_other_content_is_an_error(tmp_path: Path, stored) -> None:
    paths = save_series(pt_series(stored, STARTS, DURATIONS), tmp_path)
    ds = pydicom.dcmread(str(paths[3]))
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = pydicom.dcmread(str(paths[0])).SOPInstanceUID
    ds.save_as(str(paths[3]))
    with pytest.raises(FileFormatError, match=r"f0_s0\.dcm and .*f0_s3\.dcm have the same SOP Instance UID but"):
        read_dynamic(tmp_path)


def test_different_instances_at_one_position_and_time_are_an_error(tmp_path: Path, stored) -> None:
    """A second export of the same frame (new UIDs) beside the first is not a second frame."""
    series = pt_series(stored[:2], STARTS[:2], DURATIONS[:2])
    save_series(series, tmp_path / "a")
    again = pt_series(stored[:1], STARTS[:1], DURATIONS[:1])
    for ds in again[0]:
        ds.SeriesInstanceUID = series[0][0].SeriesInstanceUID
    save_series(again, tmp_path / "a", name=lambda t, k: f"again_{k}.dcm")
    with pytest.raises(FileFormatError, match=r"again_0\.dcm and .*f0_s0\.dcm are different instances at the same"):
        read_dynamic(tmp_path / "a")


def test_a_gap_in_a_frame_is_an_error_naming_the_frame_and_position(tmp_path: Path, stored) -> None:
    paths = save_series(pt_series(stored, STARTS, DURATIONS), tmp_path)
    (tmp_path / "f2_s1.dcm").unlink()
    assert len(paths) == 20
    with pytest.raises(
        FileFormatError, match=r"frame 2 \(Image Index .*\) has 3 of the 4 slice positions: none at 3 mm"
    ):
        read_dynamic(tmp_path)


def test_overlapping_frame_times_are_an_error_naming_the_files(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored, [0.0, 5.0, 20.0, 50.0, 110.0], DURATIONS), tmp_path)
    with pytest.raises(FileFormatError, match=r"frames overlap: f0_s\d\.dcm runs 10:15:00-10:15:10 and f1_s\d\.dcm"):
        read_dynamic(tmp_path)


def test_slices_of_one_frame_must_agree_on_the_duration(tmp_path: Path, stored) -> None:
    series = pt_series(stored, STARTS, DURATIONS)
    series[1][2].ActualFrameDuration = 12000
    save_series(series, tmp_path)
    with pytest.raises(FileFormatError, match="the slices of frame 1 disagree on Actual Frame Duration"):
        read_dynamic(tmp_path)


def test_unknown_units_are_an_error(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored[:2], STARTS[:2], DURATIONS[:2], units="MLMING"), tmp_path)
    with pytest.raises(FileFormatError, match=r"Units \(0054,1001\) 'MLMING' is not a unit"):
        read_dynamic(tmp_path)


def test_bad_dicom_series_give_one_error_line_in_the_cli(tmp_path: Path, stored, capsys) -> None:
    save_series(pt_series(stored, [0.0, 5.0, 20.0, 50.0, 110.0], DURATIONS), tmp_path / "in")
    code = main(["convert", str(tmp_path / "in"), str(tmp_path / "out.nii.gz")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("Error:") and "frames overlap" in err[0]
    assert not (tmp_path / "out.nii.gz").exists()


# ----------------------------------------------------------------------------- PT dynamic output
SHAPE = (12, 10, 6)


def _series(*, units: str = "Bq/mL", decay: bool = True) -> DynamicSeries:
    base = blob_phantom(SHAPE, affine=grid_affine(SHAPE, 3.0, oblique_deg=(8.0, -4.0, 20.0)))
    durations = np.array([10.0, 10.0, 30.0, 60.0, 300.0])
    times = FrameTimes(np.concatenate([[0.0], np.cumsum(durations)[:-1]]) + 30.0, durations)
    vols = [base.with_data(base.data * 5000.0 * (1 + k)) for k in range(len(durations))]
    meta = {
        "Units": units,
        "TracerName": "FDG",
        "TracerRadionuclide": "F18",
        "InjectedRadioactivity": 200.0,
        "InjectedRadioactivityUnits": "MBq",
        "TimeZero": "09:58:20",
        "ScanStart": 0.0,
        "InjectionStart": -20.0,
        "ImageDecayCorrected": decay,
        "ReconstructionDiameter": 300.0,
    }
    if decay:
        meta["ImageDecayCorrectionTime"] = 0.0
    return DynamicSeries(vols, times, meta)


@pytest.mark.parametrize("decay", [True, False], ids=["decay-corrected", "not-corrected"])
def test_pt_dynamic_round_trip_keeps_frames_times_and_metadata(tmp_path: Path, decay: bool) -> None:
    s = _series(decay=decay)
    out = write_dynamic(tmp_path / "dyn", s)
    back = read_dynamic(out)
    assert len(back) == len(s)
    np.testing.assert_allclose(back.times.start_s, s.times.start_s, atol=1e-6)
    np.testing.assert_allclose(back.times.duration_s, s.times.duration_s, atol=1e-6)
    for a, b in zip(back.volumes, s.volumes, strict=True):
        np.testing.assert_allclose(a.affine, b.affine, atol=1e-4)
        np.testing.assert_allclose(a.data, b.data, atol=float(b.data.max()) / 65535)
    for key in ("Units", "TracerName", "TracerRadionuclide", "TimeZero", "ScanStart", "InjectionStart"):
        assert back.metadata[key] == s.metadata[key], key
    assert back.metadata["InjectedRadioactivity"] == pytest.approx(200.0)
    assert back.metadata["ImageDecayCorrected"] is decay
    assert back.metadata["ReconstructionDiameter"] == 300.0
    if decay:
        assert back.metadata["ImageDecayCorrectionTime"] == 0.0
    headers = [pydicom.dcmread(str(f), stop_before_pixels=True) for f in sorted(out.glob("*.dcm"))]
    assert {h.SeriesType[0] for h in headers} == {"DYNAMIC"} and {int(h.NumberOfTimeSlices) for h in headers} == {5}
    assert sorted(int(h.ImageIndex) for h in headers) == list(range(1, 5 * SHAPE[2] + 1))


def test_pt_dynamic_output_passes_dciodvfy(tmp_path: Path) -> None:
    require_tool("dciodvfy")
    for decay in (True, False):
        out = write_dynamic(tmp_path / f"dyn{decay}", _series(decay=decay))
        files = sorted(out.glob("*.dcm"))
        for f in (files[0], files[len(files) // 2], files[-1]):
            errors, warns = dciodvfy(f)
            assert errors == [], "\n".join(errors)
            unexpected = [
                w for w in warns if not any(a in w for a in ("needed to build DICOMDIR", "attribute <Laterality>"))
            ]
            assert unexpected == [], "\n".join(unexpected)
        exe = require_tool("dcmdump")
        res = subprocess.run([exe, str(files[-1])], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0 and "(0054,1300)" in res.stdout and "(0018,1242)" in res.stdout


def test_kilobecquerel_values_are_stored_as_becquerel(tmp_path: Path) -> None:
    s = _series(units="kBq/mL")
    back = read_dynamic(write_dynamic(tmp_path / "kbq", s))
    assert back.metadata["Units"] == "Bq/mL"
    np.testing.assert_allclose(back.volumes[2].data, s.volumes[2].data * 1000.0, rtol=2e-4, atol=1.0)


def test_reconstruction_diameter_comes_from_like_when_the_metadata_lacks_it(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored[:1], [0.0], [600.0]), tmp_path / "src")
    first = sorted((tmp_path / "src").glob("*.dcm"))[0]
    ds = pydicom.dcmread(str(first))
    ds.ReconstructionDiameter = "350"
    ds.save_as(str(first))
    s = _series()
    meta = {k: v for k, v in s.metadata.items() if k != "ReconstructionDiameter"}
    out = write_dynamic(tmp_path / "out", DynamicSeries(s.volumes, s.times, meta), like=first)
    h = pydicom.dcmread(str(sorted(out.glob("*.dcm"))[0]), stop_before_pixels=True)
    assert float(h.ReconstructionDiameter) == 350.0 and h.PatientID == "PET1"


def test_series_without_times_is_written_and_read_back_without_times(tmp_path: Path) -> None:
    s = _series()
    out = write_dynamic(tmp_path / "gates", DynamicSeries(s.volumes[:3]), modality="PT")
    back = read_dynamic(out)
    assert len(back) == 3 and back.times is None
    assert "share one Acquisition Time" in back.no_times_reason or "Actual Frame Duration" in back.no_times_reason


def test_read_series_and_read_dicom_series_are_the_dynamic_frames(tmp_path: Path, stored) -> None:
    save_series(pt_series(stored, STARTS, DURATIONS), tmp_path)
    a, b = read_series(tmp_path), read_dicom_series(tmp_path)
    for t in range(len(stored)):
        np.testing.assert_array_equal(a[t].data, _expected(stored, t))
        np.testing.assert_array_equal(b[t].data, _expected(stored, t))


def test_twelve_gates_of_an_nm_gated_recon_come_in_gate_order(tmp_path: Path) -> None:
    """Group keys are sorted as numbers: gate 10 comes after gate 9, not after gate 1."""
    from tests.helpers.dicom import item, nm_multiframe, save, seq

    n_gates, n_slices = 12, 2
    stored = np.stack([np.full((3, 4), 10 * g + k, np.uint16) for g in range(n_gates) for k in range(n_slices)])
    ds = nm_multiframe(
        stored,
        image_type="RECON GATED TOMO",
        FrameIncrementPointer=[pydicom.tag.Tag("TimeSlotVector"), pydicom.tag.Tag("SliceVector")],
        TimeSlotVector=[g + 1 for g in range(n_gates) for _ in range(n_slices)],
        SliceVector=[k + 1 for _ in range(n_gates) for k in range(n_slices)],
        NumberOfSlices=n_slices,
        SpacingBetweenSlices="4",
        DetectorInformationSequence=seq(
            item(ImagePositionPatient=[0, 0, 0], ImageOrientationPatient=[1, 0, 0, 0, 1, 0])
        ),
    )
    vols = read_series(save(ds, tmp_path / "gated.dcm"))
    assert [float(v.data[0, 0, 0]) for v in vols] == [10.0 * g for g in range(n_gates)]


def test_frames_across_midnight_and_a_one_frame_static_keep_their_times(tmp_path: Path) -> None:
    s = _series()
    late = DynamicSeries(s.volumes, s.times, {**s.metadata, "TimeZero": "23:58:30", "InjectionStart": -20.0})
    back = read_dynamic(write_dynamic(tmp_path / "midnight", late))
    np.testing.assert_allclose(back.times.start_s, late.times.start_s, atol=1e-6)
    assert back.metadata["TimeZero"] == "23:58:30"
    headers = [pydicom.dcmread(str(f), stop_before_pixels=True) for f in sorted((tmp_path / "midnight").glob("*.dcm"))]
    assert len({h.AcquisitionDate for h in headers}) == 2  # the last frames start the next day
    static = DynamicSeries(s.volumes[:1], FrameTimes([3000.0], [1200.0]), s.metadata)
    back = read_dynamic(write_dynamic(tmp_path / "static", static))
    assert back.times.start_s.tolist() == [3000.0] and back.times.duration_s.tolist() == [1200.0]
    h = pydicom.dcmread(str(sorted((tmp_path / "static").glob("*.dcm"))[0]), stop_before_pixels=True)
    assert h.SeriesType[0] == "STATIC"


def test_enhanced_pet_frames_take_their_times_from_the_frame_content(tmp_path: Path) -> None:
    """Enhanced PET Image Storage (one multi-frame file): volumes by Temporal Position Index,
    times from each frame's Frame Acquisition DateTime and Duration, frames stored in any order."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    from tests.helpers.dicom import item, save, seq

    starts, durs, n_slices = [0.0, 30.0, 90.0], [30.0, 60.0, 120.0], 3
    order = [(t, k) for k in range(n_slices) for t in (2, 0, 1)]  # stored neither by time nor slice
    pix = np.stack([np.full((4, 5), 100 * t + k, np.uint16) for t, k in order])
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = ds.SOPClassUID = "1.2.840.10008.5.1.4.1.1.130"
    ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID = generate_uid()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.Modality, ds.StudyInstanceUID, ds.SeriesInstanceUID = "PT", generate_uid(), generate_uid()
    ds.SeriesDate, ds.SeriesTime = "20250314", "101500"
    ds.NumberOfFrames = len(order)
    ds.Rows, ds.Columns = 4, 5
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.SharedFunctionalGroupsSequence = seq(
        item(
            PlaneOrientationSequence=seq(item(ImageOrientationPatient=[1, 0, 0, 0, 1, 0])),
            PixelMeasuresSequence=seq(item(PixelSpacing=[2.0, 2.0], SliceThickness=3.0)),
            PixelValueTransformationSequence=seq(item(RescaleSlope=1.0, RescaleIntercept=0.0)),
        )
    )
    per = []
    for t, k in order:
        clock = 10 * 3600 + 15 * 60 + starts[t]
        dt = f"20250314{int(clock // 3600):02d}{int(clock % 3600 // 60):02d}{int(clock % 60):02d}.000000"
        per.append(
            item(
                PlanePositionSequence=seq(item(ImagePositionPatient=[0.0, 0.0, 3.0 * k])),
                FrameContentSequence=seq(
                    item(
                        TemporalPositionIndex=t + 1,
                        FrameAcquisitionDateTime=dt,
                        FrameAcquisitionDuration=durs[t] * 1000.0,
                    )
                ),
            )
        )
    ds.PerFrameFunctionalGroupsSequence = seq(*per)
    ds.PixelData = pix.tobytes()
    s = read_dynamic(save(ds, tmp_path / "enhanced.dcm"))
    assert len(s) == 3
    np.testing.assert_allclose(s.times.start_s, starts)
    np.testing.assert_allclose(s.times.duration_s, durs)
    for t in range(3):
        np.testing.assert_array_equal(s.volumes[t].data[0, 0, :], [100 * t + k for k in range(n_slices)])
    assert s.metadata["TimeZero"] == "10:15:00"
