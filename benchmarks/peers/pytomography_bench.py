"""Runs in the peers environment (.venv-peers: PyTomography + the CPU build of torch), called by
benchmarks/bench_peers.py with one ``.npz`` of inputs already in PyTomography's axes:

    python pytomography_bench.py IN.npz OUT_PREFIX

IN.npz: ``activity`` and ``mu_cm`` (Lx, Ly, Lz; axes L, P, S; μ in cm⁻¹), ``angles_deg``,
``radii_cm`` (axis to collimator face), ``dx_cm``, ``psf_a``/``psf_b`` (σ(d) = a·d + b, cm, d =
distance from the collimator face), ``projections`` (views, r, z: the data OSEM fits),
``n_subsets``, ``n_iters``, ``threads``. Writes OUT_PREFIX.json (versions, timings) and
OUT_PREFIX_forward.npy (PyTomography's noise-free projections of ``activity``).
"""

from __future__ import annotations

import itertools
import json
import sys
import time

import numpy as np
import pytomography
import torch
from pytomography.algorithms import OSEM
from pytomography.callbacks import Callback
from pytomography.likelihoods import PoissonLogLikelihood
from pytomography.metadata.SPECT import SPECTObjectMeta, SPECTProjMeta, SPECTPSFMeta
from pytomography.projectors.SPECT import SPECTSystemMatrix
from pytomography.transforms.SPECT import SPECTAttenuationTransform, SPECTPSFTransform


class IterationClock(Callback):
    """Wall-clock time at the end of every full iteration (after its last subset)."""

    def __init__(self, n_subsets: int) -> None:
        self.n_subsets = n_subsets
        self.stamps: list[float] = []

    def run(self, object: torch.Tensor, n_iter: int, n_subset: int) -> torch.Tensor:
        if n_subset == self.n_subsets - 1:
            self.stamps.append(time.perf_counter())
        return object

    def finalize(self, object: torch.Tensor) -> None:
        pass


def main() -> None:
    d = np.load(sys.argv[1])
    out = sys.argv[2]
    torch.set_num_threads(int(d["threads"]))
    act = torch.tensor(d["activity"], dtype=torch.float32)
    mu = torch.tensor(d["mu_cm"], dtype=torch.float32)
    n = act.shape
    dx = float(d["dx_cm"])
    object_meta = SPECTObjectMeta((dx, dx, dx), tuple(int(s) for s in n))
    proj_meta = SPECTProjMeta(
        (int(n[0]), int(n[2])),
        (dx, dx),
        np.asarray(d["angles_deg"], dtype=np.float32),
        np.asarray(d["radii_cm"], dtype=np.float32),
    )
    psf = SPECTPSFMeta((float(d["psf_a"]), float(d["psf_b"])), sigma_fit=lambda r, a, b: a * r + b, min_sigmas=4)
    t0 = time.perf_counter()
    system = SPECTSystemMatrix(
        obj2obj_transforms=[SPECTAttenuationTransform(attenuation_map=mu), SPECTPSFTransform(psf)],
        proj2proj_transforms=[],
        object_meta=object_meta,
        proj_meta=proj_meta,
    )
    setup = time.perf_counter() - t0
    forward = system.forward(act)
    t0 = time.perf_counter()
    forward = system.forward(act)
    t_fwd = time.perf_counter() - t0
    np.save(out + "_forward.npy", forward.numpy().astype(np.float32))
    y = torch.tensor(d["projections"], dtype=torch.float32)
    n_subsets, n_iters = int(d["n_subsets"]), int(d["n_iters"])
    clock = IterationClock(n_subsets)
    algorithm = OSEM(PoissonLogLikelihood(system, y))
    t0 = time.perf_counter()
    algorithm(n_iters=n_iters, n_subsets=n_subsets, callback=clock)
    stamps = [t0, *clock.stamps]
    per_iter = [b - a for a, b in itertools.pairwise(stamps)]
    with open(out + ".json", "w", encoding="utf-8") as f:
        json.dump(
            {
                "pytomography": pytomography.__version__ if hasattr(pytomography, "__version__") else "?",
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "setup_s": setup,
                "forward_s": t_fwd,
                "osem_iteration_s": per_iter,
            },
            f,
        )


if __name__ == "__main__":
    main()
