"""The inverse-crime table of docs/studies.md: one study run twice, with the reconstruction's own
projector (``--set oversample=1``) and with the independent forward model (``oversample: 2``),
compared estimate by estimate over the same replicates (the same seeds).

    python benchmarks/inverse_crime.py out/k1/results.json out/k2/results.json [--by case] [--entries estimates]

For every method and case: rotation and mean displacement errors, mean ± SD (min–max) in each
run, and the paired differences K=2 − K=1 (mean, in how many replicates K = 2 was lower, the
two-sided Wilcoxon signed-rank p; :func:`gcomreg.studies.stats.paired`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from gcomreg.studies.common import md_table
from gcomreg.studies.stats import group_by, paired, summarize

MEASURES = (("rot. err. (deg)", "rotation_error_deg"), ("displ. (mm)", "mean_displacement_error_mm"))


def table(k1: dict[str, Any], k2: dict[str, Any], *, by: str = "case", entries: str = "estimates") -> str:
    """Markdown table of the two runs' ``entries`` lists (entries with an error of ``None`` skipped)."""
    g1 = group_by([e for e in k1[entries] if e["rotation_error_deg"] is not None], (by, "method"))
    g2 = group_by([e for e in k2[entries] if e["rotation_error_deg"] is not None], (by, "method"))
    header = ["method", by, "n"]
    for title, _ in MEASURES:
        header += [f"{title} K=1", f"{title} K=2", "paired Δ K=2−K=1 (K=2 lower, p)"]
    rows = []
    for key in sorted(set(g1) & set(g2), key=lambda k: (str(k[1]), str(k[0]))):
        a = {e["replicate"]: e for e in g1[key]}
        b = {e["replicate"]: e for e in g2[key]}
        reps = sorted(set(a) & set(b))
        row: list[Any] = [key[1], key[0], len(reps)]
        for _, field in MEASURES:
            x = [a[r][field] for r in reps]
            y = [b[r][field] for r in reps]
            d = paired(y, x)
            pair = (
                f"{d.mean_difference:+.3g} ({d.wins}/{d.n}, p = {d.p_value:.2g})"
                if d.n > 1
                else f"{d.mean_difference:+.3g}"
            )
            row += [summarize(x).text(), summarize(y).text(), pair]
        rows.append(row)
    return md_table(header, rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("k1", type=Path, help="results.json of the oversample=1 run")
    ap.add_argument("k2", type=Path, help="results.json of the oversample=2 run")
    ap.add_argument("--by", default="case", help="the key that names a case (default: case)")
    ap.add_argument("--entries", default="estimates", help="the results.json list (default: estimates)")
    args = ap.parse_args(argv)
    print(table(json.loads(args.k1.read_text()), json.loads(args.k2.read_text()), by=args.by, entries=args.entries))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
