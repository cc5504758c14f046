"""Fixed-point helpers: motions as 6-vectors and Anderson acceleration."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcomreg.fixedpoint import anderson as _anderson
from gcomreg.fixedpoint import motion_from_vector, motion_vector
from gcomreg.motion import RigidMotion


def test_anderson_solves_a_slow_linear_fixed_point():
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    a = q @ np.diag([0.95, 0.9, 0.8, 0.5, 0.3, 0.1]) @ q.T  # contraction rates up to 0.95
    fixed = rng.normal(size=6)

    def g(p):
        return fixed + a @ (p - fixed)

    ps, gs = [np.zeros(6)], [g(np.zeros(6))]
    for _ in range(8):
        nxt = _anderson(ps, gs, memory=6)
        ps.append(nxt)
        gs.append(g(nxt))
    plain = np.zeros(6)
    for _ in range(9):
        plain = g(plain)
    assert np.linalg.norm(ps[-1] - fixed) < 0.02 * np.linalg.norm(fixed)
    assert np.linalg.norm(plain - fixed) > 10 * np.linalg.norm(ps[-1] - fixed)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(-30, 30), min_size=3, max_size=3),
    st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3),
)
def test_motion_vectors_round_trip(euler_deg: list[float], t_mm: list[float], c_mm: list[float]) -> None:
    m = RigidMotion.from_euler(euler_deg, translation_mm=t_mm, center_mm=c_mm)
    v = motion_vector(m, c_mm)
    np.testing.assert_allclose(v[3:], t_mm, atol=1e-9)
    back = motion_from_vector(v, c_mm)
    np.testing.assert_allclose(back.matrix, m.matrix, atol=1e-9)
