"""Resampling: direction, sub-lattices, explicit matrices equal the ndimage path, adjoints."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.motion import RigidMotion
from gcomreg.resample import interpolation_matrix, resample, resample_onto, resample_volume, voxel_map
from tests.helpers.phantoms import blob_phantom, grid_affine


def test_translation_by_whole_voxels_is_exact():
    rng = np.random.default_rng(1)
    a = grid_affine((12, 12, 12), 2.0)
    mov = rng.random((12, 12, 12), dtype=np.float32)
    # moving(M x) = reference(x): with M = +4 mm along x (2 voxels), reference[i] = moving[i + 2].
    m = RigidMotion.from_translation((4.0, 0.0, 0.0))
    out = resample_volume(mov, moving_affine=a, reference_shape=(12, 12, 12), reference_affine=a, motion=m)
    np.testing.assert_allclose(out[:-2], mov[2:], atol=1e-6)
    assert np.all(out[-2:] == 0)


def test_brings_moving_back_onto_reference():
    truth = RigidMotion.from_euler((3.0, 10.0, -4.0), translation_mm=(5.0, -3.0, 2.0))
    ref = blob_phantom((40, 40, 40))
    mov = blob_phantom((40, 40, 40), motion=truth)
    back = resample_onto(mov, ref, motion=truth, interp="cubic")
    wrong = resample_onto(mov, ref, motion=truth.inverse(), interp="cubic")
    peak = ref.data.max()
    assert np.abs(back - ref.data).max() < 0.05 * peak
    assert np.abs(wrong - ref.data).max() > 0.5 * peak


@pytest.mark.parametrize("stride", [2, 3, 4])
def test_stride_is_an_exact_sub_lattice(stride):
    rng = np.random.default_rng(2)
    img = rng.random((21, 18, 17), dtype=np.float32)
    vm = voxel_map(
        reference_affine=np.eye(4),
        moving_affine=np.eye(4),
        motion=RigidMotion.from_euler((4, -3, 7), translation_mm=(0.3, -0.7, 1.1)),
    )
    full = resample(img, vm, output_shape=img.shape, interp="linear")
    sub = resample(img, vm, output_shape=img.shape, interp="linear", stride=stride)
    np.testing.assert_allclose(sub, full[::stride, ::stride, ::stride], atol=1e-6)


def test_threads_do_not_change_the_result():
    rng = np.random.default_rng(3)
    img = rng.random((30, 20, 10), dtype=np.float32)
    vm = voxel_map(reference_affine=np.eye(4), moving_affine=np.eye(4), motion=RigidMotion.from_euler((1, 2, 3)))
    for interp in ("linear", "cubic"):
        a = resample(img, vm, output_shape=img.shape, interp=interp, threads=1)
        b = resample(img, vm, output_shape=img.shape, interp=interp, threads=3)
        np.testing.assert_array_equal(a, b)


def test_linear_matrix_equals_ndimage_path():
    rng = np.random.default_rng(4)
    img = rng.random((14, 13, 12), dtype=np.float32)
    vm = voxel_map(
        reference_affine=np.eye(4),
        moving_affine=np.eye(4),
        motion=RigidMotion.from_euler((8, -5, 12), translation_mm=(0.4, 1.3, -0.8), center_mm=(6, 6, 6)),
    )
    w = interpolation_matrix(input_shape=img.shape, output_shape=img.shape, vmap=vm, interp="linear")
    via_matrix = (w @ img.ravel()).reshape(img.shape)
    via_ndimage = resample(img, vm, output_shape=img.shape, interp="linear")
    np.testing.assert_allclose(via_matrix, via_ndimage, atol=2e-6)


@pytest.mark.parametrize("interp", ["linear", "gaussian"])
def test_matrix_adjoint_dot_product(interp):
    rng = np.random.default_rng(5)
    shape_in, shape_out = (11, 12, 13), (10, 9, 14)
    vm = voxel_map(
        reference_affine=np.eye(4),
        moving_affine=np.eye(4),
        motion=RigidMotion.from_euler((10, 20, -15), translation_mm=(0.5, -1.5, 1.0), center_mm=(5, 5, 6)),
    )
    w = interpolation_matrix(input_shape=shape_in, output_shape=shape_out, vmap=vm, interp=interp)
    x = rng.random(np.prod(shape_in))
    y = rng.random(np.prod(shape_out))
    lhs = float(np.dot(w @ x, y))
    rhs = float(np.dot(x, w.T @ y))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)


def test_gaussian_interpolation_properties():
    # Identity motion: the kernel centred on a voxel gives weights exp(-1/(2 s^2)) to neighbours.
    img = np.zeros((9, 9, 9), np.float32)
    img[4, 4, 4] = 1.0
    vm = voxel_map(reference_affine=np.eye(4), moving_affine=np.eye(4))
    out = resample(img, vm, output_shape=img.shape, interp="gaussian", gaussian_sigma_vox=0.5)
    w1 = np.exp(-1 / (2 * 0.25))
    norm = (1 + 2 * w1) ** 3
    assert out[4, 4, 4] == pytest.approx(1 / norm, rel=1e-5)
    assert out[5, 4, 4] == pytest.approx(w1 / norm, rel=1e-5)
    assert out.sum() == pytest.approx(1.0, rel=1e-5)  # a unit impulse keeps its mass
    # A constant image stays constant away from the border (normalised weights).
    const = np.full((9, 9, 9), 3.0, np.float32)
    vm2 = voxel_map(
        reference_affine=np.eye(4),
        moving_affine=np.eye(4),
        motion=RigidMotion.from_euler((0, 0, 10), translation_mm=(0.3, 0.2, 0.1), center_mm=(4, 4, 4)),
    )
    moved = resample(const, vm2, output_shape=const.shape, interp="gaussian")
    np.testing.assert_allclose(moved[2:-2, 2:-2, 2:-2], 3.0, rtol=1e-5)


def test_unknown_interpolation():
    with pytest.raises(ValueError, match="unknown interpolation"):
        resample(
            np.zeros((4, 4, 4), np.float32),
            voxel_map(reference_affine=np.eye(4), moving_affine=np.eye(4)),
            output_shape=(4, 4, 4),
            interp="sinc",
        )


def test_center_of_mass_is_the_weighted_mean_of_voxel_centres():
    # By hand: two voxels, weights 1 and 3, on an oblique grid; a negative voxel weighs nothing.
    from gcomreg.errors import InputError
    from gcomreg.motion import RigidMotion
    from gcomreg.volume import Volume, center_of_mass_mm, voxel_to_world

    affine = RigidMotion.from_euler((10, -20, 30), translation_mm=(5, -7, 2)).matrix @ np.diag([2.0, 3.0, 4.0, 1.0])
    data = np.zeros((4, 5, 6), np.float32)
    data[1, 2, 3], data[3, 0, 5], data[0, 4, 0] = 1.0, 3.0, -2.0
    want = (voxel_to_world(affine, [1, 2, 3]) + 3 * voxel_to_world(affine, [3, 0, 5])) / 4
    np.testing.assert_allclose(center_of_mass_mm(Volume(data, affine)), want, atol=1e-9)
    with pytest.raises(InputError, match="the phantom holds no activity"):
        center_of_mass_mm(Volume(-np.abs(data), affine), what="phantom")
