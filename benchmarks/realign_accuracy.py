"""Accuracy of one μ-map for two poses, with and without `gcomreg realign` (issue 13).

The MCAT pair of workflows/mcat_noise.yaml (phantom configurations 1 and 2, the paper's
15° about y plus a translation; one head, 60 views over 180° from 225°, 1M counts in the
heart, Poisson noise), reconstructed with OSEM (AC + RR, ``--iterations`` x 10 subsets), for
several noise seeds. For each seed and method (GCOM, principal axes, GCOM + refine):

* ``own``: each pose reconstructed with its own μ-map (the paper's idealisation);
* ``reference``: the moved pose reconstructed with the reference pose's μ-map (one CT, no
  realignment; this is round 1 of realign from the identity);
* ``moved by the true motion``: the reference μ-map moved by the exact motion (trilinear,
  as realign moves it): what the resampling of the μ-map alone costs;
* ``nac``: both poses reconstructed without attenuation correction (the ``nac`` start);
* ``realigned``: :func:`gcomreg.estimate.realign.realign` from the identity and from the NAC estimate.

Errors against the phantom's exact motion: rotation angle (deg) and mean displacement over
the configuration-1 activity's voxels (mm). Not part of ``make bench`` (no ``bench_`` prefix):

    python benchmarks/realign_accuracy.py --size 64 --seeds 5 --out realign_accuracy.md
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.realign import realign
from gcomreg.io.images import read_projection_file, read_volume
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.recon.osem import OsemSettings, reconstruct
from gcomreg.volume import Volume, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # cli_helpers

METHODS = {"gcom": ("gcom", False), "pa": ("pa", False), "gcom+refine": ("gcom", True)}


def make_pair(d: Path, *, size: int, seed: int, counts: str = "1M") -> None:
    from cli_helpers import mcat_pair

    mcat_pair(d, size=size, seed=f"{seed}-config{{c}}", out=f"s{seed}_config{{c}}.nii.gz", counts=counts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--methods", default="gcom,pa,gcom+refine")
    ap.add_argument("--starts", default="identity,nac")
    args = ap.parse_args()
    warnings.simplefilter("ignore", MethodWarning)
    methods = args.methods.split(",")
    starts = args.starts.split(",")
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for seed in range(1, args.seeds + 1):
            make_pair(d, size=args.size, seed=seed)
            truth = read_motion_file(d / "config2" / "motion.json").motions()[0]
            obj = read_volume(d / "config1" / "activity.nii.gz")
            pts = grid_points_mm(obj, obj.data > 0)
            center = pts.mean(axis=0)
            mu1 = read_volume(d / "config1" / "mu.nii.gz").data
            mu2 = read_volume(d / "config2" / "mu.nii.gz").data
            p1 = read_projection_file(d / f"s{seed}_config1.nii.gz")
            p2 = read_projection_file(d / f"s{seed}_config2.nii.gz")
            kw = {"osem": OsemSettings(iterations=args.iterations, subsets=10)}

            def v(rec):  # type: ignore[no-untyped-def]
                return Volume(rec.image, rec.affine)

            r1 = v(reconstruct(p1, mu_map_cm=mu1, **kw))
            r2own = v(reconstruct(p2, mu_map_cm=mu2, **kw))
            r2ref = v(reconstruct(p2, mu_map_cm=mu1, **kw))
            r2tm = v(reconstruct(p2, mu_map_cm=mu1, mu_motion=truth, **kw))
            n1 = v(reconstruct(p1, mu_map_cm=None, **kw))
            n2 = v(reconstruct(p2, mu_map_cm=None, **kw))

            def err(m, truth=truth, pts=pts, center=center):  # type: ignore[no-untyped-def]
                e = motion_error(m, truth, points_mm=pts, center_mm=center)
                return e.rotation_error_deg, e.mean_displacement_error_mm

            for name in methods:
                method, refine = METHODS[name]
                for case, (a, b) in {
                    "own": (r1, r2own),
                    "reference": (r1, r2ref),
                    "nac": (n1, n2),
                    "moved by the true motion": (r1, r2tm),
                }.items():
                    e = estimate_motion(a, b, estimation=EstimationSettings(method=method, refine=refine))
                    deg, mm = err(e.motion)
                    rows.append({"seed": seed, "method": name, "case": case, "deg": deg, "mm": mm})
                for start in starts:
                    t0 = time.perf_counter()
                    res = realign(
                        p1,
                        [p2],
                        mu_map_cm=mu1,
                        start=start,
                        rounds=args.rounds,
                        **kw,
                        estimation=EstimationSettings(method=method, refine=refine),
                    )
                    deg, mm = err(res.motions[0])
                    per_round = [err(rr.motions[0]) for rr in res.rounds]
                    rows.append(
                        {
                            "seed": seed,
                            "method": name,
                            "case": f"realigned ({start})",
                            "deg": deg,
                            "mm": mm,
                            "rounds": res.n_rounds,
                            "converged": res.converged,
                            "per_round": per_round,
                            "seconds": time.perf_counter() - t0,
                        }
                    )
                    print(
                        f"seed {seed} {name:12s} {start:8s}: rounds {res.n_rounds} conv {res.converged} "
                        + " ".join(f"r{i}:{a:.2f}°/{b:.2f}mm" for i, (a, b) in enumerate(per_round)),
                        file=sys.stderr,
                        flush=True,
                    )
                own = next(r for r in rows if r["seed"] == seed and r["method"] == name and r["case"] == "own")
                ref = next(r for r in rows if r["seed"] == seed and r["method"] == name and r["case"] == "reference")
                print(
                    f"seed {seed} {name:12s} own {own['deg']:.2f}°/{own['mm']:.2f}mm  "
                    f"reference {ref['deg']:.2f}°/{ref['mm']:.2f}mm",
                    file=sys.stderr,
                    flush=True,
                )
    text = table(rows, args)
    print(text)
    if args.out:
        args.out.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def _stat(x: list[float]) -> str:
    a = np.asarray(x, float)
    sd = a.std(ddof=1) if len(a) > 1 else 0.0
    return f"{a.mean():.2f} ± {sd:.2f} ({a.min():.2f}–{a.max():.2f})"


def table(rows: list[dict], args: argparse.Namespace) -> str:
    lines = [
        f"MCAT pair {args.size}³, 1M counts in the heart, OSEM {args.iterations} it x 10 subsets, "
        f"{args.seeds} seeds; mean ± SD (range)",
        "",
        "| method | μ-map | rotation error (deg) | mean displacement error (mm) | rounds |",
        "|---|---|---|---|---|",
    ]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    for m in dict.fromkeys(r["method"] for r in rows):
        for c in cases:
            sel = [r for r in rows if r["method"] == m and r["case"] == c]
            if not sel:
                continue
            rnd = ""
            if "rounds" in sel[0]:
                rr = [r["rounds"] for r in sel]
                conv = sum(bool(r["converged"]) for r in sel)
                rnd = f"{np.mean(rr):.1f} ({min(rr)}–{max(rr)}), {conv}/{len(sel)} converged"
            lines.append(f"| {m} | {c} | {_stat([r['deg'] for r in sel])} | {_stat([r['mm'] for r in sel])} | {rnd} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
