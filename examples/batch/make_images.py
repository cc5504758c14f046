"""Make the example's input images: one reference and one moved image per subject.

Each subject is a smooth, asymmetric sum of Gaussian blobs (32³ voxels of 6 mm) seen at
two poses, evaluated analytically (no resampling) with Poisson noise from a seeded
generator. The true motion of each subject is written beside its images.

    python examples/batch/make_images.py            # writes examples/batch/data/
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import RigidMotion, euler_to_rotation
from gcomreg.volume import Volume

HERE = Path(__file__).resolve().parent
BLOBS = (  # centre mm, sigmas mm, Euler deg, relative activity
    ((0.0, 0.0, 0.0), (40.0, 28.0, 22.0), (10.0, 20.0, 30.0), 1.0),
    ((35.0, -12.0, 10.0), (12.0, 16.0, 10.0), (0.0, 0.0, 40.0), 1.6),
    ((-20.0, 28.0, -16.0), (10.0, 8.0, 14.0), (30.0, 0.0, 0.0), 2.2),
)
#: subject → (Euler angles deg, translation mm about the world origin), reference → moving
SUBJECTS = {
    "s01": ((0.0, 6.0, 0.0), (4.0, -2.0, 3.0)),
    "s02": ((5.0, 0.0, -4.0), (-6.0, 3.0, 0.0)),
    "s03": ((-3.0, 8.0, 2.0), (2.0, 5.0, -4.0)),
}


def phantom(motion: RigidMotion, rng: np.random.Generator, *, shape: int = 32, voxel_mm: float = 6.0) -> Volume:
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=HERE / "data", help="folder for the images")
    args = ap.parse_args()
    for k, (sid, (euler, shift)) in enumerate(SUBJECTS.items()):
        rng = np.random.default_rng(2006 + k)
        truth = RigidMotion.from_euler(euler, translation_mm=shift, center_mm=(0.0, 0.0, 0.0))
        write_nifti(args.out / f"{sid}_ref.nii.gz", phantom(RigidMotion.identity(), rng))
        write_nifti(args.out / f"{sid}_mov.nii.gz", phantom(truth, rng))
        atomic_write_text(
            args.out / f"{sid}_truth.json",
            json.dumps({"matrix": truth.matrix.tolist()}, indent=1) + "\n",
        )
        print(f"{sid}: rotation {euler} deg, translation {shift} mm -> {args.out}")


if __name__ == "__main__":
    main()
