"""Paired before/after timing of gcomreg's hot paths in two checkouts (e.g. before and after a refactor).

Each round runs one child process per checkout, in alternating order (ABBA…), each with that
checkout's own ``.venv`` and its own ``benchmarks/`` modules, and times:

* projector forward and back at 64³ (60 views over 180°, attenuation + collimator PSF; median of 5)
  and at 128³ / 60 views (median of 3), and the 128³ projector's set-up (its first build in the
  child process);
* an OSEM iteration at 64³ / 10 subsets (median of 5 iterations) and at 128³ / 10 subsets
  (median of 2), and recon-mc with two states at 64³ (one moved, both moved; median of 4);
* the MCAT phantom evaluated at 64³ (median of 3);
* the GCOM search and ``estimate_motion(method="gcom", refine=True)`` on bench_estimate's 128³
  pair (median of 3 each, after one untimed call).

On a shared 2-core machine single timings drift by tens of percent from one minute to the next,
so the comparison is per round (``head / base`` in the same round) and the table says in how
many rounds the head was faster. Not part of ``make bench`` (no ``bench_`` prefix)::

    python benchmarks/paired_trees.py --base ../gcomreg-old --head . --rounds 4
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, statistics, sys, time, warnings
sys.path.insert(0, sys.argv[1] + "/benchmarks")
import bench_estimate as be
import bench_projector as bp

try:  # the stage folders (issue 26); older checkouts have gcomreg/phantoms.py
    from gcomreg.simulate.phantoms import make_phantom
except ImportError:
    from gcomreg.phantoms import make_phantom

warnings.simplefilter("ignore")


def med(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


p64 = bp.bench_projection(64, 60, 180.0, repeat=5)
p128 = bp.bench_projection(128, 60, 180.0, repeat=3)
o64 = bp.bench_osem(64, 60, 10, iterations=5)
o128 = bp.bench_osem(128, 60, 10, iterations=2)
mc = bp.bench_recon_mc(64, 60, 10, iterations=4)
ref, mov, _ = be.make_pair()
try:  # the settings objects (issue 26); older checkouts take the keywords
    from gcomreg.estimate import EstimationSettings

    def refine_call():
        return be.estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", refine=True))
except ImportError:

    def refine_call():
        return be.estimate_motion(ref, mov, method="gcom", refine=True)


refine_call()
out = {
    "forward 64³ / 60 views": p64["fwd"],
    "back 64³ / 60 views": p64["back"],
    "forward 128³ / 60 views": p128["fwd"],
    "back 128³ / 60 views": p128["back"],
    "set-up 128³ / 60 views (first in the process)": p128["setup"],
    "OSEM iteration 64³, 10 subsets": o64["iter"],
    "OSEM iteration 128³, 10 subsets": o128["iter"],
    "recon-mc iteration 64³, ref+moved": mc["ref+moved"],
    "recon-mc iteration 64³, both moved": mc["both moved"],
    "MCAT phantom 64³": med(lambda: make_phantom("mcat", size=64), 3),
    "GCOM search 128³": med(lambda: be.estimate_gcom(ref, mov), 3),
    "estimate --refine 128³ (in-process)": med(refine_call, 3),
}
print(json.dumps(out))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="checkout before (with its own .venv)")
    ap.add_argument("--head", type=Path, required=True, help="checkout after (with its own .venv)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--out", type=Path, help="also write the Markdown table here")
    args = ap.parse_args(argv)
    trees = {"base": args.base.resolve(), "head": args.head.resolve()}
    res: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
    loads = []
    for r in range(args.rounds):
        for k in ("base", "head") if r % 2 == 0 else ("head", "base"):
            t = trees[k]
            env = {key: v for key, v in os.environ.items() if key != "PYTHONPATH"}
            run = subprocess.run(
                [str(t / ".venv/bin/python"), "-c", CHILD, str(t)], capture_output=True, text=True, cwd=t, env=env
            )
            if run.returncode:
                sys.stderr.write(run.stderr[-2000:])
                return 1
            res[k].append(json.loads(run.stdout.strip().splitlines()[-1]))
            loads.append(os.getloadavg()[0])
            print(f"round {r + 1} {k}: load {loads[-1]:.1f}", file=sys.stderr, flush=True)
    lines = [
        "| operation | base (s): median (range) | head (s): median (range) "
        "| head/base per round: median (range) | head faster in |",
        "|---|---|---|---|---|",
    ]
    for key in res["base"][0]:
        a = [x[key] for x in res["base"]]
        h = [x[key] for x in res["head"]]
        q = [hh / aa for aa, hh in zip(a, h, strict=True)]
        lines.append(
            f"| {key} | {statistics.median(a):.3g} ({min(a):.3g}–{max(a):.3g}) | {statistics.median(h):.3g} "
            f"({min(h):.3g}–{max(h):.3g}) | {statistics.median(q):.2f} ({min(q):.2f}–{max(q):.2f}) | "
            f"{sum(x < 1 for x in q)} of {len(q)} |"
        )
    lines.append(f"\n{args.rounds} rounds; 1-minute load average after each child {min(loads):.1f}–{max(loads):.1f}.")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
