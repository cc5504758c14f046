"""GCOM points and the GCOM motion search (Feng et al. 2006, eqs. 1–3)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import ndimage as ndi

from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate import gcom as gcom_mod
from gcomreg.estimate.common import SmoothingBank, gaussian_kernel_1d
from gcomreg.estimate.gcom import DEFAULT_SIGMAS_VOX, estimate_gcom, gcom_points, scoring_strides
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.volume import Volume, grid_points_mm
from tests.helpers.phantoms import blob_phantom, grid_affine, noisy
from tests.helpers.reference_gcom import is_cut, plain_points, plain_search


def object_points(vol):
    return grid_points_mm(vol, vol.data > 0.05 * vol.data.max())


def test_default_sigma_grid_is_the_papers():
    assert DEFAULT_SIGMAS_VOX == tuple(0.5 * i for i in range(12))
    assert DEFAULT_SIGMAS_VOX[-1] == 5.5


def test_centre_of_mass_of_a_single_voxel_and_known_points():
    a = grid_affine((9, 9, 9), 2.0, oblique_deg=(10, 0, 30))
    d = np.zeros((9, 9, 9), np.float32)
    d[2, 3, 7] = 1.0
    d[6, 3, 7] = 1.0  # two equal masses: every power gives the midpoint
    d[6, 3, 7] = 3.0  # unequal: p_n = (1 * x1 + 3^n * x2) / (1 + 3^n)
    p = gcom_points(Volume(d, a), n_powers=5)
    x1 = a[:3, :3] @ [2, 3, 7] + a[:3, 3]
    x2 = a[:3, :3] @ [6, 3, 7] + a[:3, 3]
    for n in range(1, 6):
        expect = (x1 + 3.0**n * x2) / (1 + 3.0**n)
        np.testing.assert_allclose(p[n - 1], expect, atol=1e-6)


def test_points_move_with_the_object(true_motion):
    # Eq. (2): the generalized centre-of-mass points are co-moving (up to sampling of the object).
    ref = blob_phantom((56, 56, 56), voxel_mm=3.5)
    mov = blob_phantom((56, 56, 56), voxel_mm=3.5, motion=true_motion)
    for s in (0.0, 2.0):
        pr = gcom_points(ref, sigma_vox=s)
        pm = gcom_points(mov, sigma_vox=s)
        np.testing.assert_allclose(true_motion.apply(pr), pm, atol=0.05)


def test_fft_presmoothing_equals_ndimage_constant_mode():
    rng = np.random.default_rng(7)
    img = rng.random((23, 19, 17)).astype(np.float32)
    bank = SmoothingBank(img, max_sigma_vox=3.0)
    for s in (0.5, 1.5, 3.0):
        ref = ndi.gaussian_filter(img.astype(np.float64), s, mode="constant", cval=0.0, truncate=4.0)
        np.testing.assert_allclose(bank.smooth(s), ref, atol=2e-6)
    np.testing.assert_allclose(gaussian_kernel_1d(1.0).sum(), 1.0)


def test_points_match_the_plain_implementation():
    """Whole inside the grid (zeros beyond it), and cut by it (smoothing normalised inside)."""
    whole = noisy(blob_phantom((32, 30, 28)), peak_counts=30, seed=3)
    cut = whole.with_data(np.ascontiguousarray(whole.data[6:, :, 5:]))
    assert not is_cut(whole.data) and is_cut(cut.data)
    for vol, is_cut_ in ((whole, False), (cut, True)):
        for s in (0.0, 1.0, 4.5):
            np.testing.assert_allclose(
                gcom_points(vol, sigma_vox=s), plain_points(vol.data, vol.affine, sigma=s, cut=is_cut_), atol=1e-4
            )


def test_scoring_rounds():
    assert scoring_strides((128, 128, 128)) == [4, 2, 1]
    assert scoring_strides((64, 64, 64)) == [2, 1]
    assert scoring_strides((40, 40, 40)) == [1]


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "min_coarse"), [(11, None), (13, 4096)])
def test_fast_search_picks_what_the_exhaustive_search_picks(true_motion, seed, min_coarse, monkeypatch):
    """The chosen candidate's full-grid RMSD is within 1% of the best of all 120 (plain search)."""
    if min_coarse is not None:  # force three rounds (4x, 2x, full) on a 64^3 pair
        monkeypatch.setattr(gcom_mod, "MIN_COARSE_VOXELS", min_coarse)
    shape = (64, 64, 64)
    ref = noisy(blob_phantom(shape, voxel_mm=3.0), peak_counts=40, seed=seed)
    mov = noisy(blob_phantom(shape, voxel_mm=3.0, motion=true_motion), peak_counts=40, seed=seed + 100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        fast = estimate_gcom(ref, mov)
    plain = plain_search(ref.data, ref.affine, mov.data, mov.affine, sigmas=DEFAULT_SIGMAS_VOX)
    assert len(plain) == 120
    best = plain[0][0]
    assert fast.rmsd <= 1.01 * best, (fast.rmsd, best, fast.sigma_vox, fast.powers, plain[:3])
    # The RMSD gcomreg reports is the real full-grid RMSD of its choice.
    chosen = next(r for r in plain if r[1] == fast.sigma_vox and r[2] == fast.powers)
    assert fast.rmsd == pytest.approx(chosen[0], rel=1e-4)


def test_exhaustive_flag_scores_everything(smooth_pair):
    ref, mov = smooth_pair
    res = estimate_gcom(ref, mov, sigmas_vox=(0.0, 2.0), exhaustive=True)
    assert res.n_scored_full == 20
    assert all(np.isfinite(c.rmsd) for c in res.candidates)


@pytest.mark.parametrize(("points", "peak_counts"), [("best3", None), ("all", None), ("best3", 5000)])
@pytest.mark.slow
def test_recovers_known_motion(true_motion, points, peak_counts):
    """GCOM within 1 degree and 1 mm mean displacement: noise-free, and with Poisson noise.

    (GCOM is noise-sensitive, as the paper found: at a peak of 200 counts per voxel this
    phantom gives about 2 degrees, while principal axes stay under 0.3 degrees.)
    """
    ref = blob_phantom((48, 48, 48))
    mov = blob_phantom((48, 48, 48), motion=true_motion)
    if peak_counts:
        ref = noisy(ref, peak_counts=peak_counts, seed=21)
        mov = noisy(mov, peak_counts=peak_counts, seed=22)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", points=points))
    err = motion_error(est.motion, true_motion, points_mm=object_points(ref), center_mm=est.center_mm)
    assert err.rotation_error_deg < 1.0
    assert err.mean_displacement_error_mm < 1.0
    assert est.rmsd < 0.5 * est.rmsd_unmoved
    if points == "all":
        assert est.gcom is not None and est.gcom.powers == (1, 2, 3, 4, 5)


def test_oblique_and_flipped_grids_give_world_motion(true_motion):
    shape = (44, 44, 44)
    a_ref = grid_affine(shape, 4.0, oblique_deg=(0, 0, 20))
    a_mov = grid_affine(shape, 4.0, flip=True)
    ref = blob_phantom(shape, affine=a_ref)
    mov = blob_phantom(shape, affine=a_mov, motion=true_motion)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom"))
    err = motion_error(est.motion, true_motion, points_mm=object_points(ref), center_mm=est.center_mm)
    assert err.rotation_error_deg < 1.0 and err.mean_displacement_error_mm < 1.0


def test_binary_image_is_refused_with_advice():
    a = grid_affine((20, 20, 20), 4.0)
    d = np.zeros((20, 20, 20), np.float32)
    d[5:12, 6:15, 4:9] = 1.0
    vol = Volume(d, a)
    with pytest.raises(InputError, match=r"binary.*--method pa"):
        estimate_gcom(vol, vol)


def test_symmetric_object_warns():
    shape = (40, 40, 40)
    a = grid_affine(shape, 4.0)
    ijk = np.indices(shape).reshape(3, -1).T
    w = ijk @ a[:3, :3].T + a[:3, 3]

    def body(x):
        r2 = x[:, 0] ** 2 + x[:, 1] ** 2
        return np.exp(-r2 / 800.0 - x[:, 2] ** 2 / 3200.0) + 2 * np.exp(-(r2 + (x[:, 2] - 20) ** 2) / 128.0)

    m = RigidMotion.from_euler((0, 10, 0), translation_mm=(3, 0, 0))
    ref = Volume(body(w).reshape(shape).astype(np.float32), a)
    mov = Volume(body(m.inverse().apply(w)).reshape(shape).astype(np.float32), a)
    with pytest.warns(MethodWarning, match="nearly collinear"):
        estimate_gcom(ref, mov)


def test_asymmetric_object_does_not_warn(smooth_pair):
    ref, mov = smooth_pair
    with warnings.catch_warnings():
        warnings.simplefilter("error", MethodWarning)
        estimate_gcom(ref, mov, sigmas_vox=(0.0, 1.0, 2.0))


def test_border_and_negative_values_warn(smooth_pair):
    ref, mov = smooth_pair
    d = ref.data.copy()
    d[0, :, :] = d.max()  # object touching the edge of the field of view
    with pytest.warns(MethodWarning, match="edge of the field of view"):
        estimate_motion(ref.with_data(d), mov, estimation=EstimationSettings(method="pa"))
    n = mov.data.copy()
    n[10:14, 10:14, 10:14] = -0.2
    with pytest.warns(MethodWarning, match="negative voxels"):
        estimate_motion(ref, mov.with_data(n), estimation=EstimationSettings(method="gcom", sigmas_vox=(0.0, 1.0)))


def test_bad_inputs(smooth_pair):
    ref, mov = smooth_pair
    zero = ref.with_data(np.zeros(ref.shape, np.float32))
    with pytest.raises(InputError, match="no positive voxel"):
        estimate_motion(zero, mov)
    other = Volume(mov.data, grid_affine(mov.shape, 5.0))
    with pytest.raises(InputError, match="different voxel sizes"):
        estimate_motion(ref, other)
    with pytest.raises(InputError, match="at least three powers"):
        estimate_gcom(ref, mov, n_powers=2)
    with pytest.raises(InputError, match="unknown method"):
        estimate_motion(ref, mov, estimation=EstimationSettings(method="icp"))


def test_different_grids_with_equal_voxels_are_resampled(true_motion):
    # Moving image on a shifted, rotated grid of the same voxel size: motion is still in world mm.
    ref = blob_phantom((44, 44, 44))
    a_mov = grid_affine((40, 46, 44), 4.0, oblique_deg=(0, 15, 0))
    a_mov[:3, 3] += (6.0, -4.0, 2.0)
    mov = blob_phantom((40, 46, 44), affine=a_mov, motion=true_motion)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MethodWarning)
        est = estimate_motion(ref, mov, estimation=EstimationSettings(method="pa"))
    err = motion_error(est.motion, true_motion, points_mm=object_points(ref), center_mm=est.center_mm)
    assert err.mean_displacement_error_mm < 1.0
