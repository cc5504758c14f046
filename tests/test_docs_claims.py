"""Measurements behind statements in the docs (issue 16: docs say only what was measured).

Each test names the statement it backs; the bounds are the measured values rounded outwards,
so a change in the code that changes the numbers makes the test (and the doc) fail.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from gcomreg.system.projector import SpectProjector
from tests.helpers.spect import make_geometry, point

POSITIONS = [(16, 16, 4), (20, 13, 4), (9, 22, 4), (25, 25, 4), (12, 7, 4), (18, 21, 4), (5, 16, 4), (23, 9, 4)]


def _counts_per_view(proj: SpectProjector, image: np.ndarray) -> np.ndarray:
    return proj.forward(image).sum(axis=(1, 2)) / float(image.sum())


def test_rotation_count_variation_of_a_point_per_view_and_summed_over_views():
    """docs/reconstruction.md, "Known approximations": the bilinear rotation of one voxel changes
    its counts from view to view by up to about −11 % / +22 %, but their mean over the 60 views of
    a 360° orbit by under 3 %; a smooth object (Gaussian, σ = 1 voxel) varies by under 1 % per view.
    (32² × 8 grid, 4 mm bins, no attenuation, no collimator blur: the rotation alone.)"""
    g = make_geometry(n_u=32, n_v=8, n_views=60, arc_deg=360.0)
    proj = SpectProjector(g, resolution_model=False)
    per_view = np.array([_counts_per_view(proj, point(g, ijk)) for ijk in POSITIONS])
    lo, hi = float(per_view.min()) - 1.0, float(per_view.max()) - 1.0
    assert -0.13 < lo < -0.08 and 0.18 < hi < 0.25, (lo, hi)
    means = per_view.mean(axis=1) - 1.0
    assert np.abs(means).max() < 0.03, means
    for ijk in POSITIONS[1:4]:
        smooth = ndi.gaussian_filter(point(g, ijk), 1.0)
        c = _counts_per_view(proj, smooth)
        assert np.abs(c - 1.0).max() < 0.01
