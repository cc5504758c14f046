"""Rigid means rigid everywhere (issue 25, item 5).

One function (``gcomreg.motion.check_rigid``) with one message decides whether a matrix read
from a file is a rigid motion: finite, last row 0 0 0 1, 3x3 block orthonormal to 1e-4 with
determinant +1. It applies to every way a motion enters: motion files (and through them
``--mu-motion``, ``--states-from``, ``simulate --states``, ``sum``), tracker files, schedules,
DICOM Spatial Registration, ITK ``.tfm``, ANTs ``.mat`` and elastix parameter files read back. A
matrix that scales, shears or mirrors is refused, never snapped to the nearest rotation; a
rotation that went through text with few digits is still accepted (and snapped).
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pydicom
import pytest
from scipy.io import savemat

from gcomreg.cli.main import main
from gcomreg.errors import FileFormatError, InputError
from gcomreg.io.dicom import DicomSource, RegisteredSeries, read_dicom_registration, write_dicom_image
from gcomreg.io.dicom.registration import write_dicom_registration
from gcomreg.io.elastix import read_elastix_transform, write_elastix_transform
from gcomreg.io.images import read_projection_file, write_image
from gcomreg.io.itk import ITK_MAT_TRANSFORM, format_itk_transform, read_itk_mat, read_itk_transform
from gcomreg.io.lps import ras_to_lps
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.io.projections import read_schedule, write_schedule
from gcomreg.motion import RIGID_ATOL, RigidMotion, check_rigid
from gcomreg.schedule import alternating
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine

MOTION = RigidMotion.from_euler((4.0, -6.0, 9.0), translation_mm=(5.0, -3.0, 4.0))
#: The one message's fixed part, which every reader's error carries after the file and frame.
RULE = "a rigid motion is a proper rotation (orthonormal 3x3 block, determinant +1, to within 0.0001)"


def _bad(kind: str) -> np.ndarray:
    """MOTION spoilt: scaled by 2, sheared, mirrored (x), scaled by 1.001, NaN, a bad last row."""
    m = np.array(MOTION.matrix)
    if kind == "scale2":
        m[:3, :3] *= 2.0
    elif kind == "scale1.001":
        m[:3, :3] *= 1.001
    elif kind == "shear":
        m[:3, :3] = m[:3, :3] @ np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    elif kind == "mirror":
        m[:3, :3] = m[:3, :3] @ np.diag([-1.0, 1.0, 1.0])
    elif kind == "rotation180":  # a mirror composed with a reflection of another axis: a proper rotation
        m[:3, :3] = m[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    elif kind == "nan":
        m[1, 1] = np.nan
    elif kind == "lastrow":
        m[3] = (0.0, 0.0, 0.5, 1.0)
    return m


KINDS = {  # what the message says for each spoilt matrix
    "scale2": "scales or shears: singular values 2, 2, 2",
    "scale1.001": "scales or shears: singular values 1.001",
    "shear": "scales or shears",
    "mirror": "mirrors: determinant -1",
    "nan": "holds NaN or Inf",
    "lastrow": "its last row is 0 0 0.5 1",
}


#: What the message says when the file stores the inverse (DICOM: moving → reference).
INVERSE = {**KINDS, "scale2": "singular values 0.5, 0.5, 0.5", "scale1.001": "singular values 0.999"}


def _assert_refused(call: Callable[[], Any], path: Path, kind: str, *, says: dict[str, str] = KINDS) -> None:
    with pytest.raises(FileFormatError) as exc:
        call()
    msg = str(exc.value)
    if kind == "nan":  # NaN may be refused by the format's own finiteness check first
        assert msg.startswith(str(path)) and ("not a rigid motion (" in msg or "finite" in msg), msg
        return
    assert msg.startswith(str(path)) and "not a rigid motion (" in msg, msg
    assert says[kind] in msg and RULE in msg, msg


def _rounded(m: np.ndarray, digits: int = 6) -> np.ndarray:
    return np.array([[float(f"{v:.{digits}g}") for v in row] for row in m])


# ----------------------------------------------------------------------------- the one function
def test_the_one_check_refuses_each_kind_and_passes_rounded_rotations():
    for kind, says in KINDS.items():
        with pytest.raises(InputError, match=re.escape(says)):
            check_rigid(_bad(kind))
    check_rigid(_bad("rotation180"))  # det +1: a rotation by 180 degrees is rigid
    for digits in (5, 6, 9):
        back = RigidMotion.from_matrix(_rounded(MOTION.matrix, digits), orthonormalize=True)
        assert back.allclose(MOTION, atol=1e-3)
        np.testing.assert_allclose(back.rotation @ back.rotation.T, np.eye(3), atol=1e-12)  # snapped
    with pytest.raises(InputError, match="scales or shears"):  # just beyond the tolerance
        RigidMotion.from_matrix(np.diag([1 + 2 * RIGID_ATOL, 1.0, 1.0, 1.0]), orthonormalize=True)
    with pytest.raises(InputError, match=re.escape(RULE.replace("0.0001", "1e-05"))):
        RigidMotion(_bad("scale1.001"))  # the constructor's own check is the same function


# ----------------------------------------------------------------------------- motion files
def _motion_file(path: Path, matrix: np.ndarray, *, frames: int = 1, tracker: bool = False) -> Path:
    ms = MotionSet(
        frames=[MotionRecord(motion=MOTION, index=k, moving=f"state{k}") for k in range(frames)], reference="ref"
    )
    doc = ms.to_json()
    doc["frames"][-1]["matrix"] = [[float(v) for v in row] for row in matrix]
    if tracker:  # the layout of simulate's NAME_tracker.json: a baseline frame, then the tracker's
        doc["frames"][0].update(method="baseline", matrix=np.eye(4).tolist())
        doc["frames"][-1]["method"] = "tracker"
    path.write_text(json.dumps(doc))  # NaN as JSON's NaN
    return path


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_motion_and_tracker_files_refuse_non_rigid_frames(tmp_path, kind):
    for tracker in (False, True):
        p = _motion_file(tmp_path / "m.json", _bad(kind), frames=2, tracker=tracker)
        _assert_refused(lambda p=p: read_motion_file(p), p, kind)


def test_a_rounded_motion_file_is_still_read(tmp_path):
    p = _motion_file(tmp_path / "m.json", _rounded(MOTION.matrix, 5))
    assert read_motion_file(p).frames[0].motion.allclose(MOTION, atol=1e-3)


# ----------------------------------------------------------------------------- schedules
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_schedules_refuse_states_that_scale_shear_or_mirror(tmp_path, kind):
    p = tmp_path / "s.json"
    write_schedule(p, alternating((RigidMotion.identity(), MOTION), n_views=4))
    doc = json.loads(p.read_text())
    doc["states"][1]["matrix"] = _bad(kind).tolist()
    p.write_text(json.dumps(doc))
    _assert_refused(lambda: read_schedule(p), p, kind)
    with pytest.raises(FileFormatError, match=r"state 1 \(state1\)"):
        read_schedule(p)


# ----------------------------------------------------------------------------- DICOM Spatial Registration
@pytest.fixture(scope="module")
def registration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("reg")
    shape = (12, 12, 12)
    a = grid_affine(shape, 4.0)
    ref = write_dicom_image(d / "ref.dcm", blob_phantom(shape, affine=a))
    mov = write_dicom_image(d / "mov.dcm", blob_phantom(shape, affine=a, motion=MOTION))
    return write_dicom_registration(
        d / "reg.dcm", DicomSource.from_path(ref), [RegisteredSeries(DicomSource.from_path(mov), MOTION)]
    )


def _spoil_registration(src: Path, out: Path, kind: str) -> Path:
    """The moving item's stored matrix (LPS, moving → reference) spoilt as ``kind``."""
    ds = pydicom.dcmread(str(src))
    ms = ds.RegistrationSequence[1].MatrixRegistrationSequence[0].MatrixSequence[0]
    t = np.array([float(v) for v in ms.FrameOfReferenceTransformationMatrix]).reshape(4, 4)
    spoilt = ras_to_lps(np.linalg.inv(_bad(kind)) if kind not in ("nan", "lastrow") else _bad(kind))
    if kind == "rounded":
        spoilt = _rounded(t, 6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pydicom warns of a NaN Decimal String: that is the point
        ms.FrameOfReferenceTransformationMatrix = [f"{v:.10g}" for v in spoilt.ravel()]
        ds.save_as(str(out))
    return out


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_rigid_registration_that_scales_or_mirrors_is_refused(registration, tmp_path, kind, capsys):
    """The issue's case: typed RIGID, the matrix scales by 2 (was read with the scale dropped) or
    mirrors (was read as a 180° rotation)."""
    bad = _spoil_registration(registration, tmp_path / "bad.dcm", kind)
    _assert_refused(lambda: read_dicom_registration(bad), bad, kind, says=INVERSE)
    code = main(["convert", str(bad), str(tmp_path / "back.json")])
    err = capsys.readouterr().err
    assert code == 1 and err.count("Error:") == 1 and "registration item 2 (RIGID): not a rigid motion" in err
    assert not (tmp_path / "back.json").exists()


def test_a_rigid_registration_with_rounded_digits_is_read(registration, tmp_path):
    good = _spoil_registration(registration, tmp_path / "r.dcm", "rounded")
    assert read_dicom_registration(good)[1].motion.allclose(MOTION, atol=1e-4)


# ----------------------------------------------------------------------------- ITK, ANTs, elastix
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_itk_and_ants_transforms_read_back_are_rigid_or_refused(tmp_path, kind):
    m_lps = ras_to_lps(_bad(kind))
    params = [*m_lps[:3, :3].ravel(), *m_lps[:3, 3]]
    if kind != "lastrow":  # an ITK matrix-offset transform has no last row
        tfm = tmp_path / "t.tfm"
        tfm.write_text(
            format_itk_transform(MOTION).splitlines()[0] + "\nTransform: AffineTransform_double_3_3\n"
            "Parameters: " + " ".join(f"{v:.17g}" for v in params) + "\nFixedParameters: 0 0 0\n"
        )
        _assert_refused(lambda: read_itk_transform(tfm), tfm, kind)
        mat = tmp_path / "t.mat"
        savemat(str(mat), {ITK_MAT_TRANSFORM: np.reshape(params, (12, 1)), "fixed": np.zeros((3, 1))}, format="4")
        _assert_refused(lambda: read_itk_mat(mat), mat, kind)  # was: the scale silently snapped away


def test_elastix_parameters_that_are_not_finite_are_refused(tmp_path):
    ref = blob_phantom((8, 8, 8))
    p = write_elastix_transform(tmp_path / "tp.txt", MOTION, ref)
    assert read_elastix_transform(p).allclose(MOTION, atol=1e-9)
    text = p.read_text()
    p.write_text(re.sub(r"\(TransformParameters [^)]*\)", "(TransformParameters nan 0 0 0 0 0)", text))
    with pytest.raises(FileFormatError, match="not all finite"):
        read_elastix_transform(p)


# ----------------------------------------------------------------------------- the commands
#: The small acquisition the commands are tried on (simulated once, and again with a bad motion).
SIMULATE = ["simulate", "acquisition", "mcat", "--size", "16", "--views", "8"]


@pytest.fixture(scope="module")
def acquisition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("acq")
    code = main([*SIMULATE, "--voxel-subsamples", "1", "--seed", "1", "-o", str(d / "p.nii.gz"), "-q"])
    assert code == 0
    g = read_projection_file(d / "p.nii.gz").geometry
    write_image(d / "mu.nii.gz", Volume(np.full(g.image_shape, 0.15, np.float32), g.image_affine()))
    return d


@pytest.mark.parametrize("kind", ["scale2", "shear", "mirror"])
def test_every_command_that_takes_a_motion_refuses_a_non_rigid_one(acquisition, tmp_path, kind, capsys):
    d = acquisition
    sched = json.loads((d / "p_schedule.json").read_text())
    n_states = len(sched["states"])
    sched["states"][-1]["matrix"] = _bad(kind).tolist()
    (tmp_path / "s.json").write_text(json.dumps(sched))
    tracker = json.loads((d / "p_tracker.json").read_text())
    tracker["frames"][-1]["matrix"] = _bad(kind).tolist()
    (tmp_path / "tracker.json").write_text(json.dumps(tracker))
    one = _motion_file(tmp_path / "one.json", _bad(kind))
    write_motion_file(tmp_path / "two.json", MotionSet(frames=[MotionRecord(motion=MOTION)] * n_states))
    out = tmp_path / "out.nii.gz"
    runs = {
        "recon-mc schedule": ["recon-mc", d / "p.nii.gz", "--schedule", tmp_path / "s.json", "-o", out],
        "recon-mc --states-from tracker": [
            "recon-mc",
            d / "p.nii.gz",
            "--schedule",
            d / "p_schedule.json",
            "--states-from",
            tmp_path / "tracker.json",
            "-o",
            out,
        ],
        "reconstruct --mu-motion": [
            "reconstruct",
            d / "p.nii.gz",
            "--mu",
            d / "mu.nii.gz",
            "--mu-motion",
            one,
            "-o",
            out,
        ],
        "simulate --states": [*SIMULATE, "--states", one, "-o", out],
    }
    for name, args in runs.items():
        code = main([str(a) for a in [*args, "-q"]])
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.startswith("Error:")]
        assert code == 1 and len(lines) == 1, (name, code, err)
        assert "not a rigid motion (" in lines[0] and KINDS[kind] in lines[0], (name, lines[0])
        assert not out.exists(), name
