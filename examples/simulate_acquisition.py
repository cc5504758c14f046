"""Stage 1 of 5 — simulate: the MCAT torso at the paper's two poses, one SPECT acquisition each.

Calls the library (no command line): :func:`gcomreg.simulate.phantoms.make_phantom` evaluates the
phantom analytically at each pose (activity, μ-map in cm⁻¹), and
:func:`gcomreg.simulate.acquisition.simulate_acquisition` projects it with the reconstruction's own
projector, scales it to counts and draws Poisson noise (fixed seeds). Small on purpose: a 32³
grid of 12.5 mm voxels and 30 views, a few seconds.

Writes into ``$GCOMREG_EXAMPLES_DIR`` (default: ``gcomreg-examples`` in the temporary folder),
where the next stage, ``examples/reconstruct.py``, reads it::

    python examples/simulate_acquisition.py
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from gcomreg.io.images import write_image, write_projection_file
from gcomreg.motion import RigidMotion
from gcomreg.simulate.acquisition import ObjectState, phantom_geometry, simulate_acquisition
from gcomreg.simulate.phantoms import MCAT_MOTION, make_phantom

SIZE = 32  # voxels per axis (and detector bins per row)
VIEWS = 30  # over the MCAT orbit's 180°
COUNTS = 3e5  # expected photopeak counts per acquisition
POSES = (("config1", RigidMotion.identity()), ("config2", MCAT_MOTION))  # reference → pose, world mm


def examples_dir() -> Path:
    """Where the five stages write and read: ``$GCOMREG_EXAMPLES_DIR`` or a folder in the temp dir."""
    return Path(os.environ.get("GCOMREG_EXAMPLES_DIR") or Path(tempfile.gettempdir()) / "gcomreg-examples")


def run(out: Path) -> dict[str, float]:
    """Simulate both poses into ``out``; returns each pose's photopeak counts."""
    out.mkdir(parents=True, exist_ok=True)
    geometry = phantom_geometry("mcat", size=SIZE, n_views=VIEWS)
    counts = {}
    for k, (pose, motion) in enumerate(POSES):
        phantom = make_phantom("mcat", size=geometry.image_shape, voxel_mm=geometry.bin_mm, motion=motion)
        sim = simulate_acquisition([ObjectState.from_phantom(phantom)], geometry, counts_total=COUNTS, seed=2006 + k)
        write_projection_file(out / f"{pose}_projections.nii.gz", sim.projections)
        write_image(out / f"{pose}_mu.nii.gz", phantom.mu_map_cm)
        write_image(out / f"{pose}_activity.nii.gz", phantom.activity)
        counts[pose] = float(sim.projections.photopeak.sum())
        print(f"{pose}: {geometry.n_views} views of {geometry.n_u}x{geometry.n_v} bins, {counts[pose]:.3g} counts")
    return counts


if __name__ == "__main__":
    RESULT = run(examples_dir())
