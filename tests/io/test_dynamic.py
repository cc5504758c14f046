"""Dynamic series in and out (gcomreg.io.dynamic): 4-D NIfTI + BIDS-PET sidecar, ECAT 7, and the
refusals of bad input, each one line naming the file and the frame or key."""

from __future__ import annotations

import doctest
import importlib
import json
import warnings
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.bidspet import missing_required, unit_info
from gcomreg.io.dynamic import DynamicSeries, read_dynamic, write_dynamic
from gcomreg.io.images import read_series, read_volume, write_image
from gcomreg.volume import Volume
from tests.helpers.ecat import write_ecat7
from tests.helpers.frames import BIDS_REQUIRED, frames, times


def test_nifti_round_trip_keeps_frames_times_and_every_key(tmp_path: Path) -> None:
    meta = {**BIDS_REQUIRED, "field_of_view": {"radius_mm": 300.0}, "MyLabNote": ["a", 1]}
    s = DynamicSeries(frames(5), times(5), meta)
    out = write_dynamic(tmp_path / "sub-01_pet.nii.gz", s)
    assert out.exists() and (tmp_path / "sub-01_pet.json").exists()
    back = read_dynamic(out)
    assert back.source == "nifti" and len(back) == 5
    np.testing.assert_array_equal(back.times.start_s, s.times.start_s)
    np.testing.assert_array_equal(back.times.duration_s, s.times.duration_s)
    # unknown keys too, nothing lost; the field of view is the frames' (Volume.fov), not metadata
    assert back.metadata == {k: v for k, v in meta.items() if k != "field_of_view"}
    assert {v.fov.radius_mm for v in back.volumes} == {300.0}
    for a, b in zip(back.volumes, s.volumes, strict=True):
        np.testing.assert_array_equal(a.data, b.data)
        np.testing.assert_allclose(a.affine, b.affine, atol=1e-6)
    side = json.loads((tmp_path / "sub-01_pet.json").read_text())
    assert side["FrameTimesStart"] == [0.0, 10.0, 20.0, 50.0, 110.0]
    assert side["FrameDuration"] == [10.0, 10.0, 30.0, 60.0, 120.0]
    assert missing_required(side) == [] and side["field_of_view"]["radius_mm"] == 300.0
    again = write_dynamic(tmp_path / "again_pet.nii.gz", back)
    side_again = json.loads(again.with_name("again_pet.json").read_text())
    assert side_again.pop("field_of_view")["radius_mm"] == side.pop("field_of_view")["radius_mm"] == 300.0
    assert side_again == side


def test_three_d_image_is_a_one_frame_series(tmp_path: Path) -> None:
    vol = frames(1)[0]
    write_image(tmp_path / "static.nii.gz", vol)
    s = read_dynamic(tmp_path / "static.nii.gz")
    assert len(s) == 1 and s.times is None and "no sidecar" in s.no_times_reason
    (tmp_path / "static.json").write_text(json.dumps({"FrameTimesStart": [600], "FrameDuration": [1200]}))
    s = read_dynamic(tmp_path / "static.nii.gz")
    assert s.times is not None and s.times.start_s.tolist() == [600.0] and s.times.duration_s.tolist() == [1200.0]
    (tmp_path / "static.json").write_text(json.dumps({"FrameTimesStart": 600, "FrameDuration": 1200}))
    assert read_dynamic(tmp_path / "static.nii.gz").times.duration_s.tolist() == [1200.0]


def test_series_without_times_says_why_and_require_times_refuses(tmp_path: Path) -> None:
    write_image(tmp_path / "dyn.nii.gz", frames(3))
    (tmp_path / "dyn.json").write_text(json.dumps({"Units": "Bq/mL"}))
    s = read_dynamic(tmp_path / "dyn.nii.gz")
    assert s.times is None and s.metadata == {"Units": "Bq/mL"}
    with pytest.raises(InputError, match=r"dyn\.nii\.gz: --min-counts needs the frame times, but dyn\.json has no"):
        s.require_times("--min-counts")


def test_gcomreg_documents_beside_an_image_are_not_frame_times(tmp_path: Path) -> None:
    write_image(tmp_path / "labels.nii.gz", frames(1))
    (tmp_path / "labels.json").write_text(json.dumps({"schema": "gcomreg-labels/1", "labels": []}))
    s = read_dynamic(tmp_path / "labels.nii.gz")
    assert s.times is None and s.metadata == {} and "gcomreg-labels/1" in s.no_times_reason


def test_read_series_and_write_image_go_through_the_dynamic_reader(tmp_path: Path) -> None:
    s = DynamicSeries(frames(3), times(3), {"Units": "kBq/mL"})
    write_dynamic(tmp_path / "d.nii.gz", s)
    vols = read_series(tmp_path / "d.nii.gz")
    assert len(vols) == 3
    np.testing.assert_array_equal(vols[2].data, s.volumes[2].data)
    with pytest.raises(FileFormatError, match="expected a 3-D image, got 3 frames"):
        read_volume(tmp_path / "d.nii.gz")


def _write_4d(path: Path, n: int) -> None:
    write_image(path, frames(n))


@pytest.mark.parametrize(
    ("sidecar", "message"),
    [
        (
            {"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 10]},
            r"FrameDuration has 2 value\(s\) but d\.nii\.gz has 3",
        ),
        (
            {"FrameTimesStart": [0, 10], "FrameDuration": [10, 10, 10]},
            r"FrameTimesStart has 2 value\(s\) but d\.nii\.gz has 3",
        ),
        ({"FrameTimesStart": [0, 20, 10], "FrameDuration": [10, 10, 10]}, "frames 1 and 2 are not in time order"),
        ({"FrameTimesStart": [0, 5, 30], "FrameDuration": [10, 10, 10]}, "frames 0 and 1 overlap"),
        ({"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 0, 10]}, "frame 1: duration 0 s"),
        (
            {"FrameTimesStart": [0, 10, "20"], "FrameDuration": [10, 10, 10]},
            r"FrameTimesStart\[2\] is '20', not a number",
        ),
        ({"FrameTimesStart": [0, 10, 20]}, "has FrameTimesStart but no FrameDuration"),
        (
            {"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 10, 10], "Units": "furlongs"},
            "Units 'furlongs' is not",
        ),
        (
            {"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 10, 10], "ImageDecayCorrected": "yes"},
            "ImageDecayCorrected",
        ),
        (
            {"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 10, 10], "TimeZero": "25:00:00"},
            "TimeZero '25:00:00'",
        ),
        ({"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, 10, 10], "InjectionStart": "early"}, "InjectionStart"),
    ],
    ids=[
        "short-durations",
        "short-starts",
        "unsorted",
        "overlapping",
        "zero-duration",
        "text-start",
        "start-without-duration",
        "unknown-units",
        "decay-not-boolean",
        "bad-time-zero",
        "bad-injection-start",
    ],
)
def test_bad_sidecars_are_refused_naming_the_sidecar_and_key(tmp_path: Path, sidecar: dict, message: str) -> None:
    _write_4d(tmp_path / "d.nii.gz", 3)
    (tmp_path / "d.json").write_text(json.dumps(sidecar))
    with pytest.raises(FileFormatError, match=message) as info:
        read_dynamic(tmp_path / "d.nii.gz")
    assert "d.json" in str(info.value) and "\n" not in str(info.value)


def test_sidecar_that_is_not_json_or_not_an_object(tmp_path: Path) -> None:
    _write_4d(tmp_path / "d.nii.gz", 2)
    (tmp_path / "d.json").write_text("{ not json")
    with pytest.raises(FileFormatError, match=r"d\.json: not valid JSON \(line 1"):
        read_dynamic(tmp_path / "d.nii.gz")
    (tmp_path / "d.json").write_text("[1, 2]")
    with pytest.raises(FileFormatError, match="must be a JSON object"):
        read_dynamic(tmp_path / "d.nii.gz")
    (tmp_path / "d.json").write_text('{"FrameTimesStart": [0, NaN], "FrameDuration": [1, 1]}')
    with pytest.raises(FileFormatError, match=r"FrameTimesStart\[1\] is nan, not a finite"):
        read_dynamic(tmp_path / "d.nii.gz")


def test_non_finite_voxels_are_refused(tmp_path: Path) -> None:
    data = np.stack([f.data for f in frames(2)], axis=-1)
    data[1, 2, 3, 1] = np.nan
    nib.save(nib.Nifti1Image(data, np.eye(4)), str(tmp_path / "nan.nii.gz"))
    with pytest.raises(FileFormatError, match=r"nan\.nii\.gz: 1 voxel\(s\) are NaN or Inf"):
        read_dynamic(tmp_path / "nan.nii.gz")
    vols = frames(2)
    bad = vols[1].data.copy()
    bad[0, 0, 0] = np.inf
    with pytest.raises(InputError, match="frame 1 holds NaN or Inf"):
        DynamicSeries([vols[0], vols[1].with_data(bad)])


def test_frames_of_unequal_grids_are_refused() -> None:
    vols = frames(3)
    moved = Volume(vols[2].data, vols[2].affine @ np.diag([1.0, 1.0, 1.02, 1.0]))
    with pytest.raises(InputError, match=r"frame 2's affine differs from frame 0's .* frames of unequal grids"):
        DynamicSeries([vols[0], vols[1], moved])
    small = Volume(vols[1].data[:-1], vols[1].affine)
    with pytest.raises(InputError, match=r"frame 1 has shape \(9, 9, 8\), frame 0 \(10, 9, 8\)"):
        DynamicSeries([vols[0], small])
    with pytest.raises(InputError, match="3 frame times for 2 frames"):
        DynamicSeries(vols[:2], times(3))


def test_write_is_both_files_or_neither(tmp_path: Path) -> None:
    s = DynamicSeries(frames(2), times(2), {"Units": "Bq/mL", "bad": object()})
    with pytest.raises(InputError, match="cannot be written as JSON"):
        write_dynamic(tmp_path / "x.nii.gz", s)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_bids_named_output_warns_about_missing_required_keys(tmp_path: Path) -> None:
    s = DynamicSeries(frames(2), times(2), {"Units": "Bq/mL"})
    with pytest.warns(MethodWarning, match="BIDS-PET requires Manufacturer, ManufacturersModelName, TracerName"):
        write_dynamic(tmp_path / "sub-01_pet.nii.gz", s)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_dynamic(tmp_path / "corrected.nii.gz", s)  # not a BIDS name: no warning
        write_dynamic(tmp_path / "sub-02_pet.nii.gz", DynamicSeries(frames(2), times(2), BIDS_REQUIRED))


def test_units_are_classified() -> None:
    assert unit_info("Bq/mL").kind == "concentration"
    assert unit_info("BQML").name == "Bq/mL"
    assert unit_info("kBq/cc").to_bq_per_ml == 1000.0
    assert unit_info("CNTS").kind == "counts"
    assert unit_info("PROPCPS").kind == "rate"
    assert unit_info("g/mL").kind == "suv"
    assert unit_info("Bq") is None
    s = DynamicSeries(frames(1), None, {"Units": "Bq/cc"})
    assert s.units == "Bq/mL" and s.units_kind == "concentration"


def test_subset_and_with_volumes_keep_times_and_metadata() -> None:
    s = DynamicSeries(frames(4), times(4), {"Units": "Bq/mL"})
    sub = s.subset([1, 3])
    assert sub.times.start_s.tolist() == [10.0, 50.0] and sub.metadata == {"Units": "Bq/mL"}
    again = s.with_volumes([v.with_data(v.data * 2) for v in s.volumes])
    assert again.times == s.times and len(again) == 4


# ----------------------------------------------------------------------------- ECAT 7
def _ecat_frames(n: int, shape=(6, 5, 4)) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.integers(0, 4000, shape).astype(np.float64) * 0.25 * (k + 1) for k in range(n)]


def test_ecat_frames_times_and_metadata(tmp_path: Path) -> None:
    fr = _ecat_frames(3)
    p = write_ecat7(tmp_path / "scan.v", fr, [0, 10000, 30000], [10000, 20000, 60000])
    s = read_dynamic(p)
    assert s.source == "ecat" and len(s) == 3
    for a, b in zip(s.volumes, fr, strict=True):
        np.testing.assert_array_equal(a.data, b.astype(np.float32))
    assert s.times.start_s.tolist() == [0.0, 10.0, 30.0] and s.times.duration_s.tolist() == [10.0, 20.0, 60.0]
    np.testing.assert_allclose(np.diag(s.volumes[0].affine)[:3], [2.0, 2.0, 3.0])  # cm in the header, mm here
    m = s.metadata
    assert (m["Units"], m["TracerName"], m["TracerRadionuclide"]) == ("Bq/mL", "FDG", "F18")
    assert m["TimeZero"] == "22:13:20" and m["ScanStart"] == 0.0 and m["InjectionStart"] == -60.0
    assert m["ImageDecayCorrected"] is True and m["ImageDecayCorrectionTime"] == 0.0
    assert read_series(p)[2].shape == (6, 5, 4)


def test_ecat_values_are_nibabels_and_frames_stored_out_of_order_come_in_time_order(tmp_path: Path) -> None:
    fr = _ecat_frames(3)
    p = write_ecat7(
        tmp_path / "hfs.v", fr, [30000, 0, 10000], [60000, 10000, 20000], calibration=2.0, patient_orientation=3
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        peer = nib.ecat.load(str(p)).get_fdata()
    s = read_dynamic(p)
    assert s.times.start_s.tolist() == [0.0, 10.0, 30.0]
    for t, stored_as in enumerate([1, 2, 0]):  # the frame that starts at 0 s is stored second
        np.testing.assert_allclose(s.volumes[t].data, peer[..., stored_as], rtol=1e-6)


def test_ecat_bad_input_is_refused_naming_the_file(tmp_path: Path) -> None:
    fr = _ecat_frames(2)
    p = write_ecat7(tmp_path / "overlap.v", fr, [0, 5000], [10000, 10000])
    with pytest.raises(FileFormatError, match=r"overlap\.v: frames 0 and 1 overlap"):
        read_dynamic(p)
    p = write_ecat7(tmp_path / "same.v", fr, [0, 0], [10000, 10000])
    with pytest.raises(FileFormatError, match=r"same\.v: frames 0 and 1 both start at 0 s"):
        read_dynamic(p)
    p = write_ecat7(tmp_path / "zero.v", fr, [0, 10000], [10000, 0])
    with pytest.raises(FileFormatError, match=r"zero\.v: frame 1: duration 0 s"):
        read_dynamic(p)
    p = write_ecat7(tmp_path / "units.v", fr, [0, 10000], [10000, 10000], data_units=b"furlongs")
    assert "Units" not in read_dynamic(p).metadata  # ECAT's free text: unknown units are left out
    p = write_ecat7(tmp_path / "grid.v", [fr[0], fr[1][:, :, :3]], [0, 10000], [10000, 10000])
    with pytest.raises(FileFormatError, match=r"grid\.v: frame 1 has shape \(6, 5, 3\), frame 0 \(6, 5, 4\)"):
        read_dynamic(p)
    (tmp_path / "cut.v").write_bytes((tmp_path / "overlap.v").read_bytes()[:1500])
    with pytest.raises(FileFormatError, match=r"cut\.v: "):
        read_dynamic(tmp_path / "cut.v")


def test_a_stir_data_file_named_v_is_not_taken_for_ecat(tmp_path: Path) -> None:
    (tmp_path / "image.v").write_bytes(np.zeros(64, np.float32).tobytes())
    with pytest.raises(FileFormatError, match="unknown image format"):
        read_dynamic(tmp_path / "image.v")


@pytest.mark.parametrize("name", ["gcomreg.io.bidspet", "gcomreg.timing"])
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
