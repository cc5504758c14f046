"""Estimators over the whole range of image scales: every answer right, or refused with a clear message.

Issue 25 ("Numerical range"): an image multiplied by 1e20 once gave a NaN translation under
``--refine``, and one of subnormal values (×1e-40) made GCOM's SVD fail. Both images are now
divided by the reference's scale first (:class:`gcomreg.estimate.prepared.PreparedReference`),
which leaves the motion unchanged; values float32 has already lost are refused.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.prepared import PreparedReference
from gcomreg.motion import RigidMotion, mean_displacement_mm
from tests.helpers.phantoms import blob_phantom

MOTION = RigidMotion.from_euler((3.0, -2.0, 4.0), translation_mm=(4.0, -3.0, 2.0))
SCALES = (1e-40, 1e-38, 1e-33, 1e-20, 1e-6, 1.0, 1e6, 1e20, 1e30)


@pytest.fixture(scope="module")
def pair():
    return blob_phantom((28, 28, 28)), blob_phantom((28, 28, 28), motion=MOTION)


@pytest.fixture(scope="module")
def at_scale_one(pair):
    ref, mov = pair
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        return {
            m: estimate_motion(ref, mov, estimation=EstimationSettings(method=m, sigmas_vox=(0.0, 1.0)))
            for m in ("gcom", "pa")
        }


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("method", ["gcom", "pa"])
def test_every_scale_gives_the_same_motion_or_a_clear_refusal(pair, at_scale_one, scale, method):
    ref, mov = pair
    r, m = ref.with_data(ref.data * np.float32(scale)), mov.with_data(mov.data * np.float32(scale))
    pts = ref.affine[:3, :3] @ np.indices((2, 2, 2)).reshape(3, -1) * 27 + ref.affine[:3, 3:4]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MethodWarning)
            est = estimate_motion(r, m, estimation=EstimationSettings(method=method, sigmas_vox=(0.0, 1.0)))
    except InputError as exc:
        assert scale < 1e-30, f"refused at scale {scale:g}: {exc}"
        assert "too small to compute with" in str(exc)
        return
    base = at_scale_one[method]
    # the same motion to a few µm: the scaled image rounds to other float32 values (about 1e-7)
    assert mean_displacement_mm(est.motion, base.motion, pts.T) < 5e-3
    assert est.rmsd == pytest.approx(base.rmsd * scale, rel=1e-3)
    assert np.isfinite(est.relative_rmsd) and est.relative_rmsd == pytest.approx(base.relative_rmsd, rel=1e-3)


def test_refine_at_the_extremes_of_the_range(pair):
    ref, mov = pair
    for scale in (1e-30, 1e30):
        r, m = ref.with_data(ref.data * np.float32(scale)), mov.with_data(mov.data * np.float32(scale))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MethodWarning)
            est = estimate_motion(r, m, estimation=EstimationSettings(method="pa", refine=True))
        assert np.all(np.isfinite(est.motion.matrix))
        assert est.refine is not None and np.isfinite(est.details()["refine"]["objective_end"])


def test_images_of_wildly_different_scale_and_non_finite_values_are_refused(pair):
    ref, mov = pair
    with pytest.raises(InputError, match="differ in scale"):
        PreparedReference(ref.with_data(ref.data * np.float32(1e-10))).moving(
            mov.with_data(mov.data * np.float32(1e10))
        )
    bad = ref.data.copy()
    bad[3, 3, 3] = np.inf
    with pytest.raises(InputError, match="NaN or infinite"):
        PreparedReference(ref.with_data(bad))


def test_the_reference_side_is_kept_for_the_next_image_and_changes_nothing(pair):
    from gcomreg.estimate.prepared import prepared

    ref, mov = pair
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        first = estimate_motion(
            ref, mov, estimation=EstimationSettings(method="gcom", refine=True, sigmas_vox=(0.0, 1.0))
        )
        again = estimate_motion(
            ref, mov, estimation=EstimationSettings(method="gcom", refine=True, sigmas_vox=(0.0, 1.0))
        )
        fresh = estimate_motion(
            ref.with_data(ref.data.copy()),
            mov,
            estimation=EstimationSettings(method="gcom", refine=True, sigmas_vox=(0.0, 1.0)),
        )
    assert prepared(ref) is prepared(ref)
    assert np.array_equal(first.motion.matrix, again.motion.matrix)
    assert np.array_equal(first.motion.matrix, fresh.motion.matrix)
