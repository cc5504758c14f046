"""Hostile geometry for the tests: a small acquisition, and setters of one number in a sidecar, an
Interfile header or a DICOM dataset."""

from __future__ import annotations

from typing import Any

import numpy as np
import pydicom

from gcomreg.geometry import AcquisitionGeometry, Collimator, EnergyWindow, ProjectionData
from gcomreg.io.interfile import _norm_key


def acquisition(*, windows: tuple[EnergyWindow, ...] | None = None) -> ProjectionData:
    angles = tuple(float(a) for a in (30.0 + 45.0 * np.arange(8)) % 360.0)
    g = AcquisitionGeometry(
        angles_deg=angles,
        radius_mm=(200.0,),
        n_u=8,
        n_v=6,
        bin_mm=4.5,
        collimator=Collimator(4.0, 0.035),
        windows=windows or (EnergyWindow("photopeak", 140.5, 28.1),),
    )
    rng = np.random.default_rng(3)
    return ProjectionData(g, {w.name: rng.poisson(20.0, (8, 8, 6)).astype(np.float32) for w in g.windows})


def set_json(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    node = doc["geometry"]
    for k in path[:-1]:
        node = node[k]
    if isinstance(node[path[-1]], list) and not isinstance(value, list):
        node[path[-1]] = [value] * len(node[path[-1]])
    else:
        node[path[-1]] = value


def set_key(text: str, key: str, value: str) -> str:
    """The header with the value of (the first line of) ``key`` replaced."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if ":=" in line and _norm_key(line.partition(":=")[0]) == _norm_key(key):
            lines[i] = f"{line.partition(':=')[0]}:= {value}"
            return "\n".join(lines) + "\n"
    raise AssertionError(f"no key {key!r}")


def dicom_set(ds: pydicom.Dataset, path: str, value: str) -> None:
    """``path``: ``Keyword`` or ``Sequence.Keyword`` (item 0) or ``Seq.Seq.Keyword``; a
    multi-valued element gets ``value`` in every place."""
    *seqs, kw = path.split(".")
    node = ds
    for s in seqs:
        node = node[s].value[0]
    old = node[kw].value
    n = len(old) if isinstance(old, pydicom.multival.MultiValue) else 1
    node[kw].value = [value] * n if n > 1 else value
