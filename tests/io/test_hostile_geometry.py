"""One validated acquisition geometry (issue 25, item 1) and size checks before allocation (item 2).

Every number of an acquisition geometry is checked where it enters, whatever the format: the
NIfTI projection sidecar, an NM TOMO DICOM file, SIMIND (``.h00``) and STIR (``.hs``) Interfile
headers. A value that is not finite or outside its physical range (``gcomreg.geometry.LIMITS``)
is one ``Error:`` line naming the file and the key, never an internal error (exit 3) nor a
silent all-zero image. Each key is tried with the values a corrupt header or a wrong unit gives:
inf, -inf, NaN, 0, negative, huge and tiny. The ranges' edges are accepted.

The size checks: headers claiming far more data than their files hold are refused before any
array of that size is made, measured with ``tracemalloc`` as the NIfTI check is
(tests/io/test_hostile_files.py).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import tracemalloc
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pydicom
import pytest
from pydicom.uid import RLELossless

from gcomreg.cli.main import main
from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import LIMITS, AcquisitionGeometry, Collimator, EnergyWindow, ProjectionData, check_number
from gcomreg.io.dicom import read_dicom_series
from gcomreg.io.images import read_projection_file, read_volume, write_image, write_projection_file
from gcomreg.io.interfile import read_interfile_projections
from gcomreg.volume import Volume
from tests.helpers.geometry import acquisition, dicom_set, set_json, set_key

INF, NAN = math.inf, math.nan
#: The values a corrupt header, a wrong unit or a typo gives.
EXTREMES = [INF, -INF, NAN, 0.0, -1.0, 1e300, 1e-300]


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One acquisition in every projection format: p.nii.gz (+ p.json), p.hs, p.h00, p.dcm."""
    d = tmp_path_factory.mktemp("geometry")
    data = acquisition()
    for name in ("p.nii.gz", "p.hs", "p.h00", "p.dcm"):
        write_projection_file(d / name, data)
    return d


def _copy(base: Path, d: Path, name: str) -> Path:
    """Copy projection file ``name`` of ``base`` (with its companions) into ``d``."""
    stem = name.split(".")[0]
    for f in base.glob(f"{stem}.*"):
        shutil.copy(f, d / f.name)
    return d / name


# ----------------------------------------------------------------------------- the sidecar


SIDECAR = [  # (key path in "geometry", how the message names it, the values that must be refused)
    (("bin_mm",), "geometry.bin_mm", EXTREMES),
    (("radius_mm",), "geometry.radius_mm[0]", EXTREMES),
    (("angles_deg",), "geometry.angles_deg[0]", [INF, -INF, NAN, 1e300, -1e300]),
    (("collimator", "fwhm_at_face_mm"), "geometry.collimator.fwhm_at_face_mm", [INF, -INF, NAN, 0.0, -1.0, 1e300]),
    (("collimator", "fwhm_slope"), "geometry.collimator.fwhm_slope", [INF, NAN, -0.1, 5.0, 1e300]),
    (("n_u",), "geometry.n_u", [0, -8, 10**9, 8.5, INF]),
    (("n_v",), "geometry.n_v", [0, -6, 10**9, NAN]),
    (("windows", 0, "center_kev"), "geometry.windows[0].center_kev", [INF, NAN, -140.0, 1e6]),
    (("windows", 0, "width_kev"), "geometry.windows[0].width_kev", [INF, NAN, -28.0, 1e6]),
]


@pytest.mark.parametrize(("key", "named", "values"), SIDECAR, ids=[s[1] for s in SIDECAR])
def test_every_sidecar_number_is_range_checked_and_named(base, tmp_path, key, named, values):
    for value in values:
        p = _copy(base, tmp_path, "p.nii.gz")
        doc = json.loads((tmp_path / "p.json").read_text())
        set_json(doc, key, value)
        (tmp_path / "p.json").write_text(json.dumps(doc))  # inf and NaN as JSON's Infinity / NaN
        with pytest.raises(FileFormatError) as exc:
            read_projection_file(p)
        msg = str(exc.value)
        assert str(tmp_path / "p.json") in msg and named in msg, (value, msg)


# ----------------------------------------------------------------------------- Interfile


def _text(value: float) -> str:
    return {INF: "inf", -INF: "-inf"}.get(value, "nan" if value != value else f"{value:g}")


INTERFILE = [  # (key as the header spells it, the values that must be refused)
    ("scaling factor (mm/pixel) [1]", EXTREMES),
    ("Radius", EXTREMES),
    ("start angle", [INF, -INF, NAN, 1e300]),
    ("extent of rotation", [INF, NAN, 0.0, -360.0, 1e300]),
    ("matrix size [1]", [0.0, -8.0, 1e9, 8.5, INF, NAN]),
    ("number of projections", [0.0, -8.0, 2e7, INF, NAN]),
    ("gcomreg collimator fwhm at face (mm)", [INF, NAN, 0.0, -4.0, 1e300]),
    ("gcomreg collimator fwhm slope", [INF, NAN, -0.1, 5.0]),
    ("data offset in bytes", [-8.0, INF, NAN, 0.5]),
]


@pytest.mark.parametrize("suffix", [".hs", ".h00"])
@pytest.mark.parametrize(("key", "values"), INTERFILE, ids=[k for k, _ in INTERFILE])
def test_every_interfile_number_is_range_checked_and_named(base, tmp_path, suffix, key, values):
    p = _copy(base, tmp_path, f"p{suffix}")
    good = p.read_text(encoding="utf-8")
    for value in values:
        p.write_text(set_key(good, key, _text(value)), encoding="utf-8")
        with pytest.raises(FileFormatError) as exc:
            read_interfile_projections(p)
        msg = str(exc.value)
        assert str(p) in msg and repr(key) in msg, (value, msg)


@pytest.mark.parametrize("suffix", [".hs", ".h00"])
def test_interfile_energy_levels_are_checked(base, tmp_path, suffix):
    p = _copy(base, tmp_path, f"p{suffix}")
    key = "energy window lower level" + (" [1]" if suffix == ".hs" else "")
    good = p.read_text(encoding="utf-8")
    for value in ("inf", "nan", "-5", "1e9"):
        p.write_text(set_key(good, key, value), encoding="utf-8")
        with pytest.raises(FileFormatError, match=re.escape(str(p)) + ".*energy window lower level"):
            read_interfile_projections(p)


def test_interfile_radii_lists_and_orbit_files_are_checked(tmp_path):
    data = acquisition()
    g = data.geometry
    moved = AcquisitionGeometry(
        angles_deg=g.angles_deg, radius_mm=tuple(180.0 + np.arange(8)), n_u=8, n_v=6, bin_mm=4.5
    )
    noncircular = ProjectionData(moved, data.windows)
    write_projection_file(tmp_path / "n.hs", noncircular)
    text = (tmp_path / "n.hs").read_text()
    (tmp_path / "n.hs").write_text(
        re.sub(r"radii := \{[^}]*\}", "radii := {" + ", ".join(["180"] * 7 + ["inf"]) + "}", text)
    )
    with pytest.raises(FileFormatError, match=r"n\.hs: 'radii'\[7\] = inf: the radius of rotation"):
        read_interfile_projections(tmp_path / "n.hs")
    write_projection_file(tmp_path / "n.h00", noncircular)  # SIMIND: the .cor orbit file, cm
    text = (tmp_path / "n.h00").read_text()
    (tmp_path / "n.h00").write_text(re.sub(r"\nradii := \{[^}]*\}", "", text))
    (tmp_path / "n.cor").write_text("18.0\n" * 7 + "-1.0\n")
    with pytest.raises(FileFormatError, match=r"n\.cor: the radius\[7\] = -10: .*\(read in cm, times 10\)"):
        read_interfile_projections(tmp_path / "n.h00")
    (tmp_path / "n.cor").write_text("18.0\n" * 7 + "nan\n")
    with pytest.raises(FileFormatError, match=r"n\.cor: the radius\[7\] = nan"):
        read_interfile_projections(tmp_path / "n.h00")


# ----------------------------------------------------------------------------- DICOM NM TOMO


DICOM = [  # (element, how the message names it, the values that must be refused)
    (
        "RotationInformationSequence.StartAngle",
        "RotationInformationSequence[1].StartAngle",
        ["inf", "-inf", "nan", "1e300"],
    ),
    (
        "RotationInformationSequence.AngularStep",
        "RotationInformationSequence[1].AngularStep",
        ["inf", "nan", "0", "-45", "1e300", "1e-300"],
    ),
    ("DetectorInformationSequence.StartAngle", "DetectorInformationSequence[1].StartAngle", ["inf", "nan", "1e300"]),
    (
        "DetectorInformationSequence.RadialPosition",
        "DetectorInformationSequence[1].RadialPosition",
        ["inf", "-inf", "nan", "0", "-200", "1e300", "1e-300"],
    ),
    ("PixelSpacing", "PixelSpacing[0]", ["inf", "nan", "0", "-4.5", "1e300", "1e-300"]),
    (
        "EnergyWindowInformationSequence.EnergyWindowRangeSequence.EnergyWindowLowerLimit",
        "EnergyWindowLowerLimit",
        ["inf", "nan", "-10", "1e9"],
    ),
    ("RescaleSlope", "Rescale Slope", ["inf", "nan", "-1", "1e300", "1e-300"]),  # overflow, underflow of float32
    ("RescaleIntercept", "Rescale Intercept", ["inf", "nan", "1e300"]),
]


@pytest.mark.parametrize(("element", "named", "values"), DICOM, ids=[d[1] for d in DICOM])
def test_every_nm_tomo_number_is_range_checked_and_named(base, tmp_path, element, named, values):
    for value in values:
        ds = pydicom.dcmread(str(base / "p.dcm"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pydicom warns of invalid DS values: that is the point
            dicom_set(ds, element, value)
            ds.save_as(str(tmp_path / "bad.dcm"))
            with pytest.raises(FileFormatError) as exc:
                read_projection_file(tmp_path / "bad.dcm")
        msg = str(exc.value)
        assert str(tmp_path / "bad.dcm") in msg and named in msg, (value, msg)


def test_nm_tomo_frame_vectors_must_describe_complete_windows(base, tmp_path):
    ds = pydicom.dcmread(str(base / "p.dcm"))
    ds.EnergyWindowVector = [1] * 7 + [3]  # a window 3 of 3, but window 2 never appears
    ds.save_as(str(tmp_path / "w.dcm"))
    with pytest.raises(FileFormatError, match="never names window 2"):
        read_projection_file(tmp_path / "w.dcm")
    ds.EnergyWindowVector = [1] * 8
    ds.AngularViewVector = [1, 2, 3, 4, 5, 6, 7, 7]  # view 7 twice, view 8 never
    ds.save_as(str(tmp_path / "v.dcm"))
    with pytest.raises(FileFormatError, match="frames 7 and 8 are both"):
        read_projection_file(tmp_path / "v.dcm")
    ds.AngularViewVector = [1, 2, 3, 4, 5, 6, 7, 60000]
    ds.save_as(str(tmp_path / "k.dcm"))
    with pytest.raises(FileFormatError, match="AngularViewVector holds 60000"):
        read_projection_file(tmp_path / "k.dcm")


@pytest.mark.parametrize("name", ["p.nii.gz", "p.hs", "p.h00"])
def test_projections_without_a_single_count_are_read_with_a_warning(tmp_path, name):
    """Every reconstruction of them is zero: a warning says so, rather than a silent zero image."""
    data = acquisition()
    empty = ProjectionData(data.geometry, {"photopeak": np.zeros_like(data.photopeak)})
    write_projection_file(tmp_path / name, empty)
    with pytest.warns(MethodWarning, match="holds no counts"):
        read_projection_file(tmp_path / name)


# ----------------------------------------------------------------------------- the CLI
def _one_error(capsys: pytest.CaptureFixture[str], args: list[Any]) -> str:
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("Error:")]
    assert code == 1 and len(lines) == 1 and "internal error" not in err, (args, code, err)
    return lines[0]


def test_the_issues_examples_are_one_error_line_naming_file_and_key(base, tmp_path, capsys):
    """Radius := inf (was exit 3), a collimator FWHM of Infinity, a bin of 1e-300 mm (exit 3) and
    of 1e300 mm (exit 0 with an unreadable image), StartAngle inf and AngularStep nan (exit 0
    with an all-zero image)."""
    out = tmp_path / "r.nii.gz"
    p = _copy(base, tmp_path, "p.hs")
    p.write_text(set_key(p.read_text(), "Radius", "inf"))
    assert "p.hs: 'Radius' = inf" in _one_error(capsys, ["reconstruct", p, "-o", out, "-q"])
    for key, value in ((("collimator", "fwhm_at_face_mm"), INF), (("bin_mm",), 1e-300), (("bin_mm",), 1e300)):
        q = _copy(base, tmp_path, "p.nii.gz")
        doc = json.loads((tmp_path / "p.json").read_text())
        set_json(doc, key, value)
        (tmp_path / "p.json").write_text(json.dumps(doc))
        line = _one_error(capsys, ["reconstruct", q, "-o", out, "-q"])
        assert "p.json: geometry." + ".".join(key) in line
    for element, value in (("StartAngle", "inf"), ("AngularStep", "nan")):
        ds = pydicom.dcmread(str(base / "p.dcm"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds.RotationInformationSequence[0][element].value = value
            ds.save_as(str(tmp_path / "t.dcm"))
        line = _one_error(capsys, ["reconstruct", tmp_path / "t.dcm", "-o", out, "-q"])
        assert f"t.dcm: RotationInformationSequence[1].{element} = {value}" in line
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))


def test_the_lesser_points_negative_offset_and_nan_extent(base, tmp_path, capsys):
    p = _copy(base, tmp_path, "p.hs")
    good = p.read_text()
    p.write_text(set_key(good, "data offset in bytes", "-8"))  # was "[Errno 22] Invalid argument"
    line = _one_error(capsys, ["convert", p, tmp_path / "c.nii.gz"])
    assert "p.hs: 'data offset in bytes' := -8" in line
    h = _copy(base, tmp_path, "p.h00")
    h.write_text(set_key(h.read_text(), "extent of rotation", "nan"))  # was "a window mismatch"
    line = _one_error(capsys, ["convert", h, tmp_path / "c.nii.gz"])
    assert "p.h00: 'extent of rotation' = nan" in line and "window" not in line


# ----------------------------------------------------------------------------- the ranges
def test_the_ranges_edges_are_accepted_and_just_beyond_refused():
    for quantity, lim in LIMITS.items():
        check_number(lim.high, quantity, where="x")
        with pytest.raises(InputError):
            check_number(lim.high * (1 + 1e-9) + 1e-9, quantity, where="x")
        if not lim.low_open:
            check_number(lim.low, quantity, where="x")
        else:
            with pytest.raises(InputError):
                check_number(lim.low, quantity, where="x")
        for bad in (INF, -INF, NAN, "abc", None, True):
            with pytest.raises(InputError, match="must be"):
                check_number(bad, quantity, where="x")


@pytest.mark.parametrize(
    ("field", "value"),
    [("bin_mm", 0.01), ("bin_mm", 100.0), ("radius_mm", (1.0,)), ("radius_mm", (1000.0,)), ("n_u", 1)],
)
def test_geometries_at_the_edges_read_back(tmp_path, field, value):
    data = acquisition()
    g = data.geometry
    kw = dict(angles_deg=g.angles_deg, radius_mm=g.radius_mm, n_u=g.n_u, n_v=g.n_v, bin_mm=g.bin_mm)
    kw[field] = value
    edge = AcquisitionGeometry(**kw)  # type: ignore[arg-type]
    counts = np.ones((edge.n_views, edge.n_u, edge.n_v), np.float32)
    for name in ("e.nii.gz", "e.hs", "e.h00", "e.dcm"):
        back = read_projection_file(write_projection_file(tmp_path / name, ProjectionData(edge, {"photopeak": counts})))
        assert back.geometry.bin_mm == pytest.approx(edge.bin_mm) and back.geometry.n_u == edge.n_u
        np.testing.assert_allclose(back.geometry.radius_mm, edge.radius_mm)


def test_the_geometry_itself_refuses_what_the_readers_refuse():
    g = acquisition().geometry
    kw = dict(angles_deg=g.angles_deg, radius_mm=g.radius_mm, n_u=g.n_u, n_v=g.n_v, bin_mm=g.bin_mm)
    for field, value, match in [
        ("bin_mm", 1e300, "bin_mm = 1e"),
        ("bin_mm", NAN, "bin_mm = nan"),
        ("radius_mm", (INF,), r"radius_mm\[0\] = inf"),
        ("angles_deg", (NAN,) * 8, r"angles_deg\[0\] = nan"),
        ("n_u", 0, "n_u = 0"),
        ("n_v", 10**6, "n_v = 1000000"),
    ]:
        with pytest.raises(InputError, match=match):
            AcquisitionGeometry(**{**kw, field: value})  # type: ignore[arg-type]
    with pytest.raises(InputError, match="fwhm_slope = inf"):
        Collimator(4.0, INF)
    with pytest.raises(InputError, match="reaches below 0 keV"):
        EnergyWindow("photopeak", 10.0, 30.0)
    with pytest.raises(InputError, match="distinct names"):
        g.with_windows((EnergyWindow("photopeak", 140.5, 28.1), EnergyWindow("photopeak", 120.0, 6.0)))


# ----------------------------------------------------------------------------- size checks
def _peak(call: Callable[[], object], match: str) -> int:
    """Peak traced memory (bytes) of ``call``, which must raise a FileFormatError matching ``match``."""
    tracemalloc.start()
    try:
        with pytest.raises(FileFormatError, match=match):
            call()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak


@pytest.mark.parametrize("suffix", [".hs", ".h00"])
def test_interfile_projection_claims_are_refused_before_allocating(base, tmp_path, suffix):
    p = _copy(base, tmp_path, f"p{suffix}")
    good = p.read_text()
    # the issue's claim: 20 000 000 projections over a small data file (was 1.3 GB and 5 s)
    p.write_text(set_key(good, "number of projections", "20000000"))
    assert _peak(lambda: read_interfile_projections(p), "number of views") < 2**20
    # within every range (10 000 views of 1024 x 1024 bins: 42 GB), but not in the data file
    text = set_key(set_key(good, "number of projections", "10000"), "matrix size [1]", "1024")
    p.write_text(set_key(text, "matrix size [2]", "1024"))
    assert _peak(lambda: read_interfile_projections(p), r"bytes, but the header .* claims 10000 projections") < 2**20


def test_a_simind_window_claiming_too_much_is_refused_before_any_window_is_read(tmp_path):
    w = (EnergyWindow("photopeak", 140.5, 28.1), EnergyWindow("scatter_lower", 120.0, 6.0))
    write_projection_file(tmp_path / "s.h00", acquisition(windows=w))
    second = tmp_path / "s_w2.h00"
    second.write_text(set_key(second.read_text(), "number of projections", "9999"))
    assert _peak(lambda: read_interfile_projections(tmp_path / "s.h00"), r"s_w2\.a00: .* claims 9999") < 2**18


def test_interfile_image_claims_are_refused_before_allocating(tmp_path):
    hv = write_image(tmp_path / "i.hv", Volume(np.ones((6, 5, 4), np.float32), np.eye(4)))
    good = hv.read_text()
    for i in (1, 2, 3):
        hv.write_text(
            set_key(
                set_key(set_key(good, "matrix size [1]", "65535"), "matrix size [2]", "65535"),
                f"matrix size [{i}]",
                "65535",
            )
        )
        assert _peak(lambda: read_volume(hv), r"i\.v: 480 bytes, but the header i\.hv claims 65535x65535x") < 2**20
    hv.write_text(set_key(good, "matrix size [3]", "1e300"))
    with pytest.raises(FileFormatError, match="'matrix size \\[3\\]' = 1e\\+300: the number of voxels"):
        read_volume(hv)


def _encapsulated_nm(tmp_path: Path, *, frames_claimed: int) -> Path:
    """An NM image with RLE-compressed pixel data of 2 frames, its header claiming more."""
    src = write_image(tmp_path / "src.dcm", Volume(np.arange(8 * 6 * 2, dtype=np.float32).reshape(8, 6, 2), np.eye(4)))
    ds = pydicom.dcmread(str(src))
    ds.compress(RLELossless, encoding_plugin="pydicom")
    assert len(list(pydicom.encaps.generate_fragments(ds.PixelData))) >= 2
    ds.NumberOfFrames = frames_claimed
    for kw in ("SliceVector",):
        if kw in ds:
            ds[kw].value = list(range(1, frames_claimed + 1)) if frames_claimed < 100 else [1, 2]
    out = tmp_path / f"rle{frames_claimed}.dcm"
    ds.save_as(str(out))
    return out


def test_compressed_multiframe_claims_are_refused_before_decoding(tmp_path):
    ok = _encapsulated_nm(tmp_path, frames_claimed=2)
    assert read_dicom_series(ok)[0].shape == (8, 6, 2)
    big = _encapsulated_nm(tmp_path, frames_claimed=2_000_000)  # 2e6 frames of 6 x 8 from 2 fragments
    peak = _peak(lambda: read_dicom_series(big), "claims 2000000 frames but the compressed pixel data hold 2")
    assert peak < 2**22


class _NoMemory:
    """Image data whose conversion to an array fails as a real gzip bomb does under a memory limit."""

    def __array__(self, *args: Any, **kwargs: Any) -> Any:
        raise MemoryError  # numpy's own MemoryError may carry no text at all


def test_a_memory_error_names_what_did_not_fit(tmp_path, capsys, monkeypatch):
    """The gzip bomb's refusal said 'does not fit in memory ()': an empty MemoryError's text."""
    import gcomreg.io.nifti as nifti

    write_image(tmp_path / "a.nii.gz", Volume(np.ones((6, 5, 4), np.float32), np.eye(4)))
    load = nifti.nib.load

    def bomb(path: str) -> Any:
        img = load(path)
        img._dataobj = _NoMemory()
        return img

    monkeypatch.setattr(nifti.nib, "load", bomb)
    line = _one_error(capsys, ["convert", tmp_path / "a.nii.gz", tmp_path / "b.nii.gz"])
    assert "()" not in line and "does not fit in memory (6x5x4 voxels as float32: 480 bytes)" in line


def test_cli_refuses_the_issues_claim_with_one_line(base, tmp_path, capsys):
    p = _copy(base, tmp_path, "p.hs")
    p.write_text(set_key(p.read_text(), "number of projections", "20000000"))
    line = _one_error(capsys, ["reconstruct", p, "-o", tmp_path / "r.nii.gz", "-q"])
    assert "'number of projections' = 20000000: the number of views must be a whole number from 1 to 10000" in line
