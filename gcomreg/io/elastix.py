"""elastix transform parameter files (``TransformParameters.txt``, read by ``transformix``).

elastix, like ITK, works in LPS+ physical coordinates, and its transform maps points of the
*fixed* image to the *moving* image (elastix manual, section 2.6 "Transforms"; the file syntax
is section 5.2: ``(Key value ...)`` lines, strings quoted). With fixed = reference this is
gcomreg's direction, so only the frame changes: ``M_lps = F·M·F``, ``F = diag(−1, −1, 1)``.

The motion is written as an ``EulerTransform`` (``itk::Euler3DTransform``) with
``ComputeZYX "true"``, i.e. ``R = Rz·Ry·Rx`` as in gcomreg, parameters
``(rx ry rz tx ty tz)`` in radians and mm, and ``T(x) = R (x − c) + c + t`` with the
``CenterOfRotationPoint`` ``c`` at the centre of the fixed (reference) grid. ``Size``,
``Spacing``, ``Origin`` and ``Direction`` describe the fixed image in LPS, so
``transformix -in moving.nii.gz -tp FILE -out DIR`` resamples the moving image onto the
reference grid (tested against :func:`gcomreg.resample.resample_volume`). ``Direction`` is
written column by column (the direction cosines of the i axis first), as elastix writes it
(``elxTransformBase.hxx``, ``WriteToFile``: ``direction[j][i]`` with ``j`` fastest).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.lps import lps_ras, ras_to_lps
from gcomreg.motion import RigidMotion, euler_to_rotation, rotation_to_euler
from gcomreg.volume import Volume, spacing_mm

__all__ = ["RIGID_REGISTRATION", "format_elastix_transform", "read_elastix_transform", "write_elastix_transform"]

#: An elastix parameter file (``elastix -p``) for a rigid registration: Euler transform, three
#: resolutions, 4096 random samples per iteration; ``{metric}`` and ``{iterations}`` to fill in
#: (:meth:`str.format`).
RIGID_REGISTRATION = """
(FixedInternalImagePixelType "float")
(MovingInternalImagePixelType "float")
(FixedImageDimension 3)
(MovingImageDimension 3)
(UseDirectionCosines "true")
(Registration "MultiResolutionRegistration")
(Interpolator "BSplineInterpolator")
(ResampleInterpolator "FinalBSplineInterpolator")
(Resampler "DefaultResampler")
(FixedImagePyramid "FixedSmoothingImagePyramid")
(MovingImagePyramid "MovingSmoothingImagePyramid")
(Optimizer "AdaptiveStochasticGradientDescent")
(Transform "EulerTransform")
(Metric "{metric}")
(AutomaticScalesEstimation "true")
(AutomaticTransformInitialization "true")
(AutomaticTransformInitializationMethod "CenterOfGravity")
(HowToCombineTransforms "Compose")
(NumberOfResolutions 3)
(MaximumNumberOfIterations {iterations})
(NumberOfSpatialSamples 4096)
(NewSamplesEveryIteration "true")
(ImageSampler "Random")
(BSplineInterpolationOrder 1)
(FinalBSplineInterpolationOrder 3)
(DefaultPixelValue 0)
(WriteResultImage "false")
(ResultImagePixelType "float")
(ResultImageFormat "nii")
"""


def _nums(values: np.ndarray | list[float]) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.asarray(values, dtype=float).ravel())


def lps_grid(volume: Volume) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(origin_mm, spacing_mm, direction)`` of a volume's grid in LPS (ITK's image geometry:
    ``point = origin + direction · diag(spacing) · index``)."""
    a = lps_ras(volume.affine)
    spacing = spacing_mm(a)
    direction = a[:3, :3] / spacing
    return a[:3, 3].copy(), spacing, direction


def format_elastix_transform(
    motion: RigidMotion,
    reference: Volume,
    *,
    interpolation_order: int = 1,
    result_format: str = "nii.gz",
) -> str:
    """The text of an elastix ``TransformParameters`` file for ``motion`` (reference → moving,
    RAS) on the grid of ``reference`` (the fixed image). ``interpolation_order`` is the
    B-spline order transformix resamples with (1: trilinear, as gcomreg's default)."""
    m = ras_to_lps(motion.matrix)
    origin, spacing, direction = lps_grid(reference)
    center = origin + direction @ (spacing * (np.asarray(reference.shape, dtype=float) - 1.0) / 2.0)
    r = m[:3, :3]
    angles = np.deg2rad(rotation_to_euler(r))
    t = m[:3, :3] @ center + m[:3, 3] - center  # T(c) = c + t
    lines = [
        "// gcomreg motion (reference = fixed -> moving), LPS mm; R = Rz*Ry*Rx",
        '(Transform "EulerTransform")',
        "(NumberOfParameters 6)",
        f"(TransformParameters {_nums(list(angles) + list(t))})",
        '(InitialTransformParametersFileName "NoInitialTransform")',
        '(UseBinaryFormatForTransformationParameters "false")',
        '(HowToCombineTransforms "Compose")',
        "(FixedImageDimension 3)",
        "(MovingImageDimension 3)",
        '(FixedInternalImagePixelType "float")',
        '(MovingInternalImagePixelType "float")',
        f"(Size {' '.join(str(int(s)) for s in reference.shape)})",
        "(Index 0 0 0)",
        f"(Spacing {_nums(spacing)})",
        f"(Origin {_nums(origin)})",
        f"(Direction {_nums(direction.T.ravel())})",
        '(UseDirectionCosines "true")',
        f"(CenterOfRotationPoint {_nums(center)})",
        '(ComputeZYX "true")',
        '(ResampleInterpolator "FinalBSplineInterpolator")',
        f"(FinalBSplineInterpolationOrder {int(interpolation_order)})",
        '(Resampler "DefaultResampler")',
        "(DefaultPixelValue 0)",
        f'(ResultImageFormat "{result_format}")',
        '(ResultImagePixelType "float")',
        '(CompressResultImage "false")',
    ]
    return "\n".join(lines) + "\n"


def write_elastix_transform(
    path: str | os.PathLike[str], motion: RigidMotion, reference: Volume, *, interpolation_order: int = 1
) -> Path:
    """Write ``motion`` as an elastix ``TransformParameters`` file for the grid of ``reference``."""
    p = Path(path)
    atomic_write_text(p, format_elastix_transform(motion, reference, interpolation_order=interpolation_order))
    return p


def _values(text: str, key: str, source: str) -> list[str]:
    m = re.search(rf"^\s*\({key}\s+([^)]*)\)", text, flags=re.MULTILINE)
    if m is None:
        raise FileFormatError(f"{source}: no ({key} ...) entry")
    return m.group(1).replace('"', " ").split()


def read_elastix_transform(path: str | os.PathLike[str]) -> RigidMotion:
    """Read an elastix ``EulerTransform`` parameter file (as elastix or gcomreg writes it) back
    into a RAS motion, reference (fixed) → moving. Only a single Euler transform without an
    initial transform is accepted."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{p}: cannot read ({exc})") from exc
    kind = _values(text, "Transform", str(p))
    if kind != ["EulerTransform"]:
        raise FileFormatError(f"{p}: transform {' '.join(kind)!r}; only EulerTransform is read")
    init = _values(text, "InitialTransformParametersFileName", str(p)) if "InitialTransform" in text else []
    if init and init != ["NoInitialTransform"]:
        raise FileFormatError(f"{p}: chained initial transforms are not supported")
    try:
        par = np.array(_values(text, "TransformParameters", str(p)), dtype=float)
        center = np.array(_values(text, "CenterOfRotationPoint", str(p)), dtype=float)
    except ValueError as exc:
        raise FileFormatError(f"{p}: malformed numbers ({exc})") from exc
    if par.size != 6 or center.size != 3:
        raise FileFormatError(f"{p}: expected 6 Euler parameters and a 3-D centre of rotation")
    if not (np.all(np.isfinite(par)) and np.all(np.isfinite(center))):
        raise FileFormatError(f"{p}: the transform parameters or the centre of rotation are not all finite")
    zyx = re.search(r'\(ComputeZYX\s+"true"\)', text) is not None
    rx, ry, rz = par[:3]
    if zyx:
        r = euler_to_rotation(np.rad2deg([rx, ry, rz]))
    else:  # itk::Euler3DTransform default order: R = Rz·Rx·Ry
        rz_m = euler_to_rotation([0.0, 0.0, np.rad2deg(rz)])
        rx_m = euler_to_rotation([np.rad2deg(rx), 0.0, 0.0])
        ry_m = euler_to_rotation([0.0, np.rad2deg(ry), 0.0])
        r = rz_m @ rx_m @ ry_m
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = par[3:] + center - r @ center
    try:
        return RigidMotion.from_matrix(ras_to_lps(m), orthonormalize=True)  # gcomreg.motion.check_rigid
    except ValueError as exc:
        raise FileFormatError(f"{p}: {exc}") from exc
