"""Motion files: JSON, schema ``gcomreg-motion/1`` (docs/formats.md).

``matrix`` (4x4, world mm RAS+, reference point → moving point) is the one
source of truth; ``center_mm``, ``rotation_deg`` (Euler, R = Rz·Ry·Rx) and
``translation_mm`` (about ``center_mm``) are views of it written for people.
Readers ignore keys they do not know; method details travel in ``details``-like
extra keys that are kept on read and written back unchanged.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.frames import FrameRef
from gcomreg.motion import RigidMotion
from gcomreg.timing import FrameTimes

__all__ = [
    "SCHEMA",
    "MotionRecord",
    "MotionSet",
    "match_motions",
    "read_motion_file",
    "read_motion_frame",
    "write_motion_file",
]

SCHEMA = "gcomreg-motion/1"
_VIEW_KEYS = {"matrix", "center_mm", "rotation_deg", "translation_mm", "rotation_angle_deg"}
_CORE_KEYS = {"moving", "index", "method", "rmsd", "relative_rmsd", "start_s", "duration_s"}


@dataclass
class MotionRecord:
    """One frame of a motion file: the motion of one moving image relative to the reference."""

    motion: RigidMotion
    index: int = 0
    moving: str | None = None
    method: str = "unknown"
    center_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rmsd: float | None = None
    relative_rmsd: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    #: The frame's start (s from the series' time zero) and duration (s) when the image is a time
    #: frame of a dynamic series (docs/formats.md); written only when known.
    start_s: float | None = None
    duration_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "moving": self.moving,
            "index": self.index,
            "method": self.method,
        }
        if self.start_s is not None and self.duration_s is not None:
            d["start_s"] = float(self.start_s)
            d["duration_s"] = float(self.duration_s)
        d["matrix"] = [[float(v) for v in row] for row in self.motion.matrix]
        d.update(self.motion.describe(self.center_mm))
        d["rmsd"] = _num(self.rmsd)
        d["relative_rmsd"] = _num(self.relative_rmsd)
        d.update(_jsonable(self.extra))
        return d


@dataclass
class MotionSet:
    """A motion file: one reference and one record per moving image, in order."""

    frames: list[MotionRecord]
    reference: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"schema": SCHEMA, "reference": self.reference}
        d.update(_jsonable(self.extra))
        d["frames"] = [f.to_json() for f in self.frames]
        return d

    def motions(self) -> list[RigidMotion]:
        return [f.motion for f in self.frames]

    def frame_times(self) -> FrameTimes | None:
        """The frames' times (validated: sorted, not overlapping) when every frame has them, else ``None``."""
        starts = [f.start_s for f in self.frames if f.start_s is not None]
        durations = [f.duration_s for f in self.frames if f.duration_s is not None]
        if not self.frames or len(starts) != len(self.frames) or len(durations) != len(self.frames):
            return None
        return FrameTimes.from_lists(starts, durations)


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        return _num(float(obj))
    if isinstance(obj, RigidMotion):
        return _jsonable(obj.matrix)
    return obj


def dumps_motion(ms: MotionSet) -> str:
    return json.dumps(ms.to_json(), indent=2) + "\n"


def write_motion_file(path: str | os.PathLike[str], ms: MotionSet) -> None:
    """Write atomically; ``-`` writes to standard output."""
    text = dumps_motion(ms)
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    atomic_write_text(path, text)


def read_json(path: str | os.PathLike[str], *, missing: str, what: str = "readable JSON") -> Any:
    """The JSON value in a file; :class:`FileFormatError` ``missing`` (the whole message) if there is
    no such file, ``"{path}: not {what} (reason)"`` if it cannot be read or parsed."""
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise FileFormatError(missing) from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{p}: not {what} ({exc})") from exc


def read_motion_file(path: str | os.PathLike[str]) -> MotionSet:
    """Read and validate a ``gcomreg-motion/1`` file."""
    raw = read_json(path, missing=f"{Path(path)}: no such motion file", what="a readable JSON motion file")
    return parse_motion_json(raw, source=str(Path(path)))


def read_motion_frame(spec: str | os.PathLike[str]) -> RigidMotion:
    """One motion from ``FILE.json#k`` (frame ``k`` of ``frames``, counted from 0) or ``FILE.json``
    (its only frame; a file with several frames needs ``#k``). The label is a :class:`FrameRef`."""
    ref = FrameRef.parse(spec)
    path, k = Path(ref.path), ref.frame
    if k is None and "#" in ref.path and not path.exists():
        raise FileFormatError(f"{spec}: the frame after '#' must be a number (FILE.json#k, k from 0)")
    ms = read_motion_file(path)
    n = len(ms.frames)
    if k is None:
        if n != 1:
            raise FileFormatError(f"{path}: the motion file has {n} frames; pick one with {path}#k (k = 0 … {n - 1})")
        k = 0
    if not 0 <= k < n:
        raise FileFormatError(f"{path}: no frame {k} (the motion file has {n}: 0 … {n - 1})")
    return ms.frames[k].motion


def parse_motion_json(raw: Any, *, source: str = "<motion>") -> MotionSet:
    if not isinstance(raw, dict):
        raise FileFormatError(f"{source}: a motion file is a JSON object")
    schema = raw.get("schema")
    if schema != SCHEMA:
        raise FileFormatError(f"{source}: schema is {schema!r}, expected {SCHEMA!r}")
    frames_raw = raw.get("frames")
    if not isinstance(frames_raw, list) or not frames_raw:
        raise FileFormatError(f"{source}: 'frames' must be a non-empty list")
    frames = []
    for i, fr in enumerate(frames_raw):
        if not isinstance(fr, dict) or "matrix" not in fr:
            raise FileFormatError(f"{source}: frame {i} has no 'matrix'")
        try:
            motion = RigidMotion.from_matrix(fr["matrix"], orthonormalize=True)  # motion.check_rigid
        except (TypeError, ValueError, OverflowError) as exc:  # InputError is a ValueError
            raise FileFormatError(f"{source}: frame {i}: bad matrix: {exc}") from exc
        where = f"{source}: frame {i}"
        extra = {k: v for k, v in fr.items() if k not in _VIEW_KEYS | _CORE_KEYS}
        frames.append(
            MotionRecord(
                motion=motion,
                index=_int_field(fr, "index", i, where),
                moving=_optional_str(fr, "moving", where),
                method=str(fr.get("method", "unknown")),
                center_mm=_center(fr.get("center_mm"), where),
                rmsd=_optional_number(fr, "rmsd", where),
                relative_rmsd=_optional_number(fr, "relative_rmsd", where),
                extra=extra,
                start_s=_optional_number(fr, "start_s", where),
                duration_s=_optional_number(fr, "duration_s", where),
            )
        )
    reference = raw.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise FileFormatError(f"{source}: 'reference' must be a file name (text) or null")
    extra = {k: v for k, v in raw.items() if k not in ("schema", "reference", "frames")}
    return MotionSet(frames=frames, reference=reference, extra=extra)


def _int_field(d: dict[str, Any], key: str, default: int, where: str) -> int:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            return int(v)
        raise FileFormatError(f"{where}: {key!r} must be an integer, got {v!r}")
    return v


def _optional_str(d: dict[str, Any], key: str, where: str) -> str | None:
    v = d.get(key)
    if v is not None and not isinstance(v, str):
        raise FileFormatError(f"{where}: {key!r} must be text or null, got {v!r}")
    return v


def _optional_number(d: dict[str, Any], key: str, where: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise FileFormatError(f"{where}: {key!r} must be a number or null, got {v!r}")
    return _num(v)


def _center(v: Any, where: str) -> tuple[float, float, float]:
    if v is None:
        return (0.0, 0.0, 0.0)
    ok = (
        isinstance(v, list)
        and len(v) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    )
    if not ok:
        raise FileFormatError(f"{where}: 'center_mm' must be 3 finite numbers (mm), got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _keys(label: FrameRef, bases: list[Path | None]) -> set[tuple[str, int]]:
    """The resolved paths a label may name (as given, and relative to each base folder), with its frame."""
    out = set()
    for base in bases:
        p = Path(label.path)
        if base is not None and not p.is_absolute():
            p = base / p
        try:
            resolved = str(p.resolve())
        except OSError:
            resolved = str(p)
        out.add((resolved, label.frame_or_zero))
    return out


def _name_key(label: FrameRef) -> tuple[str, int]:
    return Path(label.path).name, label.frame_or_zero


def match_motions(
    labels: Sequence[str | FrameRef | None],
    ms: MotionSet,
    *,
    motion_file: str | os.PathLike[str] | None = None,
) -> list[RigidMotion]:
    """The motion of each image from a motion file: the one rule every command that reads motions
    for images uses (``sum``, ``compare motion``, ``recon-mc --states-from``; docs/formats.md,
    "Matching motion-file frames to images").

    ``labels`` name the images (:class:`FrameRef` or its text ``path``/``path#k``; ``None``: an
    image without a name, e.g. a schedule state or a frame whose ``moving`` is empty).

    1. **By name.** A label takes the first frame whose ``moving`` names the same image: the same
       file — paths compared once resolved, a relative path in the motion file taken against the
       current folder and then the motion file's folder; failing that, the same file name — and
       the same frame (a lone image counts as frame 0: ``a.nii.gz`` and ``a.nii.gz#0`` match). A
       label naming the motion file's ``reference`` gets the identity.
    2. **In order**, only when no label matched by name: as many frames as labels (frame k for
       label k), or one frame fewer (the first label is the reference and gets the identity: the
       layout ``gcomreg estimate REF MOV…`` writes).
    3. Anything else is an error naming the images left without a frame.
    """
    refs = [None if lab is None else FrameRef.parse(lab) for lab in labels]
    bases: list[Path | None] = [None]
    if motion_file is not None:
        bases.append(Path(motion_file).resolve().parent)
    records = [
        (f, _keys(FrameRef.parse(f.moving), bases), _name_key(FrameRef.parse(f.moving))) for f in ms.frames if f.moving
    ]
    reference = FrameRef.parse(ms.reference) if ms.reference else None
    ref_keys = _keys(reference, bases) if reference is not None else set()
    out: list[RigidMotion | None] = []
    for ref in refs:
        found = None
        if ref is not None:
            key = _keys(ref, [None])
            found = next((rec.motion for rec, keys, _ in records if key & keys), None)
            if found is None:
                found = next((rec.motion for rec, _, name in records if name == _name_key(ref)), None)
            if found is None and key & ref_keys:
                found = RigidMotion.identity()
        out.append(found)
    if all(m is None for m in out):
        if len(labels) == len(ms.frames):
            return ms.motions()
        if len(labels) == len(ms.frames) + 1:
            return [RigidMotion.identity(), *ms.motions()]
    missing = [
        str(lab) if lab is not None else f"image {k + 1}"
        for k, (lab, m) in enumerate(zip(refs, out, strict=True))
        if m is None
    ]
    if missing:
        raise FileFormatError(
            f"the motion file has no frame for {', '.join(missing)} "
            f"({len(ms.frames)} frames for {len(labels)} images; frames name: "
            f"{', '.join(str(f.moving) for f in ms.frames)})"
        )
    return [m for m in out if m is not None]
