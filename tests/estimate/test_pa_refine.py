"""Principal axes (paper eqs. 4–6) and the intensity refinement (beyond the paper)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.gcom import RmsdScorer
from gcomreg.estimate.principal_axes import estimate_principal_axes, match_axes, principal_axes
from gcomreg.estimate.refine import refine_motion
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion, euler_to_rotation
from gcomreg.volume import Volume, grid_points_mm
from tests.helpers.phantoms import blob_phantom, grid_affine, noisy


def object_points(vol):
    return grid_points_mm(vol, vol.data > 0.05 * vol.data.max())


def ellipsoid(shape, semi_axes_mm, *, motion=None, voxel_mm=4.0):
    a = grid_affine(shape, voxel_mm)
    ijk = np.indices(shape).reshape(3, -1).T
    w = ijk @ a[:3, :3].T + a[:3, 3]
    if motion is not None:
        w = motion.inverse().apply(w)
    q = (w / np.asarray(semi_axes_mm)) ** 2
    return Volume(np.exp(-q.sum(axis=1)).reshape(shape).astype(np.float32), a)


def test_inertia_axes_of_an_aligned_ellipsoid():
    vol = ellipsoid((40, 40, 40), (40.0, 25.0, 15.0))
    ax = principal_axes(vol)
    # The image is float32 and its rows are reduced by a float32 BLAS product, whose rounding
    # depends on the CPU's kernel (seen: -1.2e-6 mm on AMD EPYC, 0 on Intel Xeon): a few float32
    # ulps of the 80 mm extent, so 1e-5 mm, not 1e-6.
    np.testing.assert_allclose(ax.center_mm, 0.0, atol=1e-5)
    # Largest extent along x -> smallest moment of inertia about x.
    assert abs(ax.axes[:, 0] @ [1, 0, 0]) > 0.999
    assert abs(ax.axes[:, 2] @ [0, 0, 1]) > 0.999


def test_match_axes_right_handed_and_within_90_degrees():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        p, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        e, f = match_axes(q, p)
        assert np.linalg.det(e) == pytest.approx(1.0) and np.linalg.det(f) == pytest.approx(1.0)
        assert e[:, 0] @ f[:, 0] >= 0 and e[:, 1] @ f[:, 1] >= 0


def test_rotation_maps_axes(true_motion):
    ref = blob_phantom((48, 48, 48))
    mov = blob_phantom((48, 48, 48), motion=true_motion)
    res = estimate_principal_axes(ref, mov)
    e, f = match_axes(res.reference_axes.axes, res.moving_axes.axes)
    np.testing.assert_allclose(res.motion.rotation @ e, f, atol=1e-9)  # eq. 6


def test_pa_recovers_known_motion(true_motion):
    ref = noisy(blob_phantom((48, 48, 48)), peak_counts=200, seed=31)
    mov = noisy(blob_phantom((48, 48, 48), motion=true_motion), peak_counts=200, seed=32)
    est = estimate_motion(ref, mov, estimation=EstimationSettings(method="pa"))
    err = motion_error(est.motion, true_motion, points_mm=object_points(ref), center_mm=est.center_mm)
    assert err.rotation_error_deg < 1.0 and err.mean_displacement_error_mm < 1.0
    np.testing.assert_allclose(
        est.motion.translation_mm(est.center_mm),
        est.pa.moving_axes.center_mm - est.pa.reference_axes.center_mm,
        atol=1e-9,
    )


def test_degenerate_eigenvalues_warn():
    m = RigidMotion.from_euler((0, 0, 20))
    ref = ellipsoid((40, 40, 40), (30.0, 30.2, 15.0))  # nearly a body of revolution about z
    mov = ellipsoid((40, 40, 40), (30.0, 30.2, 15.0), motion=m)
    with pytest.warns(MethodWarning, match="nearly degenerate"):
        estimate_principal_axes(ref, mov)


@pytest.mark.parametrize(("shape", "voxel_mm", "interp"), [(64, 3.0, "linear"), (48, 4.0, "cubic")])
@pytest.mark.slow
def test_refine_reaches_a_tenth_of_a_degree_and_millimetre(true_motion, shape, voxel_mm, interp):
    # (With trilinear interpolation on 4 mm voxels, interpolating this phantom's small blobs
    # moves the minimum of the objective itself by about 0.1 degree.)
    ref = blob_phantom((shape,) * 3, voxel_mm=voxel_mm)
    mov = blob_phantom((shape,) * 3, voxel_mm=voxel_mm, motion=true_motion)
    start = RigidMotion.from_euler((1.5, 1.0, -1.0), translation_mm=(1.5, -1.0, 1.0)) @ true_motion
    res = refine_motion(ref, mov, start, sigma_vox=1.0, interp=interp)
    err = motion_error(res.motion, true_motion, points_mm=object_points(ref), center_mm=(0, 0, 0))
    assert err.rotation_error_deg < 0.1, err
    assert err.mean_displacement_error_mm < 0.1, err
    assert all(end <= start for start, end in res.level_objectives) and res.improved
    assert res.objective_end < res.objective_start


@pytest.mark.slow
def test_gcom_plus_refine_is_accurate_and_no_worse(true_motion, smooth_pair):
    # Cubic interpolation: with trilinear, this phantom's 4 mm voxels bias the minimum of
    # eq. (3) itself by about 0.16 degrees.
    ref, mov = smooth_pair
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        plain = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", interp="cubic"))
        refined = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", refine=True, interp="cubic"))
    pts = object_points(ref)
    e0 = motion_error(plain.motion, true_motion, points_mm=pts, center_mm=plain.center_mm)
    e1 = motion_error(refined.motion, true_motion, points_mm=pts, center_mm=refined.center_mm)
    assert e1.rotation_error_deg < 0.1 and e1.mean_displacement_error_mm < 0.1
    assert e1.mean_displacement_error_mm <= e0.mean_displacement_error_mm + 0.01
    assert refined.refine is not None
    assert refined.refine.objective_end <= refined.refine.objective_start
    assert refined.method == "gcom+refine"


@pytest.mark.parametrize("seed", [41, 42])
def test_refine_never_returns_a_worse_objective(true_motion, seed):
    ref = noisy(blob_phantom((40, 40, 40)), peak_counts=20, seed=seed)
    mov = noisy(blob_phantom((40, 40, 40), motion=true_motion), peak_counts=20, seed=seed + 1)
    scorer = RmsdScorer(ref, mov)
    for start in (true_motion, RigidMotion.from_euler((0, 4, 0)) @ true_motion):
        res = refine_motion(ref, mov, start, sigma_vox=1.0)
        assert res.objective_end <= res.objective_start
        assert res.rmsd_start == pytest.approx(scorer.score(start), rel=1e-6)
        assert res.rmsd_end == pytest.approx(scorer.score(res.motion), rel=1e-6)
        if not res.improved:
            assert res.motion is start


@pytest.mark.slow
def test_refine_reports_eq3_at_its_result_and_never_a_worse_objective(true_motion, smooth_pair):
    # Trilinear on 4 mm voxels: the start is (near) the minimum of eq. (3) itself.
    ref, mov = smooth_pair
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", refine=True))
    assert est.refine is not None
    assert est.refine.objective_end <= est.refine.objective_start
    assert est.rmsd == pytest.approx(est.refine.rmsd_end * est.intensity_scale)  # the refinement works on scaled images


def test_refine_with_plain_rmsd_objective(true_motion, smooth_pair):
    ref, mov = smooth_pair
    start = RigidMotion.from_euler((0, 1.0, 0), translation_mm=(1.0, 0, 0)) @ true_motion
    res = refine_motion(ref, mov, start, sigma_vox=0.0, levels=(2, 1))
    # with sigma 0 the objective is eq. (3) over the overlap (tapered at its edge); the reported
    # RMSD is eq. (3) over the overlap itself, as the GCOM search scores it
    assert res.objective_end <= res.objective_start
    assert res.rmsd_end == pytest.approx(RmsdScorer(ref, mov).score(res.motion), rel=1e-6)
    err = motion_error(res.motion, true_motion, points_mm=object_points(ref), center_mm=(0, 0, 0))
    assert err.rotation_error_deg < 0.2


def test_euler_helper_sanity():
    assert np.allclose(euler_to_rotation((0, 0, 0)), np.eye(3))


def test_default_levels():
    from gcomreg.estimate.refine import default_levels

    assert default_levels((128, 128, 128)) == (4, 2)
    assert default_levels((64, 64, 64)) == (4, 2, 1)
    assert default_levels((40, 40, 40)) == (2, 1)
    assert default_levels((12, 12, 12)) == (1,)
