"""ITK transform files (``.tfm``, text ``#Insight Transform File V1.0``).

ITK works in LPS+ physical coordinates and a transform maps points of the
*fixed* image to the *moving* image. gcomreg's motion maps reference (= fixed)
points to moving points in RAS+, so the export only changes the frame:
``M_lps = F · M · F`` with ``F = diag(−1, −1, 1)``. Then
``SimpleITK.Resample(moving, reference, SimpleITK.ReadTransform(path))`` lands
the moving image on the reference. The transform is written as
``AffineTransform_double_3_3`` (rigid matrix, centre 0), which ITK, SimpleITK,
elastix' transformix (via ITK) and 3D Slicer read.

ANTs (``antsApplyTransforms -t FILE.mat``) reads ITK's binary MATLAB form instead: a MATLAB
v4 ``.mat`` file (ITK's ``MatlabTransformIO``) holding two double column vectors, one named
after the transform class (``MatrixOffsetTransformBase_double_3_3``: the 9 matrix entries row
by row, then the 3 translation entries) and ``fixed`` (the centre of rotation, here 0). The
direction and frame are those of the text form, so ``antsApplyTransforms -i moving -r
reference -t FILE.mat`` lands the moving image on the reference.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_path, atomic_write_text
from gcomreg.io.lps import ras_to_lps
from gcomreg.motion import RigidMotion

__all__ = [
    "ITK_MAT_TRANSFORM",
    "itk_frame_paths",
    "read_itk_mat",
    "read_itk_transform",
    "write_itk_frames",
    "write_itk_mat",
    "write_itk_transform",
]

#: The transform class name ANTs writes for rigid and affine ``.mat`` files.
ITK_MAT_TRANSFORM = "MatrixOffsetTransformBase_double_3_3"


def format_itk_transform(motion: RigidMotion) -> str:
    m = ras_to_lps(motion.matrix)
    params = [*m[:3, :3].ravel(), *m[:3, 3]]
    return (
        "#Insight Transform File V1.0\n"
        "#Transform 0\n"
        "Transform: AffineTransform_double_3_3\n"
        "Parameters: " + " ".join(f"{v:.17g}" for v in params) + "\n"
        "FixedParameters: 0 0 0\n"
    )


def write_itk_transform(path: str | os.PathLike[str], motion: RigidMotion) -> None:
    """Write ``motion`` as an ITK text transform (fixed = reference → moving, LPS)."""
    atomic_write_text(path, format_itk_transform(motion))


def itk_frame_paths(folder: str | os.PathLike[str], n_frames: int) -> list[Path]:
    """The transform files of a series' frames in ``folder``: ``frame-0000.tfm``, ``frame-0001.tfm`` …"""
    return [Path(folder) / f"frame-{k:04d}.tfm" for k in range(n_frames)]


def write_itk_frames(folder: str | os.PathLike[str], motions: list[RigidMotion]) -> list[Path]:
    """One ITK text transform per frame (:func:`itk_frame_paths`; the folder is made if needed), each
    mapping reference (fixed) points to that frame's points, so that resampling frame ``k`` with its
    file lands it on the reference."""
    paths = itk_frame_paths(folder, len(motions))
    Path(folder).mkdir(parents=True, exist_ok=True)
    for p, m in zip(paths, motions, strict=True):
        write_itk_transform(p, m)
    return paths


def read_itk_transform(path: str | os.PathLike[str]) -> RigidMotion:
    """Read a single affine/rigid ITK text transform back into a RAS motion."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{p}: cannot read ({exc})") from exc
    fields: dict[str, str] = {}
    for line in lines:
        if ":" in line and not line.startswith("#"):
            key, _, val = line.partition(":")
            fields.setdefault(key.strip(), val.strip())
    kind = fields.get("Transform", "")
    if not kind.startswith(("AffineTransform", "MatrixOffsetTransformBase")):
        raise FileFormatError(f"{p}: unsupported ITK transform {kind!r}")
    try:
        par = np.array(fields["Parameters"].split(), dtype=float)
        fix = np.array(fields.get("FixedParameters", "0 0 0").split(), dtype=float)
    except (KeyError, ValueError) as exc:
        raise FileFormatError(f"{p}: malformed Parameters/FixedParameters") from exc
    return _matrix_offset(par, fix, p)


def _matrix_offset(par: np.ndarray, fix: np.ndarray, p: Path) -> RigidMotion:
    """The RAS motion of an ITK matrix-offset transform read from ``p``: ``par`` the 3x3 matrix
    (row by row) and the translation, ``fix`` the centre (LPS mm); checked, or refused naming the file."""
    if par.size != 12 or fix.size != 3:
        raise FileFormatError(f"{p}: expected 12 parameters and a 3-D centre")
    if not (np.all(np.isfinite(par)) and np.all(np.isfinite(fix))):
        raise FileFormatError(f"{p}: the parameters are not all finite")
    a = par[:9].reshape(3, 3)
    m = np.eye(4)
    m[:3, :3] = a
    m[:3, 3] = par[9:] + fix - a @ fix
    return _rigid(m, p)


def _rigid(m_lps: np.ndarray, p: Path) -> RigidMotion:
    """The RAS motion of an LPS matrix read from ``p``: rigid (:func:`gcomreg.motion.check_rigid`)
    or refused naming the file. An affine transform that scales, shears or mirrors is refused."""
    try:
        return RigidMotion.from_matrix(ras_to_lps(m_lps), orthonormalize=True)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise FileFormatError(f"{p}: {exc}") from exc


def write_itk_mat(path: str | os.PathLike[str], motion: RigidMotion) -> Path:
    """Write ``motion`` as an ITK/ANTs MATLAB v4 ``.mat`` transform (fixed = reference → moving, LPS)."""
    from scipy.io import savemat

    p = Path(path)
    if p.suffix.lower() != ".mat":
        raise FileFormatError(f"{p}: an ANTs/ITK MATLAB transform needs a .mat name")
    m = ras_to_lps(motion.matrix)
    params = np.concatenate([m[:3, :3].ravel(), m[:3, 3]]).reshape(12, 1)
    with atomic_path(p) as tmp:
        savemat(str(tmp), {ITK_MAT_TRANSFORM: params, "fixed": np.zeros((3, 1))}, format="4")
    return p


def read_itk_mat(path: str | os.PathLike[str]) -> RigidMotion:
    """Read an ITK/ANTs MATLAB ``.mat`` rigid or affine transform (as ANTs writes it) as a RAS motion."""
    from scipy.io import loadmat

    p = Path(path)
    try:
        d = loadmat(str(p))
    except Exception as exc:  # scipy raises assorted errors on non-MATLAB bytes
        raise FileFormatError(f"{p}: not a readable MATLAB .mat transform ({exc})") from exc
    names = [k for k in d if not k.startswith("__") and k != "fixed"]
    if len(names) != 1 or not names[0].startswith(("MatrixOffsetTransformBase", "AffineTransform", "Euler3D")):
        raise FileFormatError(f"{p}: expected one ITK matrix-offset transform, found {names}")
    try:
        par = np.asarray(d[names[0]], dtype=float).ravel()
        fix = np.asarray(d.get("fixed", np.zeros(3)), dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise FileFormatError(f"{p}: the transform parameters are not numbers ({exc})") from exc
    return _matrix_offset(par, fix, p)
