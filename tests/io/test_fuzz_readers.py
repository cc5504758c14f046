"""Fuzzing every reader gcomreg owns: mutated NIfTI, DICOM, motion, schedule and projection files.

The property (issue 11): whatever the bytes, a reader either returns data or raises a
:class:`~gcomreg.errors.GcomregError` (which the CLI turns into one ``Error:`` line and exit
1). Any other exception would be the CLI's ``internal error`` (exit 3), and fails the test.
Each reader starts from a valid file written here and applies hypothesis-drawn mutations of the
kinds seen in the wild: header fields set to extreme or nonsense values, elements deleted or
given the wrong type or length, random bytes flipped, files cut short, gzip streams truncated.
The examples are derandomised (the same inputs in every run, in CI too) and bounded in number,
so the whole file runs in well under a minute; the CLI-level cases at the end call ``main()``
in-process and check the exit codes.
"""

from __future__ import annotations

import copy
import gzip
import io
import json
import logging
import struct
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import nibabel as nib
import numpy as np
import pydicom
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydicom.dataelem import RawDataElement
from pydicom.dataset import Dataset
from pydicom.tag import Tag

from gcomreg.cli.main import main
from gcomreg.errors import GcomregError
from gcomreg.geometry import ProjectionData
from gcomreg.io.dicom import (
    dicom_kind,
    read_dicom_projections,
    read_dicom_series,
    write_dicom_image,
    write_dicom_projections,
)
from gcomreg.io.itk import format_itk_transform, read_itk_transform
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import read_nifti_series
from gcomreg.io.projections import read_projections, read_schedule, write_projections, write_schedule
from gcomreg.motion import RigidMotion
from gcomreg.schedule import alternating
from gcomreg.simulate.acquisition import acquisition_geometry
from gcomreg.volume import Volume
from tests.helpers.dicom import mr_slice
from tests.helpers.fuzz import fuzz_test

#: Examples per fuzz test (derandomised). The per-reader volume is the sum over its tests.
N_NIFTI = 1000
N_DICOM = 500
N_JSON = 500


@pytest.fixture(scope="module", autouse=True)
def _quiet_pydicom() -> Iterator[None]:
    """pydicom logs a warning for every odd value; thousands of them say nothing here."""
    log = logging.getLogger("pydicom")
    level = log.level
    log.setLevel(logging.ERROR)
    yield
    log.setLevel(level)


@pytest.fixture(scope="module")
def workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="gcomreg-fuzz-") as d:
        yield Path(d)


def _clean_or_fail(call: Any, *args: Any, **kwargs: Any) -> None:
    """Run a reader; a result or a GcomregError pass, anything else fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            call(*args, **kwargs)
        except GcomregError:
            pass


# ----------------------------------------------------------------------------- NIfTI
def _nifti_bytes(data: np.ndarray, **header: Any) -> bytes:
    img = nib.Nifti1Image(data, np.diag([2.0, 2.0, 3.0, 1.0]))
    for key, value in header.items():
        img.header[key] = value
    return img.to_bytes()


BASE_NIFTI = [
    _nifti_bytes(np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4)),
    _nifti_bytes(np.arange(4 * 3 * 2 * 3, dtype=np.int16).reshape(4, 3, 2, 3), scl_slope=0.5),
]

#: NIfTI-1 header fields: (byte offset, struct format).
NIFTI_FIELDS = {
    "sizeof_hdr": (0, "<i"),
    "dim0": (40, "<h"),
    **{f"dim{k}": (40 + 2 * k, "<h") for k in range(1, 8)},
    "datatype": (70, "<h"),
    "bitpix": (72, "<h"),
    **{f"pixdim{k}": (76 + 4 * k, "<f") for k in range(8)},
    "vox_offset": (108, "<f"),
    "scl_slope": (112, "<f"),
    "scl_inter": (116, "<f"),
    "qform_code": (252, "<h"),
    "sform_code": (254, "<h"),
    **{f"quatern{k}": (256 + 4 * i, "<f") for i, k in enumerate("bcd")},
    **{f"srow{k}": (280 + 4 * k, "<f") for k in range(12)},
}

int16s = st.one_of(
    st.sampled_from([-32768, -1, 0, 1, 2, 3, 4, 5, 7, 8, 16, 64, 600, 1024, 32767]),
    st.integers(-32768, 32767),
)
float32s = st.floats(width=32, allow_nan=True, allow_infinity=True)


@st.composite
def nifti_mutations(draw: st.DrawFn) -> tuple[bytes, bool]:
    raw = bytearray(draw(st.sampled_from(BASE_NIFTI)))
    for _ in range(draw(st.integers(0, 4))):
        name = draw(st.sampled_from(sorted(NIFTI_FIELDS)))
        offset, fmt = NIFTI_FIELDS[name]
        if fmt in ("<h", "<i"):
            value = draw(int16s) if fmt == "<h" else draw(st.integers(-(2**31), 2**31 - 1))
        else:
            value = draw(float32s)
        struct.pack_into(fmt, raw, offset, value)
    for _ in range(draw(st.integers(0, 3))):
        pos = draw(st.integers(0, len(raw) - 1))
        raw[pos] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        raw = raw[: draw(st.integers(0, len(raw)))]
    gz = draw(st.booleans())
    out = gzip.compress(bytes(raw)) if gz else bytes(raw)
    if gz and draw(st.integers(0, 3)) == 0:  # a truncated gzip stream
        out = out[: draw(st.integers(0, len(out)))]
    return out, gz


@fuzz_test(N_NIFTI)
@given(case=nifti_mutations())
def test_mutated_nifti_is_read_or_refused_cleanly(workdir: Path, case: tuple[bytes, bool]) -> None:
    raw, gz = case
    path = workdir / ("fuzz.nii.gz" if gz else "fuzz.nii")
    path.write_bytes(raw)
    _clean_or_fail(read_nifti_series, path)


# ----------------------------------------------------------------------------- DICOM
def _dicom_bases() -> list[tuple[str, bytes]]:
    d = Path(tempfile.mkdtemp(prefix="gcomreg-fuzz-base-"))
    rng = np.random.default_rng(0)
    vol = Volume(rng.random((6, 5, 4)).astype(np.float32) * 100, np.diag([2.0, 2.0, 3.0, 1.0]))
    write_dicom_image(d / "recon.dcm", vol)
    g = acquisition_geometry(
        n_u=6, n_v=4, bin_mm=4.0, n_views=8, arc_deg=360.0, heads=2, start_deg=0.0, radius_mm=200.0
    )
    proj = ProjectionData(g, {"photopeak": rng.poisson(5.0, (g.n_views, 6, 4)).astype(np.float32)})
    write_dicom_projections(d / "tomo.dcm", proj)
    mr = mr_slice(
        rng.integers(0, 500, (5, 6)).astype(np.uint16),
        ipp=(1.0, 2.0, 3.0),
        iop=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
        series_uid=pydicom.uid.generate_uid(),
        thickness=2.0,
    )
    mr.save_as(str(d / "mr.dcm"), enforce_file_format=True)
    return [(n, (d / f"{n}.dcm").read_bytes()) for n in ("recon", "tomo", "mr")]


DICOM_BASES = _dicom_bases()

#: Elements that the readers interpret: (keyword, VR); ``Seq.Keyword`` is inside item 0.
DICOM_TARGETS = [
    ("NumberOfFrames", "IS"),
    ("Rows", "US"),
    ("Columns", "US"),
    ("BitsAllocated", "US"),
    ("BitsStored", "US"),
    ("PixelRepresentation", "US"),
    ("SamplesPerPixel", "US"),
    ("PixelSpacing", "DS"),
    ("SliceThickness", "DS"),
    ("SpacingBetweenSlices", "DS"),
    ("RescaleSlope", "DS"),
    ("RescaleIntercept", "DS"),
    ("ImagePositionPatient", "DS"),
    ("ImageOrientationPatient", "DS"),
    ("SliceVector", "US"),
    ("EnergyWindowVector", "US"),
    ("DetectorVector", "US"),
    ("RotationVector", "US"),
    ("AngularViewVector", "US"),
    ("InstanceNumber", "IS"),
    ("SeriesNumber", "IS"),
    ("ImageType", "CS"),
    ("Modality", "CS"),
    ("SOPClassUID", "UI"),
    ("NumberOfSlices", "US"),
    ("PixelData", "OW"),
    ("ImageComments", "LT"),
    ("PhotometricInterpretation", "CS"),
    ("NumberOfDetectors", "US"),
    ("DetectorInformationSequence.ImagePositionPatient", "DS"),
    ("DetectorInformationSequence.ImageOrientationPatient", "DS"),
    ("DetectorInformationSequence.StartAngle", "DS"),
    ("DetectorInformationSequence.RadialPosition", "DS"),
    ("RotationInformationSequence.StartAngle", "DS"),
    ("RotationInformationSequence.AngularStep", "DS"),
    ("RotationInformationSequence.RotationDirection", "CS"),
    ("RotationInformationSequence.NumberOfFramesInRotation", "US"),
    ("EnergyWindowInformationSequence.EnergyWindowName", "SH"),
]

_garbage_text = st.text(alphabet="0123456789.-+eE\\ abcXYZ", max_size=24)


@st.composite
def dicom_values(draw: st.DrawFn, vr: str) -> bytes | None:
    """Raw value bytes for an element (None: delete it)."""
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return None
    if vr in ("US", "OW"):
        n = draw(st.integers(0, 12))
        return b"".join(struct.pack("<H", draw(st.integers(0, 65535))) for _ in range(n))
    if kind == 1:
        return b""
    if kind == 2:
        nums = draw(
            st.lists(
                st.sampled_from(
                    ["0", "1", "-1", "65535", "1e308", "-1e308", "nan", "inf", "2", "3", "0.5", "99999999"]
                ),
                max_size=7,
            )
        )
        text = "\\".join(nums)
    else:
        text = draw(_garbage_text)
    b = text.encode("ascii", "replace")
    return b + b" " if len(b) % 2 else b


@st.composite
def dicom_mutations(draw: st.DrawFn) -> tuple[str, bytes]:
    name, base = draw(st.sampled_from(DICOM_BASES))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return name, _mutate_dicom(draw, base)


def _mutate_dicom(draw: st.DrawFn, base: bytes) -> bytes:
    ds = pydicom.dcmread(io.BytesIO(base))
    for _ in range(draw(st.integers(1, 4))):
        target, vr = draw(st.sampled_from(DICOM_TARGETS))
        holder: Dataset = ds
        if "." in target:
            seq, target = target.split(".")
            if not ds.get(seq):
                continue
            holder = ds[seq].value[0]
        value = draw(dicom_values(vr))
        tag = Tag(target)
        if value is None:
            if tag in holder:
                del holder[tag]
            continue
        holder._dict[tag] = RawDataElement(tag, vr, len(value), value, 0, False, True)
    buf = io.BytesIO()
    try:
        ds.save_as(buf, enforce_file_format=True)
    except Exception:  # pydicom could not write the mutation: use the base bytes
        buf = io.BytesIO(base)
    raw = bytearray(buf.getvalue())
    if draw(st.integers(0, 2)) == 0:
        for _ in range(draw(st.integers(1, 4))):
            pos = draw(st.integers(132, len(raw) - 1))
            raw[pos] = draw(st.integers(0, 255))
    if draw(st.integers(0, 3)) == 0:
        raw = raw[: draw(st.integers(0, len(raw)))]
    return bytes(raw)


@fuzz_test(N_DICOM)
@given(case=dicom_mutations())
def test_mutated_dicom_is_read_or_refused_cleanly(workdir: Path, case: tuple[str, bytes]) -> None:
    name, raw = case
    path = workdir / f"fuzz_{name}.dcm"
    path.write_bytes(raw)
    _clean_or_fail(dicom_kind, path)
    if name == "tomo":
        _clean_or_fail(read_dicom_projections, path)
        _clean_or_fail(read_dicom_projections, path, radius_mm=150.0)
    else:
        _clean_or_fail(read_dicom_series, path)


# ----------------------------------------------------------------------------- JSON files
json_leaves = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
json_values = st.recursive(
    json_leaves,
    lambda children: st.one_of(
        st.lists(children, max_size=5), st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def json_mutations(draw: st.DrawFn, base: dict[str, Any]) -> str:
    """A mutated copy of ``base`` as JSON text (or, now and then, broken text)."""
    doc: Any = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths))
        action = draw(st.integers(0, 3))
        if not path:
            if action == 0:
                doc = draw(json_values)
            continue
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        if action == 0 and isinstance(parent, dict):
            del parent[key]
        elif action == 1 and isinstance(parent, list):
            parent.pop(key)
        elif action == 2 and isinstance(parent[key], list) and parent[key]:
            parent[key].append(copy.deepcopy(parent[key][0]))  # one too many
        else:
            parent[key] = draw(json_values)
    text = json.dumps(doc)
    if draw(st.integers(0, 9)) == 0:
        text = text[: draw(st.integers(0, len(text)))]
    return text


MOTION_BASE = {
    "schema": "gcomreg-motion/1",
    "reference": "ref.nii.gz",
    "frames": [
        {
            "moving": "mov.nii.gz",
            "index": 0,
            "method": "gcom",
            "matrix": RigidMotion.from_euler([3, -2, 5], translation_mm=[1, 2, 3]).matrix.tolist(),
            "center_mm": [1.0, 2.0, 3.0],
            "rotation_deg": [3, -2, 5],
            "translation_mm": [1, 2, 3],
            "rmsd": 0.5,
            "relative_rmsd": 0.01,
        },
        {"moving": "mov2.nii.gz", "index": 1, "matrix": np.eye(4).tolist()},
    ],
}


@fuzz_test(N_JSON)
@given(text=json_mutations(MOTION_BASE))
def test_mutated_motion_file_is_read_or_refused_cleanly(workdir: Path, text: str) -> None:
    (workdir / "motion.json").write_text(text)
    _clean_or_fail(read_motion_file, workdir / "motion.json")


def _schedule_base() -> dict[str, Any]:
    d = Path(tempfile.mkdtemp(prefix="gcomreg-fuzz-base-"))
    states = (RigidMotion.identity(), RigidMotion.from_euler([0, 5, 0], translation_mm=[2, 0, 0]))
    write_schedule(d / "s.json", alternating(states, n_views=4))
    return json.loads((d / "s.json").read_text())


SCHEDULE_BASE = _schedule_base()


@fuzz_test(N_JSON)
@given(text=json_mutations(SCHEDULE_BASE))
def test_mutated_schedule_is_read_or_refused_cleanly(workdir: Path, text: str) -> None:
    (workdir / "schedule.json").write_text(text)
    _clean_or_fail(read_schedule, workdir / "schedule.json")


def _projection_base() -> tuple[bytes, dict[str, Any]]:
    d = Path(tempfile.mkdtemp(prefix="gcomreg-fuzz-base-"))
    g = acquisition_geometry(
        n_u=6, n_v=4, bin_mm=4.0, n_views=8, arc_deg=360.0, heads=1, start_deg=0.0, radius_mm=200.0
    )
    rng = np.random.default_rng(1)
    write_projections(d / "p.nii", ProjectionData(g, {"photopeak": rng.random((8, 6, 4)).astype(np.float32)}))
    return (d / "p.nii").read_bytes(), json.loads((d / "p.json").read_text())


PROJ_DATA, PROJ_BASE = _projection_base()


@fuzz_test(N_JSON)
@given(text=json_mutations(PROJ_BASE))
def test_mutated_projection_sidecar_is_read_or_refused_cleanly(workdir: Path, text: str) -> None:
    (workdir / "p.nii").write_bytes(PROJ_DATA)
    (workdir / "p.json").write_text(text)
    _clean_or_fail(read_projections, workdir / "p.nii")


# ----------------------------------------------------------------------------- ITK transforms
ITK_BASE = format_itk_transform(RigidMotion.from_euler([3, -2, 5], translation_mm=[1, 2, 3]))
_itk_tokens = st.sampled_from(["nan", "inf", "-inf", "1e308", "0", "1", "-1", "x", "", "1 2", ":"])


@st.composite
def itk_mutations(draw: st.DrawFn) -> bytes:
    lines = ITK_BASE.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        key, sep, value = lines[i].partition(": ")
        words = value.split()
        action = draw(st.integers(0, 3))
        if action == 0 and words:
            words[draw(st.integers(0, len(words) - 1))] = draw(_itk_tokens)
        elif action == 1 and words:
            words.pop()
        elif action == 2:
            words.append(draw(_itk_tokens))
        else:
            key = draw(st.sampled_from([key, "Transform", "Parameters", "FixedParameters", "#x"]))
        lines[i] = key + sep + " ".join(words)
    raw = "\n".join(lines).encode()
    if draw(st.integers(0, 5)) == 0:
        raw = draw(st.binary(max_size=40)) + raw
    return raw


@fuzz_test(N_JSON)
@given(raw=itk_mutations())
def test_mutated_itk_transform_is_read_or_refused_cleanly(workdir: Path, raw: bytes) -> None:
    (workdir / "t.tfm").write_bytes(raw)
    _clean_or_fail(read_itk_transform, workdir / "t.tfm")


# ----------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def valid_files(workdir: Path) -> dict[str, Path]:
    d = workdir / "cli"
    d.mkdir()
    vol = Volume(np.random.default_rng(2).random((8, 8, 8)).astype(np.float32), np.eye(4))
    nib.save(nib.Nifti1Image(vol.data, vol.affine), str(d / "ref.nii.gz"))
    (d / "proj.nii").write_bytes(PROJ_DATA)
    (d / "proj.json").write_text(json.dumps(PROJ_BASE))
    (d / "schedule.json").write_text(json.dumps(SCHEDULE_BASE))
    return {"ref": d / "ref.nii.gz", "proj": d / "proj.nii", "schedule": d / "schedule.json"}


def _hostile_cli_cases(d: Path, ok: dict[str, Path]) -> list[list[str]]:
    big = bytearray(BASE_NIFTI[0])
    struct.pack_into("<4h", big, 40, 3, 600, 600, 600)  # 600³ float32 claimed ...
    (d / "claims600.nii").write_bytes(bytes(big[:352]) + b"\0" * 100)  # ... in a tiny file
    (d / "trunc.nii.gz").write_bytes(gzip.compress(BASE_NIFTI[0])[:60])
    (d / "notjson.json").write_text('{"schema": "gcomreg-motion/1", "frames": [')
    (d / "badtypes.json").write_text(json.dumps({**MOTION_BASE, "frames": [{"matrix": "eye"}]}))
    (d / "badsched.json").write_text(json.dumps({**SCHEDULE_BASE, "weights": [[1.0]] * 3}))
    (d / "bad.dcm").write_bytes(DICOM_BASES[0][1][:400])
    side = dict(PROJ_BASE, geometry=dict(PROJ_BASE["geometry"], n_u="six"))
    (d / "badproj.nii").write_bytes(PROJ_DATA)
    (d / "badproj.json").write_text(json.dumps(side))
    return [
        ["estimate", str(d / "claims600.nii"), str(ok["ref"]), "-o", str(d / "m.json"), "-q"],
        ["estimate", str(ok["ref"]), str(d / "trunc.nii.gz"), "-o", str(d / "m.json"), "-q"],
        ["sum", str(ok["ref"]), "--motion", str(d / "notjson.json"), "-o", str(d / "s.nii.gz")],
        ["sum", str(ok["ref"]), "--motion", str(d / "badtypes.json"), "-o", str(d / "s.nii.gz")],
        ["recon-mc", str(ok["proj"]), "--schedule", str(d / "badsched.json"), "-o", str(d / "r.nii")],
        ["reconstruct", str(d / "badproj.nii"), "-o", str(d / "r.nii")],
        ["convert", str(d / "bad.dcm"), str(d / "c.nii.gz")],
        ["convert", str(d / "claims600.nii"), str(d / "c.dcm")],
    ]


def test_hostile_inputs_on_the_command_line_exit_1_with_one_error_line(
    workdir: Path, valid_files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    d = workdir / "cli"
    cases = _hostile_cli_cases(d, valid_files)
    for args in cases:
        capsys.readouterr()
        code = main(args)
        err = capsys.readouterr().err
        assert code == 1, (args, code, err)
        lines = [line for line in err.splitlines() if line.startswith("Error:")]
        assert len(lines) == 1 and "internal error" not in err, (args, err)
    # nothing was written by any of them
    assert not list(d.glob("m.json")) and not list(d.glob("s.nii.gz")) and not list(d.glob("r.nii"))
    assert not list(d.glob("c.*")) and not list(d.glob(".*.tmp*"))
