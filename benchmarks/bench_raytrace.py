"""The independent forward model (gcomreg.simulate.raytrace): speed, and agreement with the reconstruction's.

Times the ray-driven projector (Joseph sampling of a K-times finer image, attenuation along each
ray, incremental depth-dependent collimator blur, binned to the detector) on the MCAT phantom
with the paper's orbit (60 views over 180° from 225°, radius 250 mm, 400 mm field of view), at
64³ with K = 1 and 2 and at 128³ with K = 2 (a 256³ evaluation), against the rotation-based
gcomreg.system.projector.SpectProjector on the coarse grid in the same run. Agreement: relative L2
difference of the noise-free projections from the SpectProjector's of the phantom evaluated on
the coarse grid — with the same image (K = 1), the coarse image replicated K times (the two
projectors' discretisations alone) and the phantom evaluated on the fine grid (what
``--grid-oversample K`` simulates). Also times the whole noise-free motion-present MCAT acquisition
at 64³ (two states, both evaluated, heart and rest projected), as ``gcomreg simulate
acquisition mcat --grid-oversample K`` runs it. Load averages are recorded before and after, because
timings on a shared machine are inflated by other work.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from timing import md_table, median_time

from gcomreg._helpers import default_threads
from gcomreg.simulate.acquisition import acquisition_geometry, simulate_phantom_acquisition
from gcomreg.simulate.phantoms import PAPER_ORBITS, make_phantom, paper_states
from gcomreg.simulate.raytrace import RayProjector, replicate
from gcomreg.system.projector import SpectProjector

FOV_MM = 400.0
RADIUS_MM = 250.0
SUPERSAMPLE = 3


def _geometry(n: int):  # type: ignore[no-untyped-def]
    o = PAPER_ORBITS["mcat"]
    return acquisition_geometry(
        n_u=n,
        n_v=n,
        bin_mm=FOV_MM / n,
        n_views=int(o["n_views"]),
        arc_deg=float(o["arc_deg"]),
        start_deg=float(o["start_deg"]),
        radius_mm=RADIUS_MM,
    )


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a.astype(np.float64) - b) / np.linalg.norm(b.astype(np.float64)))


def bench_case(n: int, k: int, repeat: int) -> dict[str, float]:
    g = _geometry(n)
    coarse = make_phantom("mcat", size=n, supersample=SUPERSAMPLE)
    ref_proj = SpectProjector(g, mu_map_cm=coarse.mu_map_cm.data)
    ref_proj.precompute()
    ref = ref_proj.forward(coarse.activity.data)
    t_ref, _, _ = median_time(lambda: ref_proj.forward(coarse.activity.data), repeat=repeat, warmup=0)
    t0 = time.perf_counter()
    fine = coarse if k == 1 else make_phantom("mcat", size=n * k, voxel_mm=FOV_MM / n / k, supersample=SUPERSAMPLE)
    t_eval = time.perf_counter() - t0
    rp = RayProjector(g, oversample=k, mu_map_cm=fine.mu_map_cm.data)
    out: dict[str, float] = {}
    res: list[np.ndarray] = []

    def fwd() -> None:
        res.append(rp.forward(fine.activity.data))

    t, lo, hi = median_time(fwd, repeat=repeat, warmup=0)
    heart = fine.activity_of(organs=("heart",)).data
    rest = fine.activity.data - heart
    t_two, _, _ = median_time(lambda: rp.forward_many([heart, rest]), repeat=max(1, repeat - 1), warmup=0)
    out.update(fwd=t, lo=lo, hi=hi, two=t_two, ref=t_ref, eval=t_eval, rel_fine=_rel(res[-1], ref))
    if k > 1:
        rep = RayProjector(g, oversample=k, mu_map_cm=replicate(coarse.mu_map_cm.data, k))
        out["rel_repl"] = _rel(rep.forward(replicate(coarse.activity.data, k)), ref)
    return out


def bench_acquisition(n: int, k: int) -> float:
    g = _geometry(n)
    if k == 1:
        base: Any = SpectProjector(g)
    else:
        base = RayProjector(g, oversample=k)
    t0 = time.perf_counter()
    simulate_phantom_acquisition(
        "mcat",
        list(paper_states("mcat")),
        g,
        projector_for=lambda mu: base.with_mu_map(mu.data),
        supersample=SUPERSAMPLE,
        counts_heart=1e6,
        noise=False,
        oversample=k,
    )
    return time.perf_counter() - t0


def _load() -> str:
    try:
        return ", ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - not available
        return "n/a"


def run() -> str:
    load_before = _load()
    threads = default_threads()
    cases = [(64, 1, 3), (64, 2, 3), (128, 2, 1)]
    results = {(n, k): bench_case(n, k, r) for n, k, r in cases}
    acq = {k: bench_acquisition(64, k) for k in (1, 2)}
    load_after = _load()
    rows = []
    for n, k, _ in cases:
        r = results[(n, k)]
        rows.append(
            [
                f"{n}³, K = {k} ({n * k}³ image)",
                f"{r['fwd']:.3g} ({r['lo']:.3g}–{r['hi']:.3g})",
                f"{r['two']:.3g}",
                f"{r['ref']:.3g}",
                f"{r['eval']:.3g}" if k > 1 else "",
                f"{100 * r['rel_fine']:.2f} %",
                f"{100 * r['rel_repl']:.2f} %" if "rel_repl" in r else "",
            ]
        )
    table = md_table(
        [
            "grid",
            "ray forward (s, median (range))",
            "ray, heart + rest (s)",
            "SpectProjector forward (s)",
            "fine phantom evaluation (s)",
            "rel. L2 vs SpectProjector: phantom on the fine grid",
            "… coarse image replicated",
        ],
        rows,
    )
    return f"""## Independent forward model (ray-driven, oversampled)

gcomreg.simulate.raytrace.RayProjector (`simulate project|acquisition --grid-oversample K`): the MCAT phantom
evaluated on a K-times finer grid (supersample {SUPERSAMPLE} per fine voxel), Joseph sampling
with one ray per fine bin, attenuation integrated along each ray, the collimator's Gaussian
(FWHM 4.0 mm + 0.035·d) applied per depth slab incrementally, binned to the detector. 60 views
over 180° from 225°, radius {RADIUS_MM:g} mm, {FOV_MM:g} mm field of view; float32, {threads}
threads over views. Forward times are the median of 3 runs (1 at 128³) for the whole activity;
"heart + rest" is one `forward_many` call (what a simulation with `--counts-heart` costs per
motion state); the SpectProjector column is the reconstruction projector's forward on the coarse
grid (attenuation factors precomputed). The relative L2 differences are noise-free projections
against the SpectProjector's of the phantom evaluated on the coarse grid (same supersampling):
with K = 1 both project the same image; "replicated" projects the coarse image replicated on the
fine grid, isolating the two discretisations of one model.

{table}

Whole noise-free motion-present MCAT acquisition at 64³ (both states evaluated and projected,
heart and rest apart, as `gcomreg simulate acquisition mcat` does): {acq[1]:.3g} s with the
reconstruction's projector (K = 1), {acq[2]:.3g} s with `--grid-oversample 2` (128³ evaluation).

Load average (1, 5, 15 min) before the section: {load_before}; after: {load_after}. On this
shared 2-core machine, loads above 2 inflate the timings.
"""


if __name__ == "__main__":
    print(run())
