"""The projector's banded, chunked collimator products against the plain dense model.

The projector applies each depth plane's Toeplitz kernels in blocks of bins (only the band a
block reaches) and the planes in chunks; these tests rebuild the model densely, plane by plane,
from :func:`gcomreg.system.projector.collimator_kernel` (every kernel an ``n × n`` matrix, as the
projector did before the blocks) and compare, for geometries whose blocks and chunks do not
divide the detector evenly and whose kernels are wider than the detector.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.system.projector import SpectProjector, collimator_kernel
from tests.helpers.spect import cylinder, make_geometry


def _dense_kernels(p: SpectProjector, radius_mm: float, n: int) -> np.ndarray:
    g = p.geometry
    sig = g.collimator.sigma_mm(radius_mm - p._ops.depth_mm) / g.bin_mm
    out = np.zeros((len(sig), n, n))
    idx = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    for c, s in enumerate(sig):
        k = collimator_kernel(float(s), truncate=p.kernel_truncate_sigma)
        r = (len(k) - 1) // 2
        w = np.zeros(n)
        m = min(r, n - 1)
        w[: m + 1] = k[r : r + m + 1]
        out[c] = w[idx]
    return out


def _dense_forward(p: SpectProjector, x: np.ndarray) -> np.ndarray:
    g = p.geometry
    x2 = x.reshape(-1, g.n_v).astype(np.float64)
    out = np.zeros((g.n_views, g.n_u, g.n_v))
    for view in range(g.n_views):
        rot = p._ops.views[view]
        q = (rot.matrix.rows(0, rot.matrix.shape[0]).astype(np.float64) @ x2).reshape(-1, g.n_u, g.n_v)
        att = p._attenuation(view)
        if att is not None:  # factors for the planes the μ-map reaches; 1 in front of them
            q2 = q.reshape(-1, g.n_v)
            q2[: len(att)] *= att
        if p.resolution_model:
            ku = _dense_kernels(p, g.radius_mm[view], g.n_u)[rot.c0 : rot.c1]
            kv = _dense_kernels(p, g.radius_mm[view], g.n_v)[rot.c0 : rot.c1]
            q = np.matmul(np.matmul(ku, q), kv)
        out[view] = q.sum(axis=0)
    return out


GEOMETRIES = {
    # several blocks that do not divide the detector, n_u != n_v, a radius per view
    "blocks": dict(
        n_u=70,
        n_v=41,
        bin_mm=3.0,
        n_views=5,
        arc_deg=180.0,
        start_deg=13.0,
        radius_mm=tuple(230.0 + 9.0 * np.arange(5)),
    ),
    # kernels wider than the detector (σ of several bins on 10 bins)
    "wide": dict(n_u=10, n_v=12, bin_mm=1.0, n_views=3, arc_deg=360.0, radius_mm=400.0),
    # more depth planes than one chunk holds
    "chunks": dict(n_u=36, n_v=60, bin_mm=4.0, n_views=4, arc_deg=204.0, heads=2, radius_mm=180.0),
}


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
@pytest.mark.parametrize("resolution_model", [True, False])
def test_forward_is_the_dense_model(name, resolution_model):
    g = make_geometry(**GEOMETRIES[name])
    mu = cylinder(g, radius_mm=0.3 * g.n_u * g.bin_mm, value=0.15)
    p = SpectProjector(g, mu_map_cm=mu, resolution_model=resolution_model)
    x = np.random.default_rng(4).random(g.image_shape).astype(np.float32)
    ref = _dense_forward(p, x)
    got = p.forward(x)
    assert np.max(np.abs(got - ref)) <= 2e-6 * np.max(np.abs(ref))


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_back_is_the_dense_transpose(name):
    """``<H x, y>`` with the dense H against ``<x, Hᵀ y>`` with the projector's Hᵀ."""
    g = make_geometry(**GEOMETRIES[name])
    mu = cylinder(g, radius_mm=0.3 * g.n_u * g.bin_mm, value=0.15)
    p = SpectProjector(g, mu_map_cm=mu)
    rng = np.random.default_rng(5)
    x = rng.random(g.image_shape).astype(np.float32)
    y = rng.random(p.projection_shape).astype(np.float32)
    lhs = float(np.vdot(_dense_forward(p, x), y))
    rhs = float(np.vdot(x.astype(np.float64), p.back(y)))
    assert abs(lhs - rhs) <= 2e-6 * abs(lhs)
