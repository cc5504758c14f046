"""Run in the peers environment (PyTomography): read a SIMIND-style .h00 that gcomreg wrote with
PyTomography's own reader, project the object (``object.npy``, PyTomography's axes) with
PyTomography's projector, and print JSON: per-view centroid offsets (bins) between the two.
One JSON line per pair of arguments.

    python pytomography_simind_check.py DIR/acq.h00 DIR/object.npy [DIR2/acq.h00 DIR2/object.npy ...]
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch
from pytomography.io.SPECT import simind
from pytomography.projectors.SPECT import SPECTSystemMatrix


def centroids(p: np.ndarray) -> np.ndarray:
    """(views, 2): centroid along r and z (bins) of each view."""
    r = np.arange(p.shape[1])[None, :, None]
    z = np.arange(p.shape[2])[None, None, :]
    s = p.sum(axis=(1, 2))
    return np.stack([(p * r).sum(axis=(1, 2)) / s, (p * z).sum(axis=(1, 2)) / s], axis=1)


def check(header: str, obj_path: str) -> None:
    object_meta, proj_meta = simind.get_metadata(header)
    read = simind.get_projections(header).numpy()
    obj = torch.tensor(np.load(obj_path), dtype=torch.float32)
    h = SPECTSystemMatrix(obj2obj_transforms=[], proj2proj_transforms=[], object_meta=object_meta, proj_meta=proj_meta)
    own = h.forward(obj).numpy()
    d = centroids(read) - centroids(own)
    print(
        json.dumps(
            {
                "angles": [float(a) for a in proj_meta.angles],
                "radii_cm": [float(r) for r in proj_meta.radii],
                "dr_cm": [float(x) for x in object_meta.dr],
                "max_centroid_offset_bins": float(np.abs(d).max()),
                "shape": list(read.shape),
            }
        )
    )


if __name__ == "__main__":
    args = sys.argv[1:]
    for i in range(0, len(args) - 1, 2):
        check(args[i], args[i + 1])
