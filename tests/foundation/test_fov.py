"""The field of view as data (issue 22): where an image was measured, and estimators that use
only what both fields of view see."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scipy import ndimage as ndi

from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.overlap import FovSmoother, overlap_mask, overlap_weights, support_weights
from gcomreg.fov import FieldOfView, acquisition_fov
from gcomreg.geometry import image_affine
from gcomreg.io.images import read_fov_mask, read_volume, write_image
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.simulate.acquisition import acquisition_geometry, measured_detector
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine
from tests.helpers.reference_refine import full_grid_refine

MOTION = RigidMotion.from_euler((4.0, -6.0, 3.0), translation_mm=(3.0, -2.0, 4.0))


# ---------------------------------------------------------------------- the type
def test_a_field_of_view_is_a_cylinder_an_axial_range_and_a_mask():
    fov = FieldOfView(radius_mm=10.0, center_xy_mm=(1.0, 0.0), z_range_mm=(-5.0, 5.0))
    pts = np.array([[10.9, 0.0, 0.0], [11.1, 0.0, 0.0], [1.0, 0.0, 5.1], [1.0, 0.0, -5.0]])
    assert fov.contains(pts).tolist() == [True, False, False, True]
    assert FieldOfView.from_dict(json.loads(json.dumps(fov.as_dict()))) == fov
    mask = np.zeros((4, 4, 4), bool)
    mask[1:3, 1:3, 1:3] = True
    m = FieldOfView(mask=mask, mask_affine=np.eye(4))
    assert m.contains(np.array([[1.4, 2.0, 1.0], [0.0, 0.0, 0.0], [9.0, 9.0, 9.0]])).tolist() == [True, False, False]
    assert FieldOfView().is_unbounded
    small = fov.shrunk(2.0)
    assert small is not None and small.radius_mm == 8.0 and small.z_range_mm == (-3.0, 3.0)
    assert fov.shrunk(6.0) is None


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"radius_mm": -1.0}, "radius"),
        ({"radius_mm": float("nan")}, "radius"),
        ({"z_range_mm": (3.0, 3.0)}, "axial range"),
        ({"mask": np.zeros((2, 2, 2), bool), "mask_affine": np.eye(4)}, "no voxel inside"),
        ({"mask": np.ones((2, 2, 2), bool)}, "needs its affine"),
    ],
)
def test_bad_fields_of_view_are_refused(kwargs, message):
    with pytest.raises(InputError, match=message):
        FieldOfView(**kwargs)


def test_a_reconstruction_is_measured_inside_the_orbit_and_the_detector_less_the_blur():
    g = acquisition_geometry(n_u=64, n_v=32, bin_mm=6.25, n_views=60, arc_deg=180, radius_mm=250.0)
    fov = acquisition_fov(g)
    blur = g.collimator.fwhm_mm(250.0)
    assert fov.radius_mm == pytest.approx(200.0 - blur)
    assert fov.z_range_mm == pytest.approx((-100.0 + blur, 100.0 - blur))
    close = acquisition_geometry(n_u=64, n_v=32, bin_mm=6.25, n_views=60, arc_deg=180, radius_mm=150.0)
    assert acquisition_fov(close).radius_mm == pytest.approx(150.0 - close.collimator.fwhm_mm(150.0))


def test_the_measured_detector_keeps_the_grid_centred():
    assert measured_detector(64, 6.25, axial_fov_mm=150.0) == (64, 24)
    assert measured_detector(63, 6.25, axial_fov_mm=150.0)[1] % 2 == 1
    assert measured_detector(64, 6.25, transaxial_fov_mm=300.0, axial_fov_mm=1e6) == (48, 64)
    with pytest.raises(InputError, match="axial field of view"):
        measured_detector(64, 6.25, axial_fov_mm=-3.0)


# ---------------------------------------------------------------------- on disk
@pytest.mark.parametrize("target", ["image.nii.gz", "image.dcm", "pt/"])
def test_the_field_of_view_survives_nifti_and_dicom(tmp_path, target):
    fov = FieldOfView(radius_mm=26.0, z_range_mm=(-18.5, 18.5))
    vol = Volume(np.random.default_rng(1).random((16, 16, 12)).astype(np.float32), image_affine((16, 16, 12), 4.0), fov)
    opts = {"modality": "PT"} if target.endswith("/") else {}
    write_image(tmp_path / target, vol, **opts)
    back = read_volume(tmp_path / target)
    assert back.fov == fov
    assert np.array_equal(back.fov_mask(), vol.fov_mask())


def test_an_image_without_a_field_of_view_loses_a_stale_one(tmp_path):
    aff = image_affine((8, 8, 8), 4.0)
    write_image(tmp_path / "a.nii.gz", Volume(np.ones((8, 8, 8), np.float32), aff, FieldOfView(radius_mm=10.0)))
    write_image(tmp_path / "a.nii.gz", Volume(np.ones((8, 8, 8), np.float32), aff))
    assert read_volume(tmp_path / "a.nii.gz").fov is None


def test_a_mask_image_is_a_field_of_view(tmp_path):
    aff = image_affine((10, 10, 10), 4.0)
    m = np.zeros((10, 10, 10), np.float32)
    m[2:8, 2:8, 3:7] = 1
    write_image(tmp_path / "mask.nii.gz", Volume(m, aff))
    img = Volume(np.ones((10, 10, 10), np.float32), aff)
    fov = read_fov_mask(tmp_path / "mask.nii.gz", img)
    assert np.array_equal(img.with_fov(fov).fov_mask(), m > 0)
    write_image(tmp_path / "empty.nii.gz", Volume(np.zeros((10, 10, 10), np.float32), aff))
    with pytest.raises(InputError, match="no non-zero voxel"):
        read_fov_mask(tmp_path / "empty.nii.gz", img)


# ---------------------------------------------------------------------- what both see
def test_the_overlap_is_the_samples_both_fields_of_view_see():
    aff = grid_affine((20, 20, 20), 4.0)
    ref = Volume(np.ones((20, 20, 20), np.float32), aff, FieldOfView(z_range_mm=(-20.0, 20.0)))
    shift = RigidMotion.from_translation((0.0, 0.0, 8.0))  # reference z → moving z + 8 mm
    mov = Volume(np.ones((20, 20, 20), np.float32), aff, FieldOfView(z_range_mm=(-20.0, 20.0)))
    valid = overlap_mask(ref, mov, shift)
    z = (aff[:3, :3] @ np.indices((20, 20, 20)).reshape(3, -1) + aff[:3, 3:4])[2].reshape(20, 20, 20)
    assert np.array_equal(valid, (np.abs(z) <= 20.0) & (z + 8.0 <= 20.0))
    w = overlap_weights(ref, mov, shift, shape=ref.shape, affine=ref.affine, margin_vox=1.0)
    assert w.max() == 1.0 and np.all(w[~valid] == 0) and np.all((w > 0) <= valid)
    # the common support: the reference's part the moving field of view sees, partial at the edge
    sup = support_weights(ref, mov, shift)
    assert np.all(sup[~ref.fov_mask()] == 0) and 0 < sup.sum() < ref.fov_mask().sum()


def test_smoothing_inside_a_field_of_view_uses_the_measured_voxels_only():
    aff = grid_affine((24, 24, 24), 4.0)
    img = np.full((24, 24, 24), 5.0, np.float32)
    vol = Volume(img, aff, FieldOfView(radius_mm=30.0, z_range_mm=(-30.0, 30.0)))
    out = FovSmoother(img, vol, max_sigma_vox=2.0).smooth(2.0)
    inside = vol.fov_mask()
    np.testing.assert_allclose(out[inside], 5.0, rtol=1e-4)  # a constant stays constant up to the edge
    assert np.all(out[~inside] == 0)
    plain = ndi.gaussian_filter(np.where(inside, img, 0), 2.0, mode="constant")
    assert plain[inside].min() < 3.0  # zeros beyond the edge would have dimmed it


# ---------------------------------------------------------------------- estimators
def _cut_pair(shape=(36, 36, 36), rows=slice(11, 25)):
    """An object cut by an axial field of view, before and after a motion (the body continues)."""
    ref = blob_phantom(shape, voxel_mm=4.0)
    mov = blob_phantom(shape, voxel_mm=4.0, motion=MOTION)
    out = []
    for v in (ref, mov):
        a = v.affine.copy()
        a[:3, 3] += a[:3, :3] @ np.array([0, 0, rows.start])
        out.append(Volume(np.ascontiguousarray(ndi.gaussian_filter(v.data, 1.0)[:, :, rows]), a))
    return out[0], out[1]


def _object(vol):
    return (vol.affine[:3, :3] @ np.argwhere(vol.data > 0.1 * vol.data.max()).T + vol.affine[:3, 3:4]).T


@pytest.mark.slow
def test_a_truncated_pair_is_refined_to_a_tenth_of_what_the_full_grid_rmsd_gives():
    ref, mov = _cut_pair()
    start = RigidMotion.from_euler((1.5, -1.0, 1.0), translation_mm=(1.0, 1.0, -1.0)) @ MOTION
    pts = _object(ref)
    old = RigidMotion.from_matrix(full_grid_refine(ref, mov, start.matrix), orthonormalize=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        new = estimate_motion(ref, mov, estimation=EstimationSettings(method="pa", refine=True))
    old_err = mean_displacement_mm(old, MOTION, pts)
    new_err = mean_displacement_mm(new.motion, MOTION, pts)
    assert old_err > 0.5  # the content moved out of view pulls the full-grid objective
    assert new_err < 0.1 and rotation_error_deg(new.motion, MOTION) < 0.25  # a 56 mm slab: rotation weakly fixed
    assert new_err < 0.2 * old_err


def test_principal_axes_on_the_common_support_remove_most_of_the_truncation_bias():
    ref, mov = _cut_pair()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(ref, mov, estimation=EstimationSettings(method="pa"))
    assert est.pa is not None and est.pa.support_rounds > 0 and est.pa.whole_image_motion is not None
    pts = _object(ref)
    whole = mean_displacement_mm(est.pa.whole_image_motion, MOTION, pts)
    assert mean_displacement_mm(est.motion, MOTION, pts) < 0.2 * whole


def test_the_cut_is_reported_with_the_bias_it_removed():
    ref, mov = _cut_pair()
    with pytest.warns(MethodWarning, match=r"edge of the field of view cuts the object.*away from it"):
        estimate_motion(ref, mov, estimation=EstimationSettings(method="pa"))


def test_before_a_refinement_gcom_runs_the_papers_search_alone_and_the_refinement_removes_the_bias():
    # The common-support rounds are for GCOM on its own; a refinement over the overlap starts from
    # the paper's search (its own answer on the cut pair: biased) and the warning measures the bias
    # against the refined estimate.
    ref, mov = _cut_pair()
    pts = _object(ref)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MethodWarning)
        alone = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom"))
        refined = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", refine=True))
    assert alone.gcom is not None and refined.gcom is not None
    assert refined.gcom.support_rounds == 0 and refined.gcom.whole_image_motion is None
    start_err = mean_displacement_mm(refined.gcom.motion, MOTION, pts)
    assert mean_displacement_mm(refined.motion, MOTION, pts) < min(0.2 * start_err, 0.2)
    said = [str(w.message) for w in caught if "cuts the object" in str(w.message)]
    assert any("the refinement over the overlap" in s and "(refined)" in s for s in said)


@pytest.mark.parametrize("sharp_is_reference", [True, False])
def test_two_smoothings_of_one_image_are_the_identity(sharp_is_reference):
    # One scan reconstructed twice with different smoothing (truth: no motion), cut by the field
    # of view: the refinement matches the smoothness and finds the identity.
    ref, _ = _cut_pair(rows=slice(6, 30))
    rng = np.random.default_rng(4)
    # measured: the slices 8 mm inside the grid's faces, where the post-filter's zeros do not reach
    half = 0.5 * ref.shape[2] * 4.0 - 8.0
    z0 = float((ref.affine @ [0, 0, (ref.shape[2] - 1) / 2, 1])[2])
    fov = FieldOfView(z_range_mm=(z0 - half, z0 + half))
    sharp = Volume(rng.poisson(ref.data / ref.data.max() * 200.0).astype(np.float32), ref.affine, fov)
    smooth = sharp.with_data(ndi.gaussian_filter(sharp.data, 0.9, mode="constant"))
    a, b = (sharp, smooth) if sharp_is_reference else (smooth, sharp)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(a, b, estimation=EstimationSettings(method="pa", refine=True))
    pts = _object(ref)
    assert rotation_error_deg(est.motion, RigidMotion.identity()) < 0.05
    assert mean_displacement_mm(est.motion, RigidMotion.identity(), pts) < 0.1
