"""Estimate a known motion between two images this script makes, and print the result.

The object is a smooth, asymmetric sum of Gaussian blobs evaluated analytically at two
poses (no resampling), with Poisson noise: the object of examples/batch/make_images.py.
Run:  python examples/estimate_known_motion.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from batch.make_images import phantom  # the batch example's blob object, analytic at each pose

from gcomreg.cli.main import main as gcomreg
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.volume import grid_points_mm


def run() -> None:
    rng = np.random.default_rng(2006)
    truth = RigidMotion.from_euler((0.0, 15.0, 0.0), translation_mm=(12.0, -6.0, 8.0), center_mm=(0, 0, 0))
    ref = phantom(RigidMotion.identity(), rng, shape=64, voxel_mm=4.0)
    mov = phantom(truth, rng, shape=64, voxel_mm=4.0)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_nifti(d / "ref.nii.gz", ref)
        write_nifti(d / "mov.nii.gz", mov)
        print("True motion: 15 deg about y, translation (12, -6, 8) mm about the world origin\n")
        for extra in ([], ["--method", "pa"], ["--refine"]):
            status = gcomreg(
                ["estimate", str(d / "ref.nii.gz"), str(d / "mov.nii.gz"), "-o", str(d / "motion.json"), *extra]
            )
            if status:
                raise SystemExit(status)
            est = read_motion_file(d / "motion.json").frames[0].motion
            pts = grid_points_mm(ref, ref.data > 0.1 * ref.data.max())
            err = motion_error(est, truth, points_mm=pts, center_mm=pts.mean(axis=0))
            print(
                f"  -> rotation error {err.rotation_error_deg:.3f} deg, mean displacement error "
                f"{err.mean_displacement_error_mm:.3f} mm over the object\n"
            )


if __name__ == "__main__":
    run()
