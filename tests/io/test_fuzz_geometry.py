"""Fuzzing the geometry readers (issue 25, item 1): no geometry ends in exit 3 or a silent zero image.

Each case takes one small acquisition in one format (the NIfTI sidecar, STIR ``.hs``, SIMIND
``.h00``, NM TOMO ``.dcm``), sets one to three of its geometry numbers (bin size, radius, angles,
angular step, extent, collimator, sizes, energy window, offsets) to a drawn value — the extremes
(inf, NaN, 0, negative, 1e±300), the edges of the physical ranges and any float — and runs
``gcomreg reconstruct`` on it in-process. The property: exit 0 or 1, never 3 (an internal
error); exit 1 has one ``Error:`` line naming the file; exit 0 wrote an image that is finite and
not all zero (the counts are positive, so a zero image would be a silent failure) on a grid
gcomreg reads back. Examples are derandomised; the cases and outcomes are counted per format.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import warnings
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pydicom
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcomreg.cli.main import main
from gcomreg.geometry import LIMITS
from gcomreg.io.images import write_projection_file
from gcomreg.io.nifti import read_nifti_series
from tests.helpers.fuzz import fuzz_test, print_the_record
from tests.helpers.geometry import acquisition, dicom_set, set_json, set_key

pytestmark = pytest.mark.xdist_group("fuzz_geometry")  # one worker: the counts are per process

N_CASES = 400
RUNS: Counter[str] = Counter()
OUTCOMES: Counter[tuple[str, int]] = Counter()  # (format, exit status)

#: The geometry numbers of each format: (key, kind of value) — the kind picks the edges drawn.
KEYS: dict[str, list[tuple[Any, str]]] = {
    "p.nii.gz": [
        (("bin_mm",), "bin_mm"),
        (("radius_mm",), "radius_mm"),
        (("angles_deg",), "angle_deg"),
        (("collimator", "fwhm_at_face_mm"), "fwhm_at_face_mm"),
        (("collimator", "fwhm_slope"), "fwhm_slope"),
        (("n_u",), "n_bins"),
        (("windows", 0, "center_kev"), "energy_kev"),
        (("windows", 0, "width_kev"), "energy_kev"),
    ],
    "p.hs": [
        ("scaling factor (mm/pixel) [1]", "bin_mm"),
        ("scaling factor (mm/pixel) [2]", "bin_mm"),
        ("Radius", "radius_mm"),
        ("start angle", "angle_deg"),
        ("extent of rotation", "arc_deg"),
        ("matrix size [1]", "n_bins"),
        ("number of projections", "n_views"),
        ("gcomreg collimator fwhm at face (mm)", "fwhm_at_face_mm"),
        ("gcomreg collimator fwhm slope", "fwhm_slope"),
        ("energy window lower level [1]", "energy_kev"),
        ("data offset in bytes", "n_bins"),
    ],
    "p.h00": [
        ("scaling factor (mm/pixel) [1]", "bin_mm"),
        ("Radius", "radius_mm"),
        ("start angle", "angle_deg"),
        ("extent of rotation", "arc_deg"),
        ("number of projections", "n_views"),
        ("gcomreg collimator fwhm slope", "fwhm_slope"),
        ("energy window upper level", "energy_kev"),
    ],
    "p.dcm": [
        ("RotationInformationSequence.StartAngle", "angle_deg"),
        ("RotationInformationSequence.AngularStep", "step_deg"),
        ("DetectorInformationSequence.StartAngle", "angle_deg"),
        ("DetectorInformationSequence.RadialPosition", "radius_mm"),
        ("PixelSpacing", "bin_mm"),
        ("EnergyWindowInformationSequence.EnergyWindowRangeSequence.EnergyWindowUpperLimit", "energy_kev"),
        ("RescaleSlope", "fwhm_slope"),
        ("RescaleIntercept", "energy_kev"),
    ],
}


def _edges(kind: str) -> list[float]:
    lim = LIMITS[kind]
    tiny = max(abs(lim.high), 1.0) * 1e-9
    return [lim.low, lim.high, lim.low - tiny, lim.high + tiny, lim.low + tiny, (lim.low + lim.high) / 2]


@st.composite
def geometry_cases(draw: st.DrawFn) -> tuple[str, list[tuple[Any, float]]]:
    fmt = draw(st.sampled_from(sorted(KEYS)))
    changes = []
    for key, kind in draw(st.lists(st.sampled_from(KEYS[fmt]), min_size=1, max_size=3, unique_by=str)):
        value = draw(
            st.one_of(
                st.sampled_from([math.inf, -math.inf, math.nan, 0.0, -1.0, 1e300, -1e300, 1e-300, 5e-324]),
                st.sampled_from(_edges(kind)),
                st.floats(allow_nan=True, allow_infinity=True),
                st.floats(min_value=-1e4, max_value=1e4),
                st.integers(-5, 5000).map(float),
            )
        )
        changes.append((key, value))
    return fmt, changes


def _text(v: float) -> str:
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.10g}"


@pytest.fixture(scope="module")
def base() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="gcomreg-fuzz-geometry-") as d:
        for name in KEYS:
            write_projection_file(Path(d) / name, acquisition())
        yield Path(d)


def _write_case(base: Path, d: Path, fmt: str, changes: list[tuple[Any, float]]) -> Path:
    for old in d.iterdir():
        old.unlink()
    stem = fmt.split(".")[0]
    for f in base.glob(f"{stem}.*"):
        shutil.copy(f, d / f.name)
    if fmt == "p.nii.gz":
        doc = json.loads((d / "p.json").read_text())
        for key, value in changes:
            set_json(doc, key, int(value) if key == ("n_u",) and float(value).is_integer() else value)
        (d / "p.json").write_text(json.dumps(doc))
    elif fmt == "p.dcm":
        ds = pydicom.dcmread(str(d / "p.dcm"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for key, value in changes:
                dicom_set(ds, key, _text(value)[:16])
            ds.save_as(str(d / "p.dcm"))
    else:
        text = (d / fmt).read_text(encoding="utf-8")
        for key, value in changes:
            text = set_key(text, key, _text(value))
        (d / fmt).write_text(text, encoding="utf-8")
    return d / fmt


@fuzz_test(N_CASES)
@given(case=geometry_cases())
def test_no_geometry_ends_in_an_internal_error_or_a_silent_zero_image(
    base: Path, tmp_path_factory: pytest.TempPathFactory, case: tuple[str, list[tuple[Any, float]]]
) -> None:
    fmt, changes = case
    d = tmp_path_factory.getbasetemp() / "fuzz-geometry-case"
    d.mkdir(exist_ok=True)
    out_dir = tmp_path_factory.getbasetemp() / "fuzz-geometry-out"
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir()
    path = _write_case(base, d, fmt, changes)
    RUNS[fmt] += 1
    out = out_dir / "r.nii.gz"
    cap = _Capture()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with cap:
            code = main(["reconstruct", str(path), "-o", str(out), "--iterations", "1", "--subsets", "1", "-q"])
    OUTCOMES[(fmt, code)] += 1
    assert code in (0, 1), (fmt, changes, code, cap.text)
    if code == 1:
        errors = [line for line in cap.text.splitlines() if line.startswith("Error:")]
        assert len(errors) == 1 and str(d) in errors[0], (fmt, changes, cap.text)  # names the file
        assert not out.exists()
        return
    (image,) = read_nifti_series(out)
    assert np.all(np.isfinite(image.data)) and float(image.data.max()) > 0, (fmt, changes, "a silent zero image")


class _Capture:
    """stderr of an in-process main() call (the rich console writes to sys.stderr)."""

    def __enter__(self) -> _Capture:
        import contextlib
        import io

        self._buf = io.StringIO()
        self._redirect = contextlib.redirect_stderr(self._buf)
        self._redirect.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._redirect.__exit__(*exc)
        self.text = self._buf.getvalue()


@pytest.mark.slow
def test_zz_the_geometry_fuzz_ran_its_cases(capsys: pytest.CaptureFixture[str]) -> None:
    """Both outcomes occur for every format (the drawn values reach the checks and also leave
    geometries that reconstruct); printed for the record (``pytest -s``)."""
    print_the_record(
        capsys,
        RUNS,
        "the fuzz test",
        (
            f"geometry fuzz {fmt}: {RUNS[fmt]} cases, {OUTCOMES[(fmt, 0)]} reconstructed (finite, not zero), "
            f"{OUTCOMES[(fmt, 1)]} refused with one Error line, {OUTCOMES[(fmt, 3)]} internal errors"
            for fmt in KEYS
        ),
    )
    assert sum(RUNS.values()) >= N_CASES
    for fmt in KEYS:
        assert OUTCOMES[(fmt, 0)] > 0 and OUTCOMES[(fmt, 1)] > 0, fmt
