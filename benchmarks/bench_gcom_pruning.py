"""Benchmark (issue 16): how often the pruned GCOM search picks another candidate than scoring all.

``estimate_gcom`` scores the 120 candidates (12 presmoothing sigmas × 10 triples of powers) on
sub-lattices of the reference grid first and keeps only the best (20 after the first round, 3
after later ones) for the full grid; ``exhaustive=True`` scores every candidate on the full
grid with the same code. Over many noisy pairs this section counts how often the two choose a
different (sigma, powers) candidate, and by how much the pruned choice's full-grid RMSD exceeds
the exhaustive best (the test suite requires within 1 %: tests/test_estimate_gcom.py).

Pairs (64³; below 64³ the default search has a single full-grid round, i.e. no pruning):
* an asymmetric sum of Gaussian blobs (tests/phantoms_for_tests.py), 3 mm voxels, Poisson noise
  at peak counts 20, 40, 100 and 400;
* the MCAT-like torso (gcomreg.phantoms.mcat), 6.25 mm voxels, blurred (FWHM 12 mm), Poisson noise
  at a mean of 10, 30 and 100 counts in the LV wall;
each moved by a seeded random rigid motion (rotations uniform in ±15° about each axis, translations
in ±10 mm), both images with their own noise. Two pruning schedules: the default at 64³ (sub-lattice
2×, then full) and the three rounds used at 128³ (4×, 2×, full; forced here through
``MIN_COARSE_VOXELS``).
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi
from timing import md_table

import gcomreg.estimate.gcom as gcom_mod
from gcomreg import phantoms
from gcomreg.errors import MethodWarning
from gcomreg.estimate.gcom import estimate_gcom, scoring_strides
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.volume import Volume, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

SHAPE = (64, 64, 64)
BLOB_PEAKS = (20.0, 40.0, 100.0, 400.0)
MCAT_LV_COUNTS = (10.0, 30.0, 100.0)
PAIRS_PER_LEVEL = {"blobs": 5, "mcat": 6}  # 20 blob pairs + 18 MCAT pairs
SEED = 16


def _motion(rng: np.random.Generator, center_mm: np.ndarray) -> RigidMotion:
    return RigidMotion.from_euler(tuple(rng.uniform(-15.0, 15.0, 3)), translation_mm=tuple(rng.uniform(-10.0, 10.0, 3)),
                                  center_mm=tuple(center_mm))


def _poisson(vol: Volume, scale: float, rng: np.random.Generator) -> Volume:
    return vol.with_data(rng.poisson(np.clip(vol.data, 0, None) * scale).astype(np.float32))


def pairs():
    """(object, noise label, reference, moving, true motion, object points mm)."""
    from phantoms_for_tests import blob_phantom

    rng = np.random.default_rng(SEED)
    ref0 = blob_phantom(SHAPE, voxel_mm=3.0)
    pts = grid_points_mm(ref0, ref0.data > 0.1 * ref0.data.max())
    for peak in BLOB_PEAKS:
        for _ in range(PAIRS_PER_LEVEL["blobs"]):
            m = _motion(rng, pts.mean(axis=0))
            mov0 = blob_phantom(SHAPE, voxel_mm=3.0, motion=m)
            yield ("blobs", f"peak {peak:g}", _poisson(ref0, peak / float(ref0.data.max()), rng),
                   _poisson(mov0, peak / float(ref0.data.max()), rng), m, pts)
    sigma_vox = 12.0 / 2.3548 / 6.25

    def torso(m: RigidMotion | None) -> tuple[Volume, float]:
        ph = phantoms.mcat(size=SHAPE[0], motion=m, supersample=2)
        blurred = ph.activity.with_data(ndi.gaussian_filter(ph.activity.data, sigma_vox))
        lv = ph.mask("lv_wall")
        return blurred, float(blurred.data[lv].mean())

    t_ref, lv_mean = torso(None)
    pts_t = grid_points_mm(t_ref, t_ref.data > 0.1 * t_ref.data.max())
    for counts in MCAT_LV_COUNTS:
        for _ in range(PAIRS_PER_LEVEL["mcat"]):
            m = _motion(rng, pts_t.mean(axis=0))
            t_mov, _ = torso(m)
            yield ("MCAT torso", f"LV wall {counts:g}", _poisson(t_ref, counts / lv_mean, rng),
                   _poisson(t_mov, counts / lv_mean, rng), m, pts_t)


def run() -> str:
    warnings.simplefilter("ignore", MethodWarning)
    default_min = gcom_mod.MIN_COARSE_VOXELS
    records = []
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    t_fast = {"default": 0.0, "three": 0.0}
    t_exh = 0.0
    for obj, level, ref, mov, truth, pts in pairs():
        t = time.perf_counter()
        exh = estimate_gcom(ref, mov, exhaustive=True)
        t_exh += time.perf_counter() - t
        rec = {"object": obj, "level": level}
        for name, min_vox in (("default", default_min), ("three", 4096)):
            gcom_mod.MIN_COARSE_VOXELS = min_vox
            try:
                t = time.perf_counter()
                fast = estimate_gcom(ref, mov)
                t_fast[name] += time.perf_counter() - t
                strides = scoring_strides(ref.shape)
            finally:
                gcom_mod.MIN_COARSE_VOXELS = default_min
            c = pts.mean(axis=0)
            e_fast = motion_error(fast.motion, truth, points_mm=pts, center_mm=c)
            e_exh = motion_error(exh.motion, truth, points_mm=pts, center_mm=c)
            rec[name] = {
                "strides": strides,
                "differs": (fast.sigma_vox, fast.powers) != (exh.sigma_vox, exh.powers),
                "gap_pct": 100.0 * (fast.rmsd / exh.rmsd - 1.0),
                "d_rot_deg": e_fast.rotation_error_deg - e_exh.rotation_error_deg,
                "d_disp_mm": e_fast.mean_displacement_error_mm - e_exh.mean_displacement_error_mm,
            }
        records.append(rec)
    elapsed = time.perf_counter() - t0
    n = len(records)
    rows = []
    for name, label in (("default", "default at 64³"), ("three", "three rounds, as at 128³")):
        rs = [r[name] for r in records]
        diff = [r for r in rs if r["differs"]]
        gaps = np.array([r["gap_pct"] for r in rs])
        dg = np.array([r["gap_pct"] for r in diff]) if diff else np.array([0.0])
        drot = np.array([abs(r["d_rot_deg"]) for r in diff]) if diff else np.array([0.0])
        ddisp = np.array([abs(r["d_disp_mm"]) for r in diff]) if diff else np.array([0.0])
        rows.append([
            label, " → ".join(f"{s}×" if s > 1 else "full" for s in rs[0]["strides"]),
            f"{len(diff)} / {n} ({100.0 * len(diff) / n:.0f} %)",
            f"{gaps.max():.3f}", f"{dg.mean():.3f}" if diff else "-",
            f"{int((gaps <= 1.0).sum())} / {n}",
            f"{drot.mean():.2f} (max {drot.max():.2f})" if diff else "-",
            f"{ddisp.mean():.2f} (max {ddisp.max():.2f})" if diff else "-",
        ])
    per_obj = []
    for obj in dict.fromkeys(r["object"] for r in records):
        for level in dict.fromkeys(r["level"] for r in records if r["object"] == obj):
            rs = [r for r in records if r["object"] == obj and r["level"] == level]
            per_obj.append([obj, level, len(rs), sum(r["default"]["differs"] for r in rs),
                            sum(r["three"]["differs"] for r in rs),
                            f"{max(r['three']['gap_pct'] for r in rs):.3f}"])
    header = ["pruning", "rounds", "pairs where the choice differs", "largest RMSD gap (%)",
              "mean gap where it differs (%)", "pairs within 1 %", "|Δ rotation error| where it differs (deg)",
              "|Δ mean displacement error| where it differs (mm)"]
    return f"""## GCOM search: pruning against scoring every candidate (issue 16)

`estimate_gcom` scores the 120 candidates (12 σ × 10 power triples) on sub-lattices first and
keeps the best 20, then 3, for the full grid; `exhaustive=True` scores all on the full grid with
the same scorer. {n} noisy 64³ pairs (below 64³ the default search has one full-grid round, no
pruning): {PAIRS_PER_LEVEL['blobs'] * len(BLOB_PEAKS)} of an asymmetric blob object (3 mm voxels,
Poisson noise at peak counts {', '.join(f'{p:g}' for p in BLOB_PEAKS)}) and
{PAIRS_PER_LEVEL['mcat'] * len(MCAT_LV_COUNTS)} of the MCAT torso (6.25 mm, FWHM 12 mm, mean
{', '.join(f'{c:g}' for c in MCAT_LV_COUNTS)} counts in the LV wall), each moved by a seeded random
motion (±15° per axis, ±10 mm), both images noisy. RMSD gap = pruned choice's full-grid RMSD over
the exhaustive best, minus 1; Δ errors are against the true motion (pruned minus exhaustive).

{md_table(header, rows)}

Per object and noise level (pairs where the choice differs, default / three rounds; largest gap
with three rounds):

{md_table(["object", "noise", "pairs", "differs (default)", "differs (three rounds)", "largest gap, three rounds (%)"],
          per_obj)}

Time: exhaustive {t_exh / n:.2f} s per pair, pruned {t_fast['default'] / n:.2f} s (default) and
{t_fast['three'] / n:.2f} s (three rounds); whole section {elapsed:.0f} s (1-minute load average
{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, on 2 cores: times above 2 are inflated).
"""


if __name__ == "__main__":
    print(run())
