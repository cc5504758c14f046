"""Confounds tables: the head-motion regressors of a series as fMRIPrep and PETPrep write them.

A tab-separated file with a header row and one row per frame (BIDS ``_desc-confounds_timeseries.tsv``):

* ``trans_x``, ``trans_y``, ``trans_z`` (mm) — the translation of the motion about the reference
  image's centre of mass (the displacement of the head's centroid), along world x, y, z (RAS+);
* ``rot_x``, ``rot_y``, ``rot_z`` (radians) — its Euler angles, ``R = Rz·Ry·Rx`` about the fixed
  world axes through that centre (gcomreg's convention, docs/conventions.md);
* ``framewise_displacement`` (mm) — Power et al. (NeuroImage 59, 2012):
  ``FD_k = Σ |Δtrans| + r · Σ |Δrot|`` between frame ``k − 1`` and ``k`` with ``r = 50`` mm (the
  head as a sphere of 50 mm), ``n/a`` for the first frame, as fMRIPrep and PETPrep write it;
* ``frame_start_s``, ``frame_duration_s`` (s, when the series has frame times) and ``motion_status``
  (``reference``, ``estimated``, ``carried``, ``excluded``; when known): gcomreg's additions, after
  the standard columns, so that a reader selecting columns by name is unaffected.

Every motion maps reference points to the frame's points, so the parameters are the frame's head
position relative to the reference. A JSON sidecar beside the table (``.json``, same stem)
describes each column, as BIDS recommends for tabular files. Missing values are ``n/a``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_write_text
from gcomreg.motion import RigidMotion
from gcomreg.timing import FrameTimes

__all__ = [
    "CONFOUND_COLUMNS",
    "FD_RADIUS_MM",
    "confound_parameters",
    "framewise_displacement",
    "read_confounds",
    "write_confounds",
]

#: The standard columns, in order.
CONFOUND_COLUMNS = ("trans_x", "trans_y", "trans_z", "rot_x", "rot_y", "rot_z", "framewise_displacement")
#: The head radius (mm) that turns rotations into displacements in the framewise displacement.
FD_RADIUS_MM = 50.0

_DESCRIPTIONS = {
    "trans_x": ("Translation along world x (RAS+, towards the patient's right) of the head's centre of mass", "mm"),
    "trans_y": ("Translation along world y (anterior)", "mm"),
    "trans_z": ("Translation along world z (superior)", "mm"),
    "rot_x": ("Euler angle about world x; R = Rz·Ry·Rx about the reference centre of mass", "rad"),
    "rot_y": ("Euler angle about world y", "rad"),
    "rot_z": ("Euler angle about world z", "rad"),
    "framewise_displacement": (
        f"Framewise displacement (Power et al. 2012): sum of absolute frame-to-frame changes of the "
        f"translations plus {FD_RADIUS_MM:g} mm times those of the rotations (radians); n/a for the first frame",
        "mm",
    ),
    "frame_start_s": ("Frame start relative to the series' time zero (BIDS FrameTimesStart)", "s"),
    "frame_duration_s": ("Frame duration (BIDS FrameDuration)", "s"),
    "motion_status": (
        "gcomreg: reference, estimated, carried (the motion of the nearest reliable frame: an early or "
        "unreliable frame) or excluded",
        None,
    ),
}


def confound_parameters(motions: Sequence[RigidMotion], *, center_mm: ArrayLike) -> NDArray[np.float64]:
    """``(n, 6)``: ``trans_x, trans_y, trans_z`` (mm, about ``center_mm``) and ``rot_x, rot_y, rot_z``
    (radians, Euler ``R = Rz·Ry·Rx``) of each motion."""
    c = np.asarray(center_mm, dtype=np.float64)
    rows = [np.concatenate([m.translation_mm(c), np.radians(m.euler_deg())]) for m in motions]
    return np.asarray(rows, dtype=np.float64).reshape(len(motions), 6)


def framewise_displacement(params: ArrayLike, *, radius_mm: float = FD_RADIUS_MM) -> NDArray[np.float64]:
    """Power et al. (2012): ``FD_k = Σ_xyz |Δtrans| + radius · Σ_xyz |Δrot|`` (mm) from ``(n, 6)``
    parameters (mm, radians); ``FD_0`` is NaN (no previous frame).

    >>> framewise_displacement([[0, 0, 0, 0, 0, 0], [1, 0, -1, 0, 0.01, 0]]).round(6).tolist()
    [nan, 2.5]
    """
    p = np.asarray(params, dtype=np.float64).reshape(-1, 6)
    fd = np.full(len(p), np.nan)
    if len(p) > 1:
        d = np.abs(np.diff(p, axis=0))
        fd[1:] = d[:, :3].sum(axis=1) + radius_mm * d[:, 3:].sum(axis=1)
    return fd


def _cell(v: object) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    f = float(v)  # type: ignore[arg-type]
    return "n/a" if not math.isfinite(f) else repr(f)


def write_confounds(
    path: str | os.PathLike[str],
    motions: Sequence[RigidMotion],
    *,
    center_mm: ArrayLike,
    times: FrameTimes | None = None,
    statuses: Sequence[str] | None = None,
) -> Path:
    """Write the confounds table (and its JSON sidecar, ``path`` with ``.json``) atomically."""
    p = Path(path)
    if p.suffix.lower() != ".tsv":
        raise FileFormatError(f"{p}: a confounds table is a .tsv file")
    n = len(motions)
    if times is not None and len(times) != n:
        raise FileFormatError(f"{n} motions but frame times for {len(times)}")
    if statuses is not None and len(statuses) != n:
        raise FileFormatError(f"{n} motions but {len(statuses)} statuses")
    params = confound_parameters(motions, center_mm=center_mm)
    fd = framewise_displacement(params)
    cols = list(CONFOUND_COLUMNS)
    if times is not None:
        cols += ["frame_start_s", "frame_duration_s"]
    if statuses is not None:
        cols.append("motion_status")
    lines = ["\t".join(cols)]
    for k in range(n):
        row: list[object] = [*params[k], fd[k]]
        if times is not None:
            row += [float(times.start_s[k]), float(times.duration_s[k])]
        if statuses is not None:
            row.append(statuses[k])
        lines.append("\t".join(_cell(v) for v in row))
    side = {
        c: {"Description": _DESCRIPTIONS[c][0], **({"Units": _DESCRIPTIONS[c][1]} if _DESCRIPTIONS[c][1] else {})}
        for c in cols
    }
    side["framewise_displacement"]["RadiusMm"] = FD_RADIUS_MM  # type: ignore[assignment]
    atomic_write_text(p.with_suffix(".json"), json.dumps(side, indent=2, ensure_ascii=False) + "\n")
    atomic_write_text(p, "\n".join(lines) + "\n")
    return p


def read_confounds(path: str | os.PathLike[str]) -> dict[str, list[float | str | None]]:
    """A confounds table as columns (numbers as floats, ``n/a`` as ``None``, other text as text)."""
    p = Path(path)
    try:
        rows = [line.split("\t") for line in p.read_text(encoding="utf-8").splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{p}: cannot read the confounds table ({exc})") from exc
    if not rows:
        raise FileFormatError(f"{p}: an empty confounds table")
    head = rows[0]
    out: dict[str, list[float | str | None]] = {h: [] for h in head}
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise FileFormatError(f"{p}:{i}: {len(r)} cells for {len(head)} columns")
        for h, v in zip(head, r, strict=True):
            if v == "n/a":
                out[h].append(None)
                continue
            try:
                out[h].append(float(v))
            except ValueError:
                out[h].append(v)
    return out
