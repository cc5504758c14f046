"""Projection files: a NIfTI array plus a JSON sidecar (schema ``gcomreg-projections/1``).

``name.nii.gz`` holds the counts as ``(n_u, n_v, n_views)`` float32 for one energy window, or
``(n_u, n_v, n_views, n_windows)`` for several (window order as in the sidecar). Its affine is
``diag(bin_mm, bin_mm, 1)`` with the u and v origins at the detector centre (a detector frame,
not a world frame). ``name.json`` (same stem) holds the acquisition geometry — angles,
radius per view, heads, bin size, collimator, energy windows — and provenance (phantom,
counts, seed). See docs/formats.md.

Motion schedules (``gcomreg-schedule/1``, JSON) are read and written here too.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import nibabel as nib
import numpy as np

from gcomreg.errors import FileFormatError, InputError
from gcomreg.geometry import (
    AcquisitionGeometry,
    Collimator,
    EnergyWindow,
    ProjectionData,
    check_counts,
    check_number,
    check_numbers,
)
from gcomreg.io.atomic import atomic_path, atomic_write_text, full_suffix
from gcomreg.io.motionfile import _jsonable, read_json
from gcomreg.io.nifti import load_nifti_array
from gcomreg.motion import RigidMotion
from gcomreg.schedule import MotionSchedule

__all__ = [
    "PROJECTIONS_SCHEMA",
    "SCHEDULE_SCHEMA",
    "read_projections",
    "read_schedule",
    "read_sidecar",
    "sidecar_path",
    "write_projections",
    "write_schedule",
    "write_sidecar",
]

PROJECTIONS_SCHEMA = "gcomreg-projections/1"
SCHEDULE_SCHEMA = "gcomreg-schedule/1"


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    suffix = full_suffix(p)
    return p.with_name(p.name[: len(p.name) - len(suffix)] + ".json")


def write_sidecar(path: str | os.PathLike[str], side: dict[str, Any]) -> None:
    """Write ``side`` as the JSON sidecar of the file ``path`` (:func:`sidecar_path`), atomically."""
    atomic_write_text(sidecar_path(path), json.dumps(side, indent=2) + "\n")


def read_sidecar(path: str | os.PathLike[str], *, schema: str, holding: str) -> dict[str, Any]:
    """The JSON sidecar of the file ``path``: an object of ``schema``, else a :class:`FileFormatError`
    (``holding`` says what the sidecar holds, for the message when it is missing)."""
    p = Path(path)
    side_p = sidecar_path(p)
    side = _object(
        read_json(side_p, missing=f"{p}: the sidecar {side_p.name} {holding} is missing"), "the sidecar", str(side_p)
    )
    if side.get("schema") != schema:
        raise FileFormatError(f"{side_p}: schema {side.get('schema')!r}, expected {schema!r}")
    return side


def geometry_to_json(g: AcquisitionGeometry) -> dict[str, Any]:
    return {
        "angles_deg": list(g.angles_deg),
        "radius_mm": list(g.radius_mm),
        "head": list(g.head),
        "n_u": g.n_u,
        "n_v": g.n_v,
        "bin_mm": g.bin_mm,
        "collimator": {
            "name": g.collimator.name,
            "fwhm_at_face_mm": g.collimator.fwhm_at_face_mm,
            "fwhm_slope": g.collimator.fwhm_slope,
        },
        "windows": [{"name": w.name, "center_kev": w.center_kev, "width_kev": w.width_kev} for w in g.windows],
        "conventions": "angles: detector direction (sin t, cos t, 0) in world RAS; u = (cos t, -sin t, 0); "
        "v = +z; radius_mm: rotation axis to collimator face",
    }


def _object(v: Any, what: str, source: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise FileFormatError(f"{source}: {what} must be a JSON object, got {type(v).__name__}")
    return v


def _numbers(v: Any, what: str, quantity: str, source: str) -> tuple[float, ...]:
    if not isinstance(v, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise ValueError(f"{what} must be a list of numbers")
    return check_numbers(v, quantity, where=f"{source}: geometry.{what}")


def _number(v: Any, what: str, quantity: str, source: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{what} must be a number, got {v!r}")
    return check_number(v, quantity, where=f"{source}: geometry.{what}")


def geometry_from_json(d: dict[str, Any], *, source: str) -> AcquisitionGeometry:
    """The acquisition geometry of a sidecar's ``geometry`` object, every number checked against
    its physical range (:data:`gcomreg.geometry.LIMITS`): the message names ``source`` and the
    key (``geometry.bin_mm``, ``geometry.radius_mm[3]``, ``geometry.collimator.fwhm_slope``)."""
    d = _object(d, "'geometry'", source)
    try:
        col = _object(d.get("collimator", {}), "'collimator'", source)
        windows = d.get("windows", [{"name": "photopeak", "center_kev": 140.5, "width_kev": 28.1}])
        if not isinstance(windows, list) or not all(isinstance(w, dict) for w in windows):
            raise ValueError("'windows' must be a list of objects")
        head = d.get("head", [])
        if not isinstance(head, list) or not all(isinstance(h, int) and not isinstance(h, bool) for h in head):
            raise ValueError("'head' must be a list of integers")
        check_numbers(head, "head", where=f"{source}: geometry.head")
        angles = _numbers(d["angles_deg"], "angles_deg", "angle_deg", source)
        check_number(len(angles), "n_views", where=f"{source}: geometry.angles_deg (its length)")
        fwhm = col.get("fwhm_at_face_mm", Collimator.fwhm_at_face_mm)
        slope = col.get("fwhm_slope", Collimator.fwhm_slope)
        win = []
        for k, w in enumerate(windows):
            for key in ("center_kev", "width_kev"):
                _number(w.get(key), f"windows[{k}].{key}", "energy_kev", source)
            win.append(EnergyWindow(str(w["name"]), float(w["center_kev"]), float(w["width_kev"])))
        return AcquisitionGeometry(
            angles_deg=angles,
            radius_mm=_numbers(d["radius_mm"], "radius_mm", "radius_mm", source),
            head=tuple(head),
            n_u=int(_number(d["n_u"], "n_u", "n_bins", source)),
            n_v=int(_number(d["n_v"], "n_v", "n_bins", source)),
            bin_mm=_number(d["bin_mm"], "bin_mm", "bin_mm", source),
            collimator=Collimator(
                fwhm_at_face_mm=_number(fwhm, "collimator.fwhm_at_face_mm", "fwhm_at_face_mm", source),
                fwhm_slope=_number(slope, "collimator.fwhm_slope", "fwhm_slope", source),
                name=str(col.get("name", "custom")),
            ),
            windows=tuple(win),
        )
    except InputError as exc:
        msg = str(exc)
        raise FileFormatError(msg if msg.startswith(source) else f"{source}: bad acquisition geometry ({msg})") from exc
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        what = f"'{exc.args[0]}' is missing" if isinstance(exc, KeyError) else str(exc)
        raise FileFormatError(f"{source}: bad acquisition geometry ({what})") from exc


def write_projections(path: str | os.PathLike[str], data: ProjectionData) -> Path:
    """Write ``name.nii.gz`` (or ``.nii``) and its ``name.json`` sidecar, each atomically."""
    p = Path(path)
    if not str(p).lower().endswith((".nii", ".nii.gz")):
        raise FileFormatError(f"{p}: projections are written as .nii or .nii.gz (plus a .json sidecar)")
    g = data.geometry
    names = [w.name for w in g.windows]
    arrs = [np.transpose(data.windows[n], (1, 2, 0)) for n in names]  # (u, v, view)
    arr = arrs[0] if len(arrs) == 1 else np.stack(arrs, axis=-1)
    affine = np.diag([g.bin_mm, g.bin_mm, 1.0, 1.0])
    affine[0, 3] = -g.bin_mm * (g.n_u - 1) / 2.0
    affine[1, 3] = -g.bin_mm * (g.n_v - 1) / 2.0
    img = nib.Nifti1Image(np.asarray(arr, dtype=np.float32), affine)
    img.header.set_data_dtype(np.float32)
    img.header.set_xyzt_units(xyz="mm")
    img.header["descrip"] = b"gcomreg projections (u, v, view[, window])"
    with atomic_path(p) as tmp:
        nib.save(img, str(tmp))
    side = {
        "schema": PROJECTIONS_SCHEMA,
        "data": p.name,
        "axes": ["u", "v", "view", "window"][: arr.ndim],
        "geometry": geometry_to_json(g),
        "metadata": _jsonable(data.metadata),
    }
    write_sidecar(p, side)
    return p


def read_projections(path: str | os.PathLike[str]) -> ProjectionData:
    """Read projections and their sidecar; refuses NaN/Inf and negative counts."""
    p = Path(path)
    side_p = sidecar_path(p)
    if not p.exists():
        raise FileFormatError(f"{p}: no such projection file")
    side = read_sidecar(p, schema=PROJECTIONS_SCHEMA, holding="with the acquisition geometry")
    g = geometry_from_json(side.get("geometry", {}), source=str(side_p))
    arr, affine = load_nifti_array(p)
    pixdim = np.linalg.norm(affine[:3, :2], axis=0)
    if not np.allclose(pixdim, g.bin_mm, rtol=1e-3):
        raise FileFormatError(
            f"{p}: the NIfTI's bin size ({pixdim[0]:g} x {pixdim[1]:g} mm, from its affine) differs from the "
            f"sidecar's bin_mm ({g.bin_mm:g} mm in {side_p.name}); the two must agree"
        )
    if arr.ndim == 3:
        arr = arr[..., None]
    if arr.ndim != 4 or arr.shape[:3] != (g.n_u, g.n_v, g.n_views) or arr.shape[3] != len(g.windows):
        raise FileFormatError(
            f"{p}: array shape {arr.shape} does not match the sidecar "
            f"(u={g.n_u}, v={g.n_v}, views={g.n_views}, windows={len(g.windows)})"
        )
    if not np.all(np.isfinite(arr)):
        raise FileFormatError(f"{p}: projections hold NaN or Inf")
    if np.any(arr < 0):
        raise FileFormatError(f"{p}: projections hold negative counts")
    check_counts(arr, where=str(p))  # the warning for projections without counts
    windows = {w.name: np.ascontiguousarray(np.transpose(arr[..., i], (2, 0, 1))) for i, w in enumerate(g.windows)}
    metadata = side.get("metadata") or {}
    try:
        return ProjectionData(geometry=g, windows=windows, metadata=_object(metadata, "'metadata'", str(side_p)))
    except InputError as exc:
        raise FileFormatError(f"{p}: {exc}") from exc


def write_schedule(path: str | os.PathLike[str], schedule: MotionSchedule) -> None:
    d = {
        "schema": SCHEDULE_SCHEMA,
        "states": [
            {"name": n, "matrix": m.matrix.tolist()} for n, m in zip(schedule.names, schedule.states, strict=True)
        ],
        "weights": schedule.weights.tolist(),
        "metadata": _jsonable(schedule.metadata),
        "conventions": "matrix: reference point -> state point, world mm RAS+; weights[view][state] = time fraction",
    }
    atomic_write_text(path, json.dumps(d, indent=1) + "\n")


def read_schedule(path: str | os.PathLike[str]) -> MotionSchedule:
    p = Path(path)
    d = read_json(p, missing=f"{p}: no such schedule file")
    d = _object(d, "a schedule", str(p))
    if d.get("schema") != SCHEDULE_SCHEMA:
        raise FileFormatError(f"{p}: schema {d.get('schema')!r}, expected {SCHEDULE_SCHEMA!r}")
    try:
        raw_states = d["states"]
        if not isinstance(raw_states, list) or not raw_states or not all(isinstance(s, dict) for s in raw_states):
            raise ValueError("'states' must be a non-empty list of objects")
        names = tuple(str(s.get("name", f"state{i}")) for i, s in enumerate(raw_states))
        states = []
        for i, s in enumerate(raw_states):
            try:  # a state that scales, shears or mirrors is refused (gcomreg.motion.check_rigid), not snapped
                states.append(RigidMotion.from_matrix(s["matrix"], orthonormalize=True))
            except InputError as exc:
                raise FileFormatError(f"{p}: state {i} ({names[i]}): {exc}") from exc
        weights = np.asarray(d["weights"], dtype=float)
        if weights.ndim != 2:
            raise ValueError(f"'weights' must be a (views, states) table, got shape {weights.shape}")
        return MotionSchedule(
            states=tuple(states),
            weights=weights,
            names=names,
            metadata=_object(d.get("metadata") or {}, "'metadata'", str(p)),
        )
    except (KeyError, TypeError, ValueError, OverflowError, InputError) as exc:
        raise FileFormatError(f"{p}: bad schedule ({exc})") from exc
