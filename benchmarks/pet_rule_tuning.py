"""Choosing the early-frame rule's similarity threshold (issue 23) on **tuning seeds**, not the study's.

For each tuning seed and count level, the dynamic brain phantom (64³ by default) is estimated frame by
frame (pa + refine, late-mean reference) with the similarity check off, and every frame's similarity
(after alignment) and error (mean displacement over the brain, mm) are recorded. The threshold is the
similarity below which the estimates are no longer within 1 mm; the study (workflows/pet_head_motion.yaml,
seed 2023) then reports on other seeds. Figures from this script are training figures.

    python benchmarks/pet_rule_tuning.py --size 64 tune-a tune-b
"""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings
from gcomreg.estimate.frames import FrameRule, estimate_frames, frame_counts
from gcomreg.motion import mean_displacement_mm
from gcomreg.simulate.acquisition import seed_from_text
from gcomreg.simulate.brain_phantom import simulate_brain_pet
from gcomreg.volume import grid_points_mm


def rows_for(size: int, seed: str, total: float) -> list[dict[str, object]]:
    s = simulate_brain_pet(
        size=size, seed=seed_from_text(f"{seed}-{total:g}"), motion_seed=seed_from_text(seed), total_counts=total
    )
    cnt = frame_counts(s.frames, s.times, half_life_s=s.half_life_s)
    res = estimate_frames(
        list(s.frames),
        times=s.times,
        counts=cnt,
        reference="late-mean",
        rule=FrameRule(min_similarity=None),
        estimation=EstimationSettings(method="pa", refine=True),
    )
    lab = s.labels.data
    pts = grid_points_mm(s.labels, (lab >= 6) & (lab <= 15))
    a = s.motions[res.reference_frame]
    return [
        {
            "seed": seed,
            "total_counts": total,
            "frame": f.index,
            "start_s": float(s.times.start_s[f.index]),
            "counts": float(cnt[f.index]),
            "similarity": f.similarity,
            "error_mm": mean_displacement_mm(f.motion, s.motions[f.index] @ a.inverse(), pts),
        }
        for f in res.frames
        if f.status == "estimated"
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("seeds", nargs="+")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--totals", default="3e8,3e7")
    ap.add_argument("--json", default=None, help="write the per-frame rows here")
    a = ap.parse_args()
    warnings.simplefilter("ignore", MethodWarning)
    rows = [r for seed in a.seeds for t in a.totals.split(",") for r in rows_for(a.size, seed, float(t))]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    sim = np.array([r["similarity"] for r in rows], float)
    err = np.array([r["error_mm"] for r in rows], float)
    print(f"{len(rows)} estimated frames, seeds {a.seeds}, {a.size}³ (training figures)")
    print("| similarity threshold | frames kept | kept within 1 mm | max error kept (mm) | rejected over 1 mm |")
    print("|---|---|---|---|---|")
    for th in (0.8, 0.85, 0.9, 0.93, 0.95):
        k = sim >= th
        print(
            f"| {th:g} | {int(k.sum())} | {np.mean(err[k] <= 1.0):.3f} | {err[k].max():.2f} | "
            f"{int((err[~k] > 1.0).sum())} of {int((~k).sum())} |"
        )


if __name__ == "__main__":
    main()
