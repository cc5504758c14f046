"""Stage 5 of 5 — compare: how close each sum is to the sum made with the true motion.

The truth is the same two reconstructions summed with the true motion (the paper's reference
image of Table III); :func:`gcomreg.metrics.image_rmsd` gives the RMSD (eq. 3, the images'
units) and the relative RMSD (divided by the truth's mean) over the voxels both fields of view
hold. Runs the earlier stages first if their outputs are missing, so this one script runs the
whole pipeline::

    python examples/compare.py
"""

from __future__ import annotations

from pathlib import Path

import compensate  # stage 4, beside this script
import simulate_acquisition

from gcomreg.compensate.summation import sum_frames
from gcomreg.io.images import read_volume
from gcomreg.metrics import image_rmsd
from gcomreg.motion import RigidMotion
from gcomreg.simulate.phantoms import MCAT_MOTION


def run(out: Path) -> dict[str, float]:
    """Returns the relative RMSD of each sum against the true-motion sum (dimensionless)."""
    if not (out / "sum_compensated.nii.gz").exists():
        compensate.run(out)
    frames = [read_volume(out / "config1_recon.nii.gz"), read_volume(out / "config2_recon.nii.gz")]
    truth = sum_frames(frames, [RigidMotion.identity(), MCAT_MOTION]).image
    relative = {}
    for name in ("compensated", "uncompensated"):
        rmsd, rel = image_rmsd(read_volume(out / f"sum_{name}.nii.gz"), truth)
        relative[name] = rel
        print(f"{name} sum against the true-motion sum: RMSD {rmsd:.3g}, relative RMSD {rel:.3f}")
    return relative


if __name__ == "__main__":
    RESULT = run(simulate_acquisition.examples_dir())
