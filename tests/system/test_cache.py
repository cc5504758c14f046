"""The system-model cache: parts are reused, results are the same with and without it, and it
keeps to its cap."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import MotionModelledSystem, osem
from gcomreg.schedule import alternating
from gcomreg.system.cache import SystemCache, array_digest, system_cache
from gcomreg.system.projector import SpectProjector
from tests.helpers.spect import cylinder, make_geometry

MU_WATER_CM = 0.15


@pytest.fixture(autouse=True)
def fresh_cache(monkeypatch):
    monkeypatch.delenv("GCOMREG_SYSTEM_CACHE_MB", raising=False)
    system_cache.clear()
    yield
    system_cache.clear()


def _geometry():
    return make_geometry(n_u=20, n_v=8, n_views=6, arc_deg=180.0)


def _image(g, seed=0):
    return np.random.default_rng(seed).random(g.image_shape).astype(np.float32)


# ---------------------------------------------------------------------- the cache itself
def test_lru_keeps_to_the_cap_and_drops_the_least_recently_used():
    c = SystemCache(budget=100)
    c.put("a", 1, nbytes=40)
    c.put("b", 2, nbytes=40)
    assert c.get("a") == 1  # a is now the most recently used
    c.put("c", 3, nbytes=40)  # 120 > 100: b goes
    assert c.get("b") is None and c.get("a") == 1 and c.get("c") == 3
    assert c.stats().bytes == 80
    assert c.put("huge", 4, nbytes=101) == 4  # larger than the cap: returned, not stored
    assert c.get("huge") is None and c.stats().bytes == 80


def test_put_returns_the_value_already_stored_and_builds_once():
    c = SystemCache(budget=1000)
    calls = []

    def build():
        calls.append(1)
        return [len(calls)]

    first = c.get_or_build("k", build, nbytes=lambda v: 8)
    second = c.get_or_build("k", build, nbytes=lambda v: 8)
    assert first is second and calls == [1]
    assert c.put("k", ["other"], nbytes=8) is first
    s = c.stats()
    assert (s.hits, s.misses, s.entries) == (2, 1, 1)


def test_growing_an_entry_evicts_others_and_an_entry_over_the_cap_is_dropped():
    c = SystemCache(budget=100)
    c.put("old", 1, nbytes=50)
    c.put("lazy", {}, nbytes=0)
    c.grow("lazy", 60)  # 110 > 100: old goes
    assert c.get("old") is None and c.get("lazy") == {}
    c.grow("lazy", 50)  # 110 alone: dropped
    assert c.get("lazy") is None and c.stats().bytes == 0


def test_the_environment_sets_the_cap(monkeypatch):
    c = SystemCache()
    monkeypatch.setenv("GCOMREG_SYSTEM_CACHE_MB", "0")
    c.put("a", 1, nbytes=1)
    assert c.get("a") is None
    monkeypatch.setenv("GCOMREG_SYSTEM_CACHE_MB", "1")
    assert c.budget == 2**20
    monkeypatch.setenv("GCOMREG_SYSTEM_CACHE_MB", "not a number")
    assert 0 < c.budget <= 2048 * 2**20  # the default


def test_the_digest_is_of_the_content():
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert array_digest(a) == array_digest(a.copy())
    assert array_digest(a) == array_digest(np.asfortranarray(a))  # the same values in C order
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], np.float32(100))
    assert array_digest(a) != array_digest(b)
    assert array_digest(a) != array_digest(a.reshape(4, 3))
    assert array_digest(a) != array_digest(a.astype(np.float64))


# ---------------------------------------------------------------------- the projector
def test_a_second_projector_reuses_the_rotations_kernels_and_factors():
    g = _geometry()
    mu = cylinder(g, radius_mm=30.0, value=MU_WATER_CM)
    one = SpectProjector(g, mu_map_cm=mu)
    one.precompute()
    two = SpectProjector(g, mu_map_cm=mu.copy())  # the same content, another array
    assert all(a is b for a, b in zip(one._ops.views, two._ops.views, strict=True))
    assert all(one._ops.blur[r] is two._ops.blur[r] for r in one._ops.blur)
    assert two._att is one._att and len(two._att) == g.n_views  # no factor computed again
    other = SpectProjector(g, mu_map_cm=mu * np.float32(0.5))
    assert other._att is not one._att


def test_cached_and_uncached_projections_are_bit_identical(monkeypatch):
    g = make_geometry(n_u=24, n_v=10, bin_mm=5.0, n_views=7, arc_deg=204.0, radius_mm=tuple(150.0 + np.arange(7)))
    mu = cylinder(g, radius_mm=40.0, value=MU_WATER_CM)
    x = _image(g)
    y = np.random.default_rng(1).random((g.n_views, g.n_u, g.n_v)).astype(np.float32)
    monkeypatch.setenv("GCOMREG_SYSTEM_CACHE_MB", "0")
    off = SpectProjector(g, mu_map_cm=mu)
    ref_f, ref_b = off.forward(x), off.back(y)
    assert system_cache.stats().entries == 0
    monkeypatch.delenv("GCOMREG_SYSTEM_CACHE_MB")
    for _ in range(2):  # a miss, then a hit
        p = SpectProjector(g, mu_map_cm=mu)
        assert np.array_equal(p.forward(x), ref_f)
        assert np.array_equal(p.back(y), ref_b)
    assert system_cache.stats().hits > 0


def test_a_geometry_without_the_resolution_model_shares_the_factors():
    g = _geometry()
    mu = cylinder(g, radius_mm=30.0, value=MU_WATER_CM)
    a = SpectProjector(g, mu_map_cm=mu)
    a.precompute()
    b = SpectProjector(g, mu_map_cm=mu, resolution_model=False)
    assert b._att is a._att


def test_the_attenuation_factors_are_those_of_the_reversed_cumulative_sum():
    """Summed plane by plane, the factors are bit-identical to the formula they replace."""
    g = make_geometry(n_u=28, n_v=9, bin_mm=4.5, n_views=5, arc_deg=180.0, start_deg=11.0)
    rng = np.random.default_rng(3)
    mu = (cylinder(g, radius_mm=45.0, value=MU_WATER_CM) * rng.uniform(0.5, 1.5, g.image_shape)).astype(np.float32)
    p = SpectProjector(g, mu_map_cm=mu)
    for view in range(g.n_views):
        rot = p._ops.views[view]
        tau = (rot.matrix.rows(0, rot.matrix.shape[0]) @ mu.reshape(-1, g.n_v)).reshape(-1, g.n_u, g.n_v)
        tau *= np.float32(g.bin_mm / 10.0)
        tail = np.cumsum(tau[::-1], axis=0, dtype=np.float32)[::-1]
        tail -= np.float32(0.5) * tau
        ref = np.exp(-tail).astype(np.float32).reshape(-1, g.n_v)
        att = p._attenuation(view)
        assert 0 < len(att) < len(ref), view  # the planes in front of the μ-map are left out ...
        assert np.array_equal(att, ref[: len(att)]), view
        assert np.all(ref[len(att) :] == 1.0), view  # ... for their factor is exactly 1


# ---------------------------------------------------------------------- recon-mc
def test_motion_state_matrices_are_built_once_per_motion():
    g = make_geometry(n_u=16, n_v=8, n_views=6, arc_deg=180.0)
    mu = cylinder(g, radius_mm=25.0, value=MU_WATER_CM)
    states = (RigidMotion.from_translation((4.0, 0.0, 0.0)), RigidMotion.from_euler((0.0, 0.0, 5.0)))
    sched = alternating(states, n_views=g.n_views)
    x = _image(g)
    a = MotionModelledSystem(SpectProjector(g, mu_map_cm=mu), sched, interp="gaussian")
    misses = system_cache.stats().misses
    b = MotionModelledSystem(SpectProjector(g, mu_map_cm=mu), sched, interp="gaussian")
    assert all(ma.matrix is mb.matrix for ma, mb in zip(a._moves, b._moves, strict=True))  # type: ignore[union-attr]
    assert system_cache.stats().misses == misses  # nothing rebuilt: matrices, moved μ-maps' factors
    assert np.array_equal(a.forward(x), b.forward(x))
    c = MotionModelledSystem(SpectProjector(g, mu_map_cm=mu), sched, interp="linear")
    assert c._moves[0].matrix is not a._moves[0].matrix  # type: ignore[union-attr]


# ---------------------------------------------------------------------- OSEM's sensitivity images
def test_osem_reuses_the_sensitivity_images_of_the_same_system():
    g = _geometry()
    mu = cylinder(g, radius_mm=30.0, value=MU_WATER_CM)
    x = _image(g, seed=2)
    y = SpectProjector(g, mu_map_cm=mu).forward(x)
    first = osem(y, SpectProjector(g, mu_map_cm=mu), iterations=2, subsets=3)
    calls: list[tuple[str, float]] = []
    second = osem(
        y, SpectProjector(g, mu_map_cm=mu.copy()), iterations=2, subsets=3, progress=lambda s, f: calls.append((s, f))
    )
    assert np.array_equal(first.image, second.image)
    assert [f for s, f in calls if s == "sensitivity"] == pytest.approx([1 / 3, 2 / 3, 1.0])  # as when computed
    keys = [k for k in system_cache._entries if k[0] == "sensitivity"]
    assert len(keys) == 1
    osem(y, SpectProjector(g, mu_map_cm=mu), iterations=1, subsets=2)  # other subsets: other images
    osem(y, SpectProjector(g, mu_map_cm=mu * np.float32(0.9)), iterations=1, subsets=3)  # another μ-map
    assert len([k for k in system_cache._entries if k[0] == "sensitivity"]) == 3


def test_the_motion_system_key_follows_its_motions_and_weights():
    g = make_geometry(n_u=16, n_v=8, n_views=6, arc_deg=180.0)
    p = SpectProjector(g)
    a = (RigidMotion.identity(), RigidMotion.from_translation((4.0, 0.0, 0.0)))
    b = (RigidMotion.identity(), RigidMotion.from_translation((4.0, 0.0, 1e-9)))
    key = MotionModelledSystem(p, alternating(a, n_views=6)).cache_key
    assert MotionModelledSystem(p, alternating(a, n_views=6)).cache_key == key
    assert MotionModelledSystem(p, alternating(b, n_views=6)).cache_key != key
    assert MotionModelledSystem(p, alternating(a, n_views=6), interp="linear").cache_key != key
