"""Stage 3 of 5 — estimate: the motion of pose 2 relative to pose 1 from the two reconstructions.

:func:`gcomreg.estimate.estimate_motion` takes the estimator's settings as one object,
:class:`gcomreg.estimate.EstimationSettings` (method, refinement, GCOM powers, presmoothing
widths in voxels, …). Here: GCOM points (the paper's method), GCOM points with the intensity
refinement, and principal axes, each compared with the true motion. On this coarse grid (12.5 mm
voxels) GCOM points alone can be degrees off; the refinement recovers. Writes the refined
estimate as a motion file (gcomreg-motion/1) for stage 4::

    python examples/estimate_motion.py
"""

from __future__ import annotations

from pathlib import Path

import reconstruct  # stage 2, beside this script
import simulate_acquisition

from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import MotionRecord, MotionSet, write_motion_file
from gcomreg.metrics import motion_error
from gcomreg.simulate.phantoms import MCAT_MOTION
from gcomreg.volume import grid_points_mm

METHODS = {
    "GCOM points": EstimationSettings(method="gcom"),
    "GCOM points + refinement": EstimationSettings(method="gcom", refine=True),
    "principal axes": EstimationSettings(method="pa"),
}
#: The estimate stage 4 compensates with.
USED = "GCOM points + refinement"


def run(out: Path) -> dict[str, dict[str, float]]:
    """Estimate with each method; returns each one's rotation (deg) and mean displacement (mm) error."""
    if not (out / "config2_recon.nii.gz").exists():
        reconstruct.run(out)
    ref = read_volume(out / "config1_recon.nii.gz")
    mov = read_volume(out / "config2_recon.nii.gz")
    truth = MCAT_MOTION  # reference point → moving point, world mm
    pts = grid_points_mm(ref, ref.data > 0.1 * ref.data.max())
    errors = {}
    for name, settings in METHODS.items():
        est = estimate_motion(ref, mov, estimation=settings)
        err = motion_error(est.motion, truth, points_mm=pts, center_mm=est.center_mm)
        errors[name] = {"rotation_deg": err.rotation_error_deg, "displacement_mm": err.mean_displacement_error_mm}
        print(f"{name} ({est.method}): rotation error {err.rotation_error_deg:.2f} deg, "
              f"mean displacement error {err.mean_displacement_error_mm:.2f} mm, {est.seconds:.1f} s")  # fmt: skip
        if name == USED:
            record = MotionRecord(
                motion=est.motion,
                moving="config2_recon.nii.gz",
                method=est.method,
                center_mm=(float(est.center_mm[0]), float(est.center_mm[1]), float(est.center_mm[2])),
                rmsd=est.rmsd,
                relative_rmsd=est.relative_rmsd,
            )
            write_motion_file(out / "motion.json", MotionSet(frames=[record], reference="config1_recon.nii.gz"))
    return errors


if __name__ == "__main__":
    RESULT = run(simulate_acquisition.examples_dir())
