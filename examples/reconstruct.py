"""Stage 2 of 5 — reconstruct: OSEM of each acquisition with its own μ-map.

:func:`gcomreg.recon.osem.reconstruct` takes the OSEM settings as one object,
:class:`gcomreg.recon.osem.OsemSettings` (iterations, subsets, resolution model, scatter correction,
post-filter FWHM in mm; ``help(OsemSettings)`` lists them with their defaults). Reads stage 1's
projections (running stage 1 first if they are missing) and writes
one image per pose::

    python examples/reconstruct.py
"""

from __future__ import annotations

from pathlib import Path

import simulate_acquisition  # stage 1, beside this script

from gcomreg.io.images import read_projection_file, read_volume, write_image
from gcomreg.recon.osem import OsemSettings, reconstruct

POSES = ("config1", "config2")
OSEM = OsemSettings(iterations=4, subsets=6)  # the rest at their defaults: resolution model, no scatter


def run(out: Path) -> dict[str, float]:
    """Reconstruct each pose into ``out``; returns each image's total (counts)."""
    if not (out / "config2_activity.nii.gz").exists():
        simulate_acquisition.run(out)
    totals = {}
    for pose in POSES:
        data = read_projection_file(out / f"{pose}_projections.nii.gz")
        mu = read_volume(out / f"{pose}_mu.nii.gz")
        rec = reconstruct(data, mu_map_cm=mu.data, osem=OSEM)
        write_image(out / f"{pose}_recon.nii.gz", rec.volume)
        totals[pose] = float(rec.image.sum())
        print(f"{pose}: {rec.iterations} iterations x {len(rec.subsets)} subsets, attenuation corrected, "
              f"image total {totals[pose]:.3g}")  # fmt: skip
    return totals


if __name__ == "__main__":
    RESULT = run(simulate_acquisition.examples_dir())
