"""estimate-projections on Monte Carlo data (SimSET): physics gcomreg did not model (issue 22).

The acquisition (tests/data/README.md) is a water cylinder with cold rods simulated by SimSET,
attenuation and scatter included; steps are made exactly in projection space
(:func:`gcomreg.simulate.acquisition.view_shift_step`), so the data keep the Monte Carlo physics. The
collimator response is the one STIR's own reconstruction of these data assumes; no μ-map exists
for them, so the fit models no attenuation (the cylinder turns about its own axis, where
attenuation does not change).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcomreg.estimate.projections import estimate_projection_motion
from gcomreg.io.images import read_projection_file
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.recon.osem import OsemSettings, reconstruct
from gcomreg.resample import move_image
from gcomreg.simulate.acquisition import view_shift_motion, view_shift_step
from gcomreg.system.projector import SpectProjector
from gcomreg.volume import Volume, grid_points_mm

DATA = Path(__file__).resolve().parents[1] / "data" / "simset_spect_2x.nii.gz"


@pytest.fixture(scope="module")
def simset():
    return read_projection_file(DATA)


def test_a_view_shift_is_the_rotation_the_projector_sees(simset):
    # The sign convention of view_shift_motion, checked with gcomreg's own projector: the
    # projections of an image moved by the motion are the image's projections shifted by views.
    g = simset.geometry
    x = reconstruct(simset, osem=OsemSettings(iterations=2, subsets=10)).image
    m = view_shift_motion(g, views=3, rows=0)
    proj = SpectProjector(g)
    moved = proj.forward(move_image(x, affine=g.image_affine(), motion=m))
    shifted = np.roll(proj.forward(x), -3, axis=0)
    other = np.roll(proj.forward(x), 3, axis=0)
    err = np.linalg.norm(moved - shifted) / np.linalg.norm(shifted)
    assert err < 0.05 and err < 0.3 * np.linalg.norm(moved - other) / np.linalg.norm(other)


def test_view_shift_refuses_orbits_it_cannot_shift(simset):
    from gcomreg.errors import InputError

    half = simset.geometry.subset(np.arange(60))
    with pytest.raises(InputError, match="over exactly 360"):
        view_shift_motion(half, views=1, rows=0)
    with pytest.raises(InputError, match="step at view"):
        view_shift_step(simset, [(0, 1, 0)])


@pytest.mark.slow
def test_a_monte_carlo_step_is_found_and_its_motion_recovered(simset):
    g = simset.geometry
    step = view_shift_step(simset, [(60, 2, 1)])  # 6° about the axis and 6.64 mm along it, at view 60
    res = estimate_projection_motion(step, mu_map_cm=None, osem=OsemSettings(iterations=4))
    assert res.detection is not None and res.detection.step_at == (60,)
    assert res.converged
    x = res.reference_image
    pts = grid_points_mm(Volume(x, g.image_affine()), x > 0.2 * float(x.max()))
    truth = view_shift_motion(g, views=2, rows=1)
    assert rotation_error_deg(res.motions[1], truth) < 0.5
    assert mean_displacement_mm(res.motions[1], truth, pts) < 0.5
    residuals = [r.residual_mm for r in res.rounds if np.isfinite(r.residual_mm)]
    assert residuals[-1] < 0.05 and residuals[-1] < residuals[0]  # the rounds converge


@pytest.mark.slow
def test_no_step_is_found_in_the_unmoved_monte_carlo_data(simset):
    res = estimate_projection_motion(simset, mu_map_cm=None, osem=OsemSettings(iterations=4))
    assert res.detection is not None and res.detection.step_at == ()
    assert len(res.motions) == 1 and res.motions[0].allclose(RigidMotion.identity())
