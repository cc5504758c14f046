"""Stage 4 of 5 — compensate: sum the two reconstructions with and without the estimated motion.

:func:`gcomreg.compensate.summation.sum_frames` moves each image back onto the reference grid by its motion
(sampled at ``M·x``; 3-D Gaussian interpolation) before adding it; without motions it adds the
images as they are. Reads stage 3's motion file and writes both sums::

    python examples/compensate.py
"""

from __future__ import annotations

from pathlib import Path

import estimate_motion  # stage 3, beside this script
import simulate_acquisition

from gcomreg.compensate.summation import sum_frames
from gcomreg.io.images import read_volume, write_image
from gcomreg.io.motionfile import read_motion_file
from gcomreg.motion import RigidMotion


def run(out: Path) -> dict[str, float]:
    """Write ``sum_compensated`` and ``sum_uncompensated``; returns each sum's total."""
    if not (out / "motion.json").exists():
        estimate_motion.run(out)
    frames = [read_volume(out / "config1_recon.nii.gz"), read_volume(out / "config2_recon.nii.gz")]
    motion = read_motion_file(out / "motion.json").frames[0].motion
    totals = {}
    for name, motions in (("compensated", [RigidMotion.identity(), motion]), ("uncompensated", None)):
        res = sum_frames(frames, motions)
        write_image(out / f"sum_{name}.nii.gz", res.image)
        totals[name] = float(res.image.data.sum())
        print(f"{name} sum: total {totals[name]:.4g} ({100 * res.count_change:+.1f}% from moving the frames)")
    return totals


if __name__ == "__main__":
    RESULT = run(simulate_acquisition.examples_dir())
