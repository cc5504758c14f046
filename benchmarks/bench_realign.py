"""Benchmark for ``gcomreg realign`` (issue 13): time per round and in total, 64³ and 128³.

The pair: the MCAT phantom in configurations 1 and 2 (workflows/mcat_noise.yaml: one head,
60 views over 180° from 225°, 1M counts in the heart, Poisson noise, seed fixed), made with
``gcomreg simulate`` in a temporary folder. ``realign`` runs with its defaults (start ``nac``,
at most 4 rounds, tolerances 0.05° / 0.05 mm) and GCOM + refine, OSEM 6 iterations x 10
subsets (the CLI's defaults). One run per size; the section also times one reconstruction and
one estimate of the same pair, the two pieces every round is made of.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

from timing import md_table

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.realign import RealignRound, realign
from gcomreg.io.images import read_projection_file, read_volume
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.recon.osem import OsemSettings, reconstruct
from gcomreg.volume import Volume, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # cli_helpers

ITERATIONS, SUBSETS = 6, 10


def _pair(d: Path, size: int) -> None:
    from cli_helpers import mcat_pair

    mcat_pair(d, size=size, seed="bench-{c}")


def bench(size: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _pair(d, size)
        p1, p2 = read_projection_file(d / "p1.nii.gz"), read_projection_file(d / "p2.nii.gz")
        mu = read_volume(d / "config1" / "mu.nii.gz").data
        truth = read_motion_file(d / "config2" / "motion.json").motions()[0]
        obj = read_volume(d / "config1" / "activity.nii.gz")
        pts = grid_points_mm(obj, obj.data > 0)
        t0 = time.perf_counter()
        rec = reconstruct(p2, mu_map_cm=mu, osem=OsemSettings(iterations=ITERATIONS, subsets=SUBSETS))
        t_recon = time.perf_counter() - t0
        ref = reconstruct(p1, mu_map_cm=mu, osem=OsemSettings(iterations=ITERATIONS, subsets=SUBSETS))
        t0 = time.perf_counter()
        estimate_motion(
            Volume(ref.image, ref.affine), Volume(rec.image, rec.affine), estimation=EstimationSettings(refine=True)
        )
        t_est = time.perf_counter() - t0
        rounds: list[RealignRound] = []
        t0 = time.perf_counter()
        res = realign(
            p1,
            [p2],
            mu_map_cm=mu,
            on_round=rounds.append,
            osem=OsemSettings(iterations=ITERATIONS, subsets=SUBSETS),
            estimation=EstimationSettings(refine=True),
        )
        total = time.perf_counter() - t0
        err = motion_error(res.motions[0], truth, points_mm=pts, center_mm=pts.mean(axis=0))
    per_round = [r.seconds for r in rounds[1:]]
    return {
        "size": size,
        "start": rounds[0].seconds,
        "rounds": per_round,
        "total": total,
        "converged": res.converged,
        "recon": t_recon,
        "estimate": t_est,
        "deg": err.rotation_error_deg,
        "mm": err.mean_displacement_error_mm,
    }


def run() -> str:
    warnings.simplefilter("ignore", MethodWarning)
    load = os.getloadavg()
    results = [bench(64), bench(128)]
    rows = []
    for r in results:
        rr = r["rounds"]
        rows.append(
            [
                f"{r['size']}³ / 60 views",
                r["start"],
                " / ".join(f"{t:.3g}" for t in rr),
                f"{len(rr)} ({'settled' if r['converged'] else 'not settled'})",
                r["total"],
                r["recon"],
                r["estimate"],
                f"{r['deg']:.2f}° / {r['mm']:.2f} mm",
            ]
        )
    table = md_table(
        [
            "pair",
            "start: NAC recon x2 + estimate (s)",
            "each round (s)",
            "rounds",
            "total (s)",
            "one reconstruction (s)",
            "one estimate (s)",
            "error vs truth",
        ],
        rows,
    )
    return f"""## Realign (one μ-map): time per round

`gcomreg realign` on the MCAT pair (configurations 1 and 2, 60 views over 180°, 1M counts in the
heart), GCOM + refine, OSEM {ITERATIONS} iterations x {SUBSETS} subsets, the defaults otherwise (start
from the non-attenuation-corrected estimate, at most 4 rounds, 0.05° / 0.05 mm). A round
reconstructs the moving acquisition with the μ-map moved by its current motion and estimates
its motion against the reference reconstruction (made once, in round 1); the start reconstructs
both acquisitions without attenuation correction and estimates once. One run per size
(`benchmarks/bench_realign.py`); load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}
(1 / 5 / 15 min): with a load average well above the 2 cores every time here is inflated (compare
the columns with each other — a round is about one reconstruction plus one estimate — not with
the other sections).

{table}
"""


if __name__ == "__main__":
    print(run())
