"""Benchmark for dynamic PET (issue 23): time per frame and for a 30-frame series, gcomreg and elastix.

The series: the dynamic brain phantom (gcomreg.simulate.brain_phantom), 30 frames of 10 s to 5 min, head drift
and jumps, 3·10⁸ counts over the scan, at 64³ (4 mm) and 128³ (2 mm). gcomreg: ``estimate_frames``
against the late-mean reference, with the early-frame rule, on 2 threads (one frame per thread);
per-frame time is the series time over the frames estimated. elastix: the same frames registered one
by one to gcomreg's reference image (rigid Euler, normalised correlation, 3 resolutions, ``-threads
2``), including writing each frame to NIfTI. Accuracy: mean displacement error (mm) over the brain's
voxels, median over the frames of ≥ 4·10⁵ counts. Goal of issue 23: 30 frames at 128³ in ≤ 60 s.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from timing import md_table

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings
from gcomreg.estimate.frames import estimate_frames, frame_counts
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import mean_displacement_mm
from gcomreg.simulate.brain_phantom import simulate_brain_pet
from gcomreg.volume import grid_points_mm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

METHODS = (("pa + refine", "pa", True), ("gcom", "gcom", False), ("gcom + refine", "gcom", True))


def _errors(sim, res) -> float:  # type: ignore[no-untyped-def]
    lab = sim.labels.data
    pts = grid_points_mm(sim.labels, (lab >= 6) & (lab <= 15))
    a = sim.motions[res.reference_frame]
    e = [
        mean_displacement_mm(f.motion, sim.motions[f.index] @ a.inverse(), pts)
        for f in res.frames
        if sim.counts[f.index] >= 4e5
    ]
    return float(np.median(e))


def run() -> str:
    from gcomreg.studies.pet_head_motion import ELASTIX_PARAMS, _elastix_motion

    warnings.simplefilter("ignore", MethodWarning)
    rows = []
    for size in (64, 128):
        sim = simulate_brain_pet(size=size, seed=7, total_counts=3e8)
        counts = frame_counts(sim.frames, sim.times, half_life_s=sim.half_life_s)
        ref = None
        for name, method, refine in METHODS:
            t0 = time.perf_counter()
            res = estimate_frames(
                list(sim.frames),
                times=sim.times,
                counts=counts,
                reference="late-mean",
                threads=2,
                estimation=EstimationSettings(method=method, refine=refine),
            )
            t = time.perf_counter() - t0
            n_est = sum(f.estimate is not None for f in res.frames) + len(res.late_frames) - 1
            rows.append(
                [f"{size}³", f"gcomreg {name}", f"{t:.1f}", f"{t / max(n_est, 1):.2f}", f"{_errors(sim, res):.2f}"]
            )
            if ref is None:
                ref = res
        exe = shutil.which("elastix")
        if exe is None or ref is None:
            rows.append([f"{size}³", "elastix (not installed)", "-", "-", "-"])
            continue
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            (d / "p.txt").write_text(ELASTIX_PARAMS.format(iterations=250))
            write_nifti(d / "ref.nii.gz", ref.reference)
            t0 = time.perf_counter()
            motions = []
            done = 0
            for k, v in enumerate(sim.frames):
                if not np.any(v.data > 0):
                    motions.append(None)
                    continue
                write_nifti(d / "f.nii.gz", v)
                (d / f"o{k}").mkdir()
                cmd = [exe, "-f", str(d / "ref.nii.gz"), "-m", str(d / "f.nii.gz"), "-p", str(d / "p.txt")]
                subprocess.run([*cmd, "-out", str(d / f"o{k}"), "-threads", "2"], check=True, capture_output=True)
                motions.append(_elastix_motion(d / f"o{k}" / "TransformParameters.0.txt"))
                done += 1
            t = time.perf_counter() - t0
        lab = sim.labels.data
        pts = grid_points_mm(sim.labels, (lab >= 6) & (lab <= 15))
        a = sim.motions[ref.reference_frame]
        e = [
            mean_displacement_mm(m, sim.motions[k] @ a.inverse(), pts)
            for k, m in enumerate(motions)
            if m is not None and sim.counts[k] >= 4e5
        ]
        rows.append(
            [
                f"{size}³",
                "elastix 5 rigid (every non-empty frame)",
                f"{t:.1f}",
                f"{t / done:.2f}",
                f"{np.median(e):.2f}",
            ]
        )
    return "\n".join(
        [
            "## Dynamic PET: time per frame and for 30 frames (issue 23)",
            "",
            "The dynamic brain phantom (30 frames, 10 s to 5 min, head drift and jumps, 3·10⁸ counts; image domain),",
            "late-mean reference with the early-frame rule; gcomreg on 2 threads across frames, elastix frame by",
            "frame on the same frames against gcomreg's reference image. Goal: 30 frames at 128³ in ≤ 60 s on 2 cores.",
            "Per-frame time: the series time over the estimates made (the frames and the late-mean's first pass).",
            "",
            md_table(
                ["grid", "method", "30 frames (s)", "s per estimate", "median error (mm), frames ≥ 4·10⁵ counts"], rows
            ),
        ]
    )


if __name__ == "__main__":
    print(run())
