"""Benchmark (issue 16): how often the pruned GCOM search picks another candidate than scoring all.

``estimate_gcom`` scores the 120 candidates (12 presmoothing sigmas × 10 triples of powers) on
sub-lattices of the reference grid first and keeps only the best (20 after the first round, 3
after later ones) for the full grid; ``exhaustive=True`` scores every candidate on the full
grid with the same code. Over many noisy pairs this section counts how often the two choose a
different (sigma, powers) candidate, and by how much the pruned choice's full-grid RMSD exceeds
the exhaustive best (the test suite requires within 1 %: tests/estimate/test_gcom.py).

Pairs (64³ and 128³; below 64³ the default search has a single full-grid round, i.e. no pruning):
* an asymmetric sum of Gaussian blobs (tests/helpers/phantoms.py), 3 mm voxels, Poisson noise
  at peak counts 20, 40, 100 and 400;
* the MCAT-like torso (gcomreg.simulate.phantoms.mcat), 6.25 mm voxels, blurred (FWHM 12 mm), Poisson noise
  at a mean of 10, 30 and 100 counts in the LV wall;
* at 128³ (3.125 mm voxels, the paper's grid) a few MCAT torso pairs, where the default schedule has
  three rounds (4× sub-lattice: 32³ voxels, 2×, full);
each moved by a seeded random rigid motion (rotations uniform in ±15° about each axis, translations
in ±10 mm), both images with their own noise. At 64³ two pruning schedules: the default (2×
sub-lattice, 32³ voxels, then full) and a harsher three-round one (4×, only 16³ voxels, then 2×,
full; forced through ``MIN_COARSE_VOXELS``).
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
from gcomreg.errors import MethodWarning
from gcomreg.estimate.gcom import estimate_gcom, scoring_strides
from gcomreg.geometry import fwhm_to_sigma
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.simulate import phantoms
from gcomreg.volume import Volume, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

SHAPE = (64, 64, 64)
BLOB_PEAKS = (20.0, 40.0, 100.0, 400.0)
MCAT_LV_COUNTS = (10.0, 30.0, 100.0)
PAIRS_PER_LEVEL = {"blobs": 5, "mcat": 6}  # 20 blob pairs + 18 MCAT pairs at 64³
LARGE_LV_COUNTS = (30.0, 100.0)  # MCAT at 128³
LARGE_PAIRS_PER_LEVEL = 2
SEED = 16


def _motion(rng: np.random.Generator, center_mm: np.ndarray) -> RigidMotion:
    return RigidMotion.from_euler(
        tuple(rng.uniform(-15.0, 15.0, 3)),
        translation_mm=tuple(rng.uniform(-10.0, 10.0, 3)),
        center_mm=tuple(center_mm),
    )


def _poisson(vol: Volume, scale: float, rng: np.random.Generator) -> Volume:
    return vol.with_data(rng.poisson(np.clip(vol.data, 0, None) * scale).astype(np.float32))


def _torso_pairs(rng: np.random.Generator, size: int, levels: tuple[float, ...], per_level: int):
    voxel = 400.0 / size
    sigma_vox = float(fwhm_to_sigma(12.0)) / voxel

    def torso(m: RigidMotion | None) -> tuple[Volume, float]:
        ph = phantoms.mcat(size=size, motion=m, supersample=2)
        blurred = ph.activity.with_data(ndi.gaussian_filter(ph.activity.data, sigma_vox))
        return blurred, float(blurred.data[ph.mask("lv_wall")].mean())

    t_ref, lv_mean = torso(None)
    pts_t = grid_points_mm(t_ref, t_ref.data > 0.1 * t_ref.data.max())
    for counts in levels:
        for _ in range(per_level):
            m = _motion(rng, pts_t.mean(axis=0))
            t_mov, _ = torso(m)
            yield (
                "MCAT torso" + (f" {size}³" if size != SHAPE[0] else ""),
                f"LV wall {counts:g}",
                _poisson(t_ref, counts / lv_mean, rng),
                _poisson(t_mov, counts / lv_mean, rng),
                m,
                pts_t,
            )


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
            yield (
                "blobs",
                f"peak {peak:g}",
                _poisson(ref0, peak / float(ref0.data.max()), rng),
                _poisson(mov0, peak / float(ref0.data.max()), rng),
                m,
                pts,
            )
    yield from _torso_pairs(rng, SHAPE[0], MCAT_LV_COUNTS, PAIRS_PER_LEVEL["mcat"])


def large_pairs():
    yield from _torso_pairs(np.random.default_rng(SEED + 1), 128, LARGE_LV_COUNTS, LARGE_PAIRS_PER_LEVEL)


def _compare(
    ref: Volume, mov: Volume, truth: RigidMotion, pts: np.ndarray, schedules: dict[str, int], times: dict[str, float]
) -> dict[str, dict]:
    """One pair: the exhaustive choice against the pruned one under each schedule
    (name → ``MIN_COARSE_VOXELS``)."""
    default_min = gcom_mod.MIN_COARSE_VOXELS
    t = time.perf_counter()
    exh = estimate_gcom(ref, mov, exhaustive=True)
    times["exhaustive"] = times.get("exhaustive", 0.0) + time.perf_counter() - t
    c = pts.mean(axis=0)
    e_exh = motion_error(exh.motion, truth, points_mm=pts, center_mm=c)
    out = {}
    for name, min_vox in schedules.items():
        gcom_mod.MIN_COARSE_VOXELS = min_vox
        try:
            t = time.perf_counter()
            fast = estimate_gcom(ref, mov)
            times[name] = times.get(name, 0.0) + time.perf_counter() - t
            strides = scoring_strides(ref.shape)
        finally:
            gcom_mod.MIN_COARSE_VOXELS = default_min
        e_fast = motion_error(fast.motion, truth, points_mm=pts, center_mm=c)
        out[name] = {
            "strides": strides,
            "differs": (fast.sigma_vox, fast.powers) != (exh.sigma_vox, exh.powers),
            "gap_pct": 100.0 * (fast.rmsd / exh.rmsd - 1.0),
            "d_rot_deg": e_fast.rotation_error_deg - e_exh.rotation_error_deg,
            "d_disp_mm": e_fast.mean_displacement_error_mm - e_exh.mean_displacement_error_mm,
        }
    return out


def _summary_row(label: str, rs: list[dict], size: int) -> list[str]:
    n = len(rs)
    diff = [r for r in rs if r["differs"]]
    gaps = np.array([r["gap_pct"] for r in rs])
    rounds = " → ".join(f"{st}× ({size // st}³)" if st > 1 else "full" for st in rs[0]["strides"])
    drot = np.array([abs(r["d_rot_deg"]) for r in diff]) if diff else np.zeros(1)
    ddisp = np.array([abs(r["d_disp_mm"]) for r in diff]) if diff else np.zeros(1)
    return [
        label,
        rounds,
        f"{len(diff)} / {n} ({100.0 * len(diff) / n:.0f} %)",
        f"{gaps.max():.3f}",
        f"{np.mean([r['gap_pct'] for r in diff]):.3f}" if diff else "-",
        f"{int((gaps <= 1.0).sum())} / {n}",
        f"{drot.mean():.2f} (max {drot.max():.2f})" if diff else "-",
        f"{ddisp.mean():.2f} (max {ddisp.max():.2f})" if diff else "-",
    ]


def run() -> str:
    warnings.simplefilter("ignore", MethodWarning)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    sched64 = {"default": gcom_mod.MIN_COARSE_VOXELS, "harsh": 4096}
    t64: dict[str, float] = {}
    t128: dict[str, float] = {}
    rec64 = [
        {"object": obj, "level": level, **_compare(ref, mov, m, pts, sched64, t64)}
        for obj, level, ref, mov, m, pts in pairs()
    ]
    rec128 = [
        {"object": obj, "level": level, **_compare(ref, mov, m, pts, {"default": gcom_mod.MIN_COARSE_VOXELS}, t128)}
        for obj, level, ref, mov, m, pts in large_pairs()
    ]
    elapsed = time.perf_counter() - t0
    n64, n128 = len(rec64), len(rec128)
    rows = [
        _summary_row("64³, default", [r["default"] for r in rec64], 64),
        _summary_row("64³, harsher (forced first round on 16³)", [r["harsh"] for r in rec64], 64),
        _summary_row("128³ MCAT, default", [r["default"] for r in rec128], 128),
    ]
    per_obj = []
    for recs, has_harsh in ((rec64, True), (rec128, False)):
        for obj in dict.fromkeys(r["object"] for r in recs):
            for level in dict.fromkeys(r["level"] for r in recs if r["object"] == obj):
                rs = [r for r in recs if r["object"] == obj and r["level"] == level]
                per_obj.append(
                    [
                        obj,
                        level,
                        len(rs),
                        sum(r["default"]["differs"] for r in rs),
                        f"{max(r['default']['gap_pct'] for r in rs):.3f}",
                        sum(r["harsh"]["differs"] for r in rs) if has_harsh else "-",
                        f"{max(r['harsh']['gap_pct'] for r in rs):.3f}" if has_harsh else "-",
                    ]
                )
    header = [
        "pairs, schedule",
        "rounds (voxels scored in the first)",
        "pairs where the choice differs",
        "largest RMSD gap (%)",
        "mean gap where it differs (%)",
        "pairs within 1 %",
        "|Δ rotation error| where it differs (deg)",
        "|Δ mean displacement error| where it differs (mm)",
    ]
    return f"""## GCOM search: pruning against scoring every candidate (issue 16)

`estimate_gcom` scores the 120 candidates (12 σ × 10 power triples) on sub-lattices first and
keeps the best 20, then 3, for the full grid; `exhaustive=True` scores all on the full grid with
the same scorer. {n64} noisy 64³ pairs (below 64³ the default search has one full-grid round, no
pruning): {PAIRS_PER_LEVEL["blobs"] * len(BLOB_PEAKS)} of an asymmetric blob object (3 mm voxels,
Poisson noise at peak counts {", ".join(f"{p:g}" for p in BLOB_PEAKS)}) and
{PAIRS_PER_LEVEL["mcat"] * len(MCAT_LV_COUNTS)} of the MCAT torso (6.25 mm, blurred to FWHM 12 mm,
mean {", ".join(f"{c:g}" for c in MCAT_LV_COUNTS)} counts in the LV wall); {n128} MCAT pairs at 128³
(3.125 mm, FWHM 12 mm, {", ".join(f"{c:g}" for c in LARGE_LV_COUNTS)} counts in the LV wall). Each
pair is moved by a seeded random motion (±15° per axis, ±10 mm), both images noisy. At 64³ a
harsher schedule is also run: the first round forced onto the 4× sub-lattice (16³ = 4096 voxels,
against 32³ in the default first round at both sizes). RMSD gap = the pruned choice's full-grid
RMSD over the exhaustive best, minus 1; Δ errors are against the true motion (pruned minus
exhaustive).

{md_table(header, rows)}

Per object and noise level (pairs where the choice differs; largest RMSD gap, %):

{
        md_table(
            [
                "object",
                "noise",
                "pairs",
                "differs (default)",
                "largest gap (default)",
                "differs (harsher)",
                "largest gap (harsher)",
            ],
            per_obj,
        )
    }

Time per pair: 64³ exhaustive {t64["exhaustive"] / n64:.2f} s, pruned {t64["default"] / n64:.2f} s
(default), {t64["harsh"] / n64:.2f} s (harsher); 128³ exhaustive {t128["exhaustive"] / max(n128, 1):.1f} s,
pruned {t128["default"] / max(n128, 1):.2f} s. Whole section {elapsed:.0f} s (1-minute load average
{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, on 2 cores: above 2 the times are inflated).
"""


if __name__ == "__main__":
    print(run())
