"""Benchmark: evaluating the analytic phantoms on a grid (docs/phantoms.md quotes it).

``gcomreg.simulate.phantoms.make_phantom(name, size=n)`` at the default 3³ sub-samples per boundary voxel
(activity, μ-map, labels), for the three phantoms at 64³ and 128³ (400 mm field of view).
"""

from __future__ import annotations

import os
import time

from timing import md_table, median_time

from gcomreg.simulate.phantoms import PHANTOM_NAMES, make_phantom


def run() -> str:
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    rows = []
    for name in PHANTOM_NAMES:
        row = [name]
        for size, repeat in ((64, 3), (128, 1)):
            med, lo, hi = median_time(lambda n=name, s=size: make_phantom(n, size=s), repeat=repeat, warmup=0)
            row.append(f"{med:.2f}" + (f" ({lo:.2f}–{hi:.2f})" if repeat > 1 else ""))
        rows.append(row)
    return f"""## Phantom evaluation

`make_phantom(name, size=n)`: activity, μ-map and labels of the analytic phantom, 3³ sub-samples
in the voxels that straddle a boundary (docs/phantoms.md), 400 mm field of view. Seconds: median
(min–max) of 3 runs at 64³, one run at 128³.

{md_table(["phantom", "64³ (s)", "128³ (s)"], rows)}

Whole section {time.perf_counter() - t0:.0f} s (1-minute load average {load0:.1f} at the start,
{os.getloadavg()[0]:.1f} at the end, on 2 cores: above 2 the times are inflated).
"""


if __name__ == "__main__":
    print(run())
