"""Fuzzing the Interfile readers (issue 25, item 8), as tests/io/test_fuzz_readers.py fuzzes the others.

The property: whatever a header and its data file hold, a reader returns data or raises a
:class:`~gcomreg.errors.GcomregError` (one ``Error:`` line, exit 1); anything else would be the
CLI's internal error (exit 3) and fails the test. The readers: SIMIND projections (``.h00``, with
a second energy-window file and a ``.cor`` orbit file), STIR projections (``.hs``), STIR images
(``.hv``), SIMIND maps (``.hct``), each through its own reader, the generic reader the commands
use (:func:`read_projection_file` / :func:`read_volume`) and :func:`companion_files` (the
workflow's dependency tracking). The mutations are those of the wild: a value replaced by an
extreme, a nonsense word, a list, a path or an empty string; a line deleted, repeated or
commented; a key added (non-circular orbits, window tags, gcomreg's affine, slice thickness);
bytes flipped, a Latin-1 or NUL byte, the header cut short; the data file cut or padded. The
examples are derandomised (the same in every run, CI too); every case is counted per reader and
the counts are checked (and printed) by the last test.
"""

from __future__ import annotations

import tempfile
import warnings
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcomreg.errors import GcomregError
from gcomreg.geometry import AcquisitionGeometry, EnergyWindow, ProjectionData
from gcomreg.io.images import read_projection_file, read_volume, write_image, write_projection_file
from gcomreg.io.interfile import _norm_key, companion_files, read_interfile_projections, read_interfile_volume
from gcomreg.volume import Volume
from tests.helpers.fuzz import fuzz_test, print_the_record

pytestmark = pytest.mark.xdist_group("fuzz_interfile")  # one worker: the counts are per process

#: Examples per reader (derandomised).
N_CASES = {"h00": 600, "hs": 600, "hv": 500, "hct": 300}
RUNS: Counter[str] = Counter()  # cases run per reader
OUTCOMES: Counter[tuple[str, str]] = Counter()  # (reader, "read" | "refused")

REPO = Path(__file__).resolve().parents[2]


def _clean_or_fail(reader: str, call: Any, *args: Any, **kwargs: Any) -> None:
    """Run a reader: a result or a GcomregError pass, anything else fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            call(*args, **kwargs)
        except GcomregError:
            OUTCOMES[(reader, "refused")] += 1
        else:
            OUTCOMES[(reader, "read")] += 1


# ----------------------------------------------------------------------------- base files
def _bases() -> dict[str, dict[str, bytes]]:
    """Valid files of each kind, by reader: file name → bytes (headers and their data files)."""
    d = Path(tempfile.mkdtemp(prefix="gcomreg-fuzz-interfile-"))
    rng = np.random.default_rng(4)
    windows = (EnergyWindow("photopeak", 140.5, 28.1), EnergyWindow("scatter_lower", 120.0, 6.0))
    angles = tuple(float(a) for a in (15.0 + 45.0 * np.arange(8)) % 360.0)
    g = AcquisitionGeometry(
        angles_deg=angles, radius_mm=tuple(180.0 + np.arange(8)), n_u=6, n_v=4, bin_mm=4.5, windows=windows
    )
    data = ProjectionData(g, {w.name: rng.poisson(9.0, (8, 6, 4)).astype(np.float32) for w in windows})
    write_projection_file(d / "p.h00", data)  # p.h00 p.a00 p_w2.h00 p_w2.a00 p.cor (non-circular)
    circular = AcquisitionGeometry(angles_deg=angles, radius_mm=(200.0,), n_u=6, n_v=4, bin_mm=4.5)
    write_projection_file(d / "p.hs", ProjectionData(circular, {"photopeak": data.photopeak}))
    write_image(d / "i.hv", Volume(rng.random((5, 4, 3)).astype(np.float32), np.diag([2.0, 2.5, 3.0, 1.0])))
    (d / "s.v").write_bytes(rng.random(4 * 5 * 6).astype("<f4").tobytes())  # a STIR-written header, hand-made
    (d / "s.hv").write_bytes((REPO / "tests" / "data" / "stir_image.hv").read_bytes())
    (d / "d.ict").write_bytes(rng.random(4 * 5 * 6).astype("<f4").tobytes())
    (d / "d.hct").write_bytes((REPO / "tests" / "data" / "simind_density.hct").read_bytes())
    files = {f.name: f.read_bytes() for f in d.iterdir()}
    pick = {
        "h00": ["p.h00", "p.a00", "p_w2.h00", "p_w2.a00", "p.cor"],
        "hs": ["p.hs", "p.s"],
        "hv": ["i.hv", "i.v", "s.hv", "s.v"],
        "hct": ["d.hct", "d.ict"],
    }
    return {reader: {name: files[name] for name in names} for reader, names in pick.items()}


BASES = _bases()
HEADERS = {".h00", ".hs", ".hv", ".hct"}

_numbers = st.sampled_from(
    ["0", "-0", "1", "-1", "2", "3", "7", "65535", "2147483648", "1e9", "1e300", "-1e300", "1e-300", "1e309",
     "inf", "-inf", "nan", "NaN", "0.5", "4.5", "-4.5", "360", "-360", "1e-5", "3600", "20000000"]
)  # fmt: skip
_words = st.sampled_from(
    ["", " ", "CW", "CCW", "cc", "circular", "non-circular", "noncircular", "LITTLEENDIAN", "BIGENDIAN",
     "float", "short float", "long float", "unsigned integer", "signed integer", "ascii", "complex",
     "{1, 2, 3}", "{}", "{nan}", "{180, 181, 182, 183, 184, 185, 186, 187}", "1,5", "0x10", "١٢", "4 mm",
     "../../etc/passwd", "/", "..", "C:\\\\data\\\\p.a00", '"p.a00"', "p.cor", "missing.a00", "Müller.s",
     "photopeak", "scatter_lower", "scatter_upper", "{1}", "{1, 2}", "{4, 0, 0, 1}"]
)  # fmt: skip
_values = st.one_of(_numbers, _words, st.text(max_size=12), st.floats(allow_nan=True, allow_infinity=True).map(repr))

#: Keys a header may gain (each interpreted by some reader).
_EXTRA_KEYS = [
    "orbit", "radii", "radius", "non-uniform orbit file", "gcomreg window", "gcomreg affine (RAS mm)",
    "gcomreg reversed axes", "slice thickness (pixels)", "number of slices", "total number of images",
    "first pixel offset (mm) [1]", "first pixel offset (mm) [3]", "scaling factor (mm/pixel) [3]",
    "matrix size [3]", "start angle", "extent of rotation", "direction of rotation", "program version",
    "originating system", "photon energy", "energy window lower level", "energy window upper level [1]",
    "gcomreg collimator fwhm at face (mm)", "gcomreg collimator fwhm slope", "gcomreg metadata",
    "data offset in bytes", "number of bytes per pixel", "number format", "imagedata byte order",
    "name of data file", "number of projections", "!INTERFILE", "END OF INTERFILE",
]  # fmt: skip


def _mutate_header(draw: st.DrawFn, raw: bytes) -> bytes:
    lines = raw.decode("utf-8", "surrogateescape").splitlines()
    for _ in range(draw(st.integers(1, 5))):
        action = draw(st.integers(0, 5))
        keyed = [i for i, line in enumerate(lines) if ":=" in line]
        if action <= 1 and keyed:  # a value replaced (twice as often as the rest)
            i = draw(st.sampled_from(keyed))
            lines[i] = lines[i].partition(":=")[0] + ":= " + draw(_values)
        elif action == 2 and lines:  # a line deleted
            lines.pop(draw(st.integers(0, len(lines) - 1)))
        elif action == 3 and lines:  # a line repeated, as it is or as a comment
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(draw(st.integers(0, len(lines))), draw(st.sampled_from(["", ";", ";# ", "!"])) + lines[i])
        elif action == 4:  # a key added
            key = draw(st.sampled_from(_EXTRA_KEYS))
            lines.insert(
                draw(st.integers(0, len(lines))), f"{draw(st.sampled_from(['', '!', ';# ']))}{key} := {draw(_values)}"
            )
        else:  # the same key twice, the later one different
            keyed_keys = [_norm_key(lines[i].partition(":=")[0]) for i in keyed]
            if keyed_keys:
                lines.append(f"{draw(st.sampled_from(keyed_keys))} := {draw(_values)}")
    out = bytearray("\n".join(lines).encode("utf-8", "surrogateescape"))
    if draw(st.integers(0, 3)) == 0 and out:  # bytes flipped: Latin-1, NUL, anything
        for _ in range(draw(st.integers(1, 4))):
            out[draw(st.integers(0, len(out) - 1))] = draw(st.sampled_from([0x00, 0xFC, 0xE9, 0xFF, 0x0A, 0x3A]))
    if draw(st.integers(0, 5)) == 0:  # the header cut short
        out = out[: draw(st.integers(0, len(out)))]
    return bytes(out)


def _mutate_data(draw: st.DrawFn, raw: bytes) -> bytes:
    kind = draw(st.integers(0, 5))
    if kind == 0:
        return raw[: draw(st.integers(0, len(raw)))]  # cut
    if kind == 1:
        return raw + draw(st.binary(max_size=64))  # padded
    if kind == 2 and raw:
        b = bytearray(raw)
        for _ in range(draw(st.integers(1, 8))):  # values spoilt: NaN, Inf, negative, huge
            pos = draw(st.integers(0, len(b) - 1))
            b[pos] = draw(st.sampled_from([0xFF, 0x7F, 0x80, 0x00]))
        return bytes(b)
    return raw


@st.composite
def interfile_cases(draw: st.DrawFn, reader: str) -> dict[str, bytes]:
    files = dict(BASES[reader])
    names = sorted(files)
    headers = [n for n in names if Path(n).suffix in HEADERS]
    for name in draw(st.lists(st.sampled_from(headers), min_size=1, max_size=len(headers), unique=True)):
        files[name] = _mutate_header(draw, files[name])
    others = [n for n in names if n not in headers]
    if others and draw(st.booleans()):
        name = draw(st.sampled_from(others))
        files[name] = _mutate_data(draw, files[name])
    if draw(st.integers(0, 9)) == 0:  # a companion file missing
        files.pop(draw(st.sampled_from(others or names)))
    return files


@pytest.fixture(scope="module")
def workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="gcomreg-fuzz-interfile-") as d:
        yield Path(d)


def _lay_out(folder: Path, files: dict[str, bytes]) -> None:
    for old in folder.iterdir():
        old.unlink()
    for name, raw in files.items():
        (folder / name).write_bytes(raw)


def _folder(workdir: Path, reader: str) -> Path:
    d = workdir / reader
    d.mkdir(exist_ok=True)
    return d


# ----------------------------------------------------------------------------- the fuzz tests
#: What each reader's case runs: (reader, file) in order.
CALLS: dict[str, list[tuple[Any, str]]] = {
    "h00": [
        (read_interfile_projections, "p.h00"),
        (read_interfile_projections, "p_w2.h00"),
        (read_projection_file, "p.h00"),
        (companion_files, "p.h00"),
    ],
    "hs": [(read_interfile_projections, "p.hs"), (read_projection_file, "p.hs"), (companion_files, "p.hs")],
    "hv": [(call, name) for name in ("i.hv", "s.hv") for call in (read_interfile_volume, read_volume, companion_files)],
    "hct": [(read_interfile_volume, "d.hct"), (companion_files, "d.hct")],
}


def _run_case(workdir: Path, reader: str, files: dict[str, bytes]) -> None:
    """Lay out one case's files and run each of the reader's calls on them."""
    d = _folder(workdir, reader)
    _lay_out(d, files)
    RUNS[reader] += 1
    for call, name in CALLS[reader]:
        _clean_or_fail(reader, call, d / name)


@fuzz_test(N_CASES["h00"])
@given(files=interfile_cases("h00"))
def test_mutated_simind_projections_are_read_or_refused_cleanly(workdir: Path, files: dict[str, bytes]) -> None:
    _run_case(workdir, "h00", files)


@fuzz_test(N_CASES["hs"])
@given(files=interfile_cases("hs"))
def test_mutated_stir_projections_are_read_or_refused_cleanly(workdir: Path, files: dict[str, bytes]) -> None:
    _run_case(workdir, "hs", files)


@fuzz_test(N_CASES["hv"])
@given(files=interfile_cases("hv"))
def test_mutated_stir_images_are_read_or_refused_cleanly(workdir: Path, files: dict[str, bytes]) -> None:
    _run_case(workdir, "hv", files)


@fuzz_test(N_CASES["hct"])
@given(files=interfile_cases("hct"))
def test_mutated_simind_maps_are_read_or_refused_cleanly(workdir: Path, files: dict[str, bytes]) -> None:
    _run_case(workdir, "hct", files)


@pytest.mark.slow
def test_zz_every_reader_ran_its_cases(capsys: pytest.CaptureFixture[str]) -> None:
    """The fuzz tests above ran (in this process) their cases, and both outcomes occurred: the
    mutations reach the readers' checks and also leave files that still read. Printed for the
    record (``pytest -s``)."""
    print_the_record(
        capsys,
        RUNS,
        "the fuzz tests",
        (
            f"Interfile fuzz {reader}: {RUNS[reader]} cases, {OUTCOMES[(reader, 'read')]} reads, "
            f"{OUTCOMES[(reader, 'refused')]} clean refusals, 0 internal errors"
            for reader in N_CASES
        ),
    )
    for reader, n in N_CASES.items():
        assert RUNS[reader] >= n, (reader, RUNS[reader])
        assert OUTCOMES[(reader, "read")] > 0 and OUTCOMES[(reader, "refused")] > 0, reader
