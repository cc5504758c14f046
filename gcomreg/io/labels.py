"""Label images: a NIfTI of integer labels plus a JSON sidecar (schema ``gcomreg-labels/1``).

``labels.nii.gz`` holds one integer label per voxel (stored as float32 like every image of
the project, with the real affine); ``labels.json`` (same stem) names the labels::

    {"schema": "gcomreg-labels/1", "image": "labels.nii.gz",
     "labels": [{"value": 0, "name": "air"},
                {"value": 9, "name": "lv_wall", "organ": "heart", ...}],
     "metadata": {"phantom": "mcat", ...}}

Each entry has at least ``value`` (int) and ``name``; extra keys (organ, activity, mu_cm,
volume_ml) are kept. See docs/formats.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import FileFormatError, InputError
from gcomreg.io.images import read_volume, write_image
from gcomreg.io.motionfile import _jsonable
from gcomreg.io.projections import read_sidecar, write_sidecar
from gcomreg.volume import Volume

__all__ = ["LABELS_SCHEMA", "LabelImage", "read_labels", "write_labels"]

LABELS_SCHEMA = "gcomreg-labels/1"


@dataclass(frozen=True)
class LabelImage:
    """Integer labels on a grid and what they mean (``table``: one dict per label value)."""

    volume: Volume
    table: tuple[dict[str, Any], ...]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        values = [int(e["value"]) for e in self.table]
        if len(set(values)) != len(values):
            raise InputError(f"label values repeat in the table: {values}")
        data = self.volume.data
        if not np.array_equal(data, np.round(data)):
            raise InputError("a label image holds integers only")
        unknown = set(np.unique(data).astype(int).tolist()) - set(values)
        if unknown:
            raise InputError(f"label values {sorted(unknown)} are not in the label table")

    def value_of(self, name: str) -> int:
        for e in self.table:
            if e["name"] == name:
                return int(e["value"])
        raise InputError(f"no label {name!r} (have {', '.join(str(e['name']) for e in self.table)})")

    def mask(self, *names: str) -> NDArray[np.bool_]:
        """Voxels whose label is one of ``names``."""
        values = [self.value_of(n) for n in names]
        return np.isin(self.volume.data, np.asarray(values, dtype=np.float32))


def write_labels(path: str | os.PathLike[str], labels: LabelImage) -> Path:
    """Write the NIfTI label image and its JSON sidecar, each atomically."""
    p = Path(path)
    write_image(p, labels.volume)
    side = {
        "schema": LABELS_SCHEMA,
        "image": p.name,
        "labels": _jsonable(list(labels.table)),
        "metadata": _jsonable(labels.metadata),
    }
    write_sidecar(p, side)
    return p


def read_labels(path: str | os.PathLike[str]) -> LabelImage:
    """Read a label image and its sidecar; refuses non-integer labels and unknown values."""
    p = Path(path)
    side = read_sidecar(p, schema=LABELS_SCHEMA, holding="naming the labels")
    vol = read_volume(p)
    try:
        table = tuple(dict(e) for e in side["labels"])
        for e in table:
            e["value"] = int(e["value"])
            e["name"] = str(e["name"])
        return LabelImage(volume=vol, table=table, metadata=dict(side.get("metadata", {})))
    except (KeyError, TypeError, ValueError, OverflowError, InputError) as exc:
        raise FileFormatError(f"{p}: bad label image or table ({exc})") from exc
