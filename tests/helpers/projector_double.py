"""A test double for ``gcomreg.system.projector.SpectProjector``: NOT a SPECT projector.

``SumProjector`` sums the image along lines parallel to the detector direction ``d(θ)``
(trilinear samples one bin apart), with no attenuation and no collimator blur. It follows the
geometry conventions (docs/conventions.md) so projections land in the right bins, is linear,
and records the μ-maps it was built with, which is all the simulation tests need.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


class SumProjector:
    def __init__(self, geometry, mu=None):
        self.geometry = geometry
        self.mu = mu
        self.calls = []

    def forward(self, image, *, views=None):
        g = self.geometry
        idx = np.arange(g.n_views) if views is None else np.asarray(views, dtype=int)
        self.calls.append(idx.copy())
        inv = np.linalg.inv(g.image_affine())
        u = (np.arange(g.n_u) - (g.n_u - 1) / 2.0) * g.bin_mm
        v = (np.arange(g.n_v) - (g.n_v - 1) / 2.0) * g.bin_mm
        half = g.bin_mm * np.hypot(g.n_u, g.n_u) / 2.0
        t = np.arange(-half, half + g.bin_mm / 2, g.bin_mm)
        out = np.empty((idx.size, g.n_u, g.n_v), dtype=np.float32)
        du, dd = g.detector_u(), g.detector_direction()
        for n, view in enumerate(idx):
            p = (
                u[:, None, None, None] * du[view]
                + t[None, :, None, None] * dd[view]
                + v[None, None, :, None] * np.array([0.0, 0.0, 1.0])
            )
            ijk = p @ inv[:3, :3].T + inv[:3, 3]
            samples = ndi.map_coordinates(
                np.asarray(image, dtype=np.float64),
                np.moveaxis(ijk, -1, 0),
                order=1,
                mode="constant",
                cval=0.0,
            )
            out[n] = samples.sum(axis=1) * g.bin_mm
        return out


def sum_projector_factory(geometry, log=None):
    """A ProjectorFactory building SumProjectors; ``log`` (a list) collects them."""

    def make(mu):
        p = SumProjector(geometry, mu)
        if log is not None:
            log.append(p)
        return p

    return make
