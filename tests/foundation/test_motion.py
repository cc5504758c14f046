"""Rigid-motion algebra: analytic cases and hypothesis properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcomreg.io.lps import ras_to_lps
from gcomreg.motion import (
    RigidMotion,
    euler_to_rotation,
    fit_rigid,
    mean_displacement_mm,
    nearest_rotation,
    rotation_error_deg,
    rotation_matrix_to_vector,
    rotation_to_euler,
    rotation_vector_to_matrix,
)
from tests.helpers import reference_motion as ref

angle = st.floats(-179.0, 179.0, allow_nan=False)
small_angle = st.floats(-89.0, 89.0, allow_nan=False)
coord = st.floats(-300.0, 300.0, allow_nan=False)
vec3 = st.tuples(coord, coord, coord)


@st.composite
def motions(draw):
    e = (draw(angle), draw(small_angle), draw(angle))
    return RigidMotion.from_euler(e, translation_mm=draw(vec3), center_mm=draw(vec3))


def test_euler_order_is_rz_ry_rx():
    rx, ry, rz = 10.0, 20.0, 30.0
    r = euler_to_rotation((rx, ry, rz))
    c, s = np.cos, np.sin
    a, b, g = np.deg2rad([rx, ry, rz])
    rx_m = np.array([[1, 0, 0], [0, c(a), -s(a)], [0, s(a), c(a)]])
    ry_m = np.array([[c(b), 0, s(b)], [0, 1, 0], [-s(b), 0, c(b)]])
    rz_m = np.array([[c(g), -s(g), 0], [s(g), c(g), 0], [0, 0, 1]])
    np.testing.assert_allclose(r, rz_m @ ry_m @ rx_m, atol=1e-12)


def test_rotation_about_y_is_right_handed():
    # 90 degrees about +y sends +z to +x.
    np.testing.assert_allclose(euler_to_rotation((0, 90, 0)) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_paper_form_matches_matrix():
    r = euler_to_rotation((0, 15, 0))
    c = np.array([10.0, -20.0, 5.0])
    t = np.array([3.0, 4.0, -1.0])
    m = RigidMotion.from_rotation(r, center_mm=c, translation_mm=t)
    x = np.array([[1.0, 2.0, 3.0], [-40.0, 8.0, 0.5]])
    np.testing.assert_allclose(m.apply(x), (x - c) @ r.T + c + t, atol=1e-12)
    np.testing.assert_allclose(m.matrix[:3, 3], t + c - r @ c, atol=1e-12)
    np.testing.assert_allclose(m.translation_mm(c), t, atol=1e-12)


def test_gimbal_lock_round_trip():
    r = euler_to_rotation((30.0, 90.0, 10.0))
    np.testing.assert_allclose(euler_to_rotation(rotation_to_euler(r)), r, atol=1e-9)


def test_rejects_non_rotations():
    with pytest.raises(ValueError, match="proper rotation"):
        RigidMotion(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="4x4"):
        RigidMotion(np.eye(3))
    with pytest.raises(ValueError, match="last row"):
        m = np.eye(4)
        m[3, 0] = 1
        RigidMotion(m)


@settings(max_examples=60, deadline=None)
@given(motions())
def test_euler_round_trip(m):
    e = m.euler_deg()
    np.testing.assert_allclose(euler_to_rotation(e), m.rotation, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(motions(), st.lists(vec3, min_size=1, max_size=5))
def test_inverse_undoes(m, pts):
    p = np.array(pts)
    np.testing.assert_allclose(m.inverse().apply(m.apply(p)), p, atol=1e-8)
    assert (m.inverse() @ m).allclose(RigidMotion.identity(), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(motions(), motions(), motions(), vec3)
def test_composition_order_and_associativity(a, b, c, x):
    p = np.array(x)
    np.testing.assert_allclose((a @ b).apply(p), a.apply(b.apply(p)), atol=1e-8)
    assert ((a @ b) @ c).allclose(a @ (b @ c), atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(motions())
def test_lps_conversion_is_an_involution_and_consistent(m):
    f = np.diag([-1.0, -1.0, 1.0])
    lps = ras_to_lps(m.matrix)
    np.testing.assert_allclose(ras_to_lps(lps), m.matrix, atol=1e-12)
    x = np.array([12.0, -7.0, 30.0])
    # Converting a point to LPS, moving it there, and converting back = moving in RAS.
    np.testing.assert_allclose(f @ (lps[:3, :3] @ (f @ x) + lps[:3, 3]), m.apply(x), atol=1e-9)


def _below_pi(w):
    w = np.array(w)
    n = np.linalg.norm(w)
    return w / n * (np.pi - 1e-3) if n > np.pi - 1e-3 else w


rotation_vectors = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)).map(_below_pi)


@settings(max_examples=60, deadline=None)
@given(rotation_vectors)
def test_rotation_vector_round_trip(w):
    r = rotation_vector_to_matrix(w)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation_matrix_to_vector(r), w, atol=1e-7)


def test_rotation_vector_near_pi():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    r = rotation_vector_to_matrix(axis * np.pi)
    np.testing.assert_allclose(rotation_vector_to_matrix(rotation_matrix_to_vector(r)), r, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(motions(), st.integers(0, 2**31 - 1))
def test_fit_rigid_recovers_motion(m, seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(scale=50.0, size=(6, 3))
    fit = fit_rigid(src, m.apply(src))
    assert fit.allclose(m, atol=1e-7)


def test_fit_rigid_reflection_guard():
    # A mirrored point set: the best proper rotation, never a reflection.
    src = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, 0]])
    dst = src * np.array([1, 1, -1])
    fit = fit_rigid(src, dst)
    assert np.linalg.det(fit.rotation) > 0


def test_errors_between_motions():
    a = RigidMotion.from_euler((0, 10, 0))
    b = RigidMotion.from_euler((0, 13, 0), translation_mm=(1.0, 0, 0))
    assert rotation_error_deg(b, a) == pytest.approx(3.0, abs=1e-9)
    pts = np.zeros((1, 3))
    assert mean_displacement_mm(a, b, pts) == pytest.approx(1.0, abs=1e-9)


def test_nearest_rotation_snaps():
    r = euler_to_rotation((5, 6, 7)) + 1e-5
    snapped = nearest_rotation(r)
    np.testing.assert_allclose(snapped @ snapped.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(snapped) - 1) < 1e-12


# ---------------------------------------------------------------- scipy Rotation against the old algebra
# gcomreg.motion calls scipy.spatial.transform.Rotation; tests/helpers/reference_motion.py keeps the
# hand-written functions it replaced. Same convention means same numbers, angle for angle.
full_angle = st.floats(-180.0, 180.0, allow_nan=False)


def _wrapped_deg(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@settings(max_examples=80, deadline=None)
@given(full_angle, full_angle, full_angle)
def test_euler_to_rotation_matches_the_reference(rx, ry, rz):
    np.testing.assert_allclose(euler_to_rotation((rx, ry, rz)), ref.euler_to_rotation((rx, ry, rz)), atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(full_angle, st.floats(-89.9, 89.9, allow_nan=False), full_angle)
def test_rotation_to_euler_matches_the_reference(rx, ry, rz):
    r = ref.euler_to_rotation((rx, ry, rz))
    assert _wrapped_deg(rotation_to_euler(r), ref.rotation_to_euler(r)).max() < 1e-7


@pytest.mark.parametrize("angles", [(30.0, 90.0, 10.0), (-20.0, -90.0, 5.0), (0.0, 90.0, 45.0), (170.0, -90.0, -60.0)])
def test_gimbal_lock_puts_the_whole_in_plane_angle_on_rz(angles):
    # At |ry| = 90 only rz - rx (ry = +90) or rz + rx (ry = -90) is defined: gcomreg's rule
    # (docs/conventions.md) sets rx = 0, as the reference did; scipy's own default would zero rz.
    r = ref.euler_to_rotation(angles)
    e = rotation_to_euler(r)
    assert e[0] == 0.0
    assert _wrapped_deg(e, ref.rotation_to_euler(r)).max() < 1e-7
    np.testing.assert_allclose(euler_to_rotation(e), r, atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(rotation_vectors)
def test_rotation_vectors_match_the_reference(w):
    np.testing.assert_allclose(rotation_vector_to_matrix(w), ref.rotation_vector_to_matrix(w), atol=1e-12)
    r = ref.rotation_vector_to_matrix(w)
    np.testing.assert_allclose(rotation_matrix_to_vector(r), ref.rotation_matrix_to_vector(r), atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(motions(), st.integers(0, 2**31 - 1), st.booleans())
def test_nearest_rotation_matches_the_reference(m, seed, mirrored):
    noisy = m.rotation + 1e-3 * np.random.default_rng(seed).normal(size=(3, 3))
    if mirrored:  # a reflection: both must still return a proper rotation, the same one
        noisy = noisy @ np.diag([1.0, 1.0, -1.0])
    np.testing.assert_allclose(nearest_rotation(noisy), ref.nearest_rotation(noisy), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(motions(), st.integers(0, 2**31 - 1))
def test_fit_rigid_matches_the_reference_with_noise_and_weights(m, seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(scale=50.0, size=(8, 3))
    dst = m.apply(src) + rng.normal(scale=2.0, size=src.shape)
    w = rng.uniform(0.1, 2.0, size=len(src))
    np.testing.assert_allclose(fit_rigid(src, dst, weights=w).matrix, ref.fit_rigid(src, dst, weights=w), atol=1e-7)
    np.testing.assert_allclose(fit_rigid(src, dst).matrix, ref.fit_rigid(src, dst), atol=1e-7)


def test_fit_rigid_reflection_guard_matches_the_reference():
    src = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, 0]])
    dst = src * np.array([1, 1, -1])
    np.testing.assert_allclose(fit_rigid(src, dst).matrix, ref.fit_rigid(src, dst), atol=1e-9)


def test_fwhm_and_sigma_are_one_conversion():
    from gcomreg.geometry import Collimator, fwhm_to_sigma, sigma_to_fwhm

    # The half maximum of exp(-x²/2σ²) is at x = σ·sqrt(2 ln 2): FWHM = 2 of those.
    sigma = 3.0
    half = sigma * np.sqrt(2.0 * np.log(2.0))
    assert np.exp(-(half**2) / (2 * sigma**2)) == pytest.approx(0.5)
    assert float(sigma_to_fwhm(sigma)) == pytest.approx(2 * half)
    assert float(fwhm_to_sigma(sigma_to_fwhm(sigma))) == pytest.approx(sigma)
    c = Collimator()
    assert float(c.sigma_mm(100.0)) == pytest.approx(float(c.fwhm_mm(100.0)) / (2 * np.sqrt(2 * np.log(2))))
