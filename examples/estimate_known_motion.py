"""Estimate a known motion between two images this script makes, and print the result.

The object is a smooth, asymmetric sum of Gaussian blobs evaluated analytically at two
poses (no resampling), with Poisson noise. Run:  python examples/estimate_known_motion.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from gcomreg.cli.main import main as gcomreg
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion, euler_to_rotation
from gcomreg.volume import Volume, grid_points_mm

BLOBS = (  # centre mm, sigmas mm, Euler deg, relative activity
    ((0.0, 0.0, 0.0), (40.0, 28.0, 22.0), (10.0, 20.0, 30.0), 1.0),
    ((35.0, -12.0, 10.0), (12.0, 16.0, 10.0), (0.0, 0.0, 40.0), 1.6),
    ((-20.0, 28.0, -16.0), (10.0, 8.0, 14.0), (30.0, 0.0, 0.0), 2.2),
)


def phantom(shape: int, voxel_mm: float, motion: RigidMotion, rng: np.random.Generator) -> Volume:
    affine = np.diag([voxel_mm, voxel_mm, voxel_mm, 1.0])
    affine[:3, 3] = -voxel_mm * (shape - 1) / 2.0
    ijk = np.indices((shape,) * 3, dtype=float).reshape(3, -1).T
    world = motion.inverse().apply(ijk * voxel_mm + affine[:3, 3])  # where each voxel was
    img = np.zeros(len(world))
    for c, s, e, a in BLOBS:
        q = (world - np.asarray(c)) @ euler_to_rotation(e)
        img += a * np.exp(-0.5 * np.sum((q / np.asarray(s)) ** 2, axis=1))
    counts = rng.poisson(img / img.max() * 200.0).astype(np.float32)
    return Volume(counts.reshape((shape,) * 3), affine)


def run() -> None:
    rng = np.random.default_rng(2006)
    truth = RigidMotion.from_euler((0.0, 15.0, 0.0), translation_mm=(12.0, -6.0, 8.0), center_mm=(0, 0, 0))
    ref = phantom(64, 4.0, RigidMotion.identity(), rng)
    mov = phantom(64, 4.0, truth, rng)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_nifti(d / "ref.nii.gz", ref)
        write_nifti(d / "mov.nii.gz", mov)
        print("True motion: 15 deg about y, translation (12, -6, 8) mm about the world origin\n")
        for extra in ([], ["--method", "pa"], ["--refine"]):
            status = gcomreg(["estimate", str(d / "ref.nii.gz"), str(d / "mov.nii.gz"),
                              "-o", str(d / "motion.json"), *extra])
            if status:
                raise SystemExit(status)
            est = read_motion_file(d / "motion.json").frames[0].motion
            pts = grid_points_mm(ref, ref.data > 0.1 * ref.data.max())
            err = motion_error(est, truth, points_mm=pts, center_mm=pts.mean(axis=0))
            print(f"  -> rotation error {err.rotation_error_deg:.3f} deg, mean displacement error "
                  f"{err.mean_displacement_error_mm:.3f} mm over the object\n")


if __name__ == "__main__":
    run()
