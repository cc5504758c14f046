"""The dynamic brain phantom (gcomreg.simulate.brain_phantom): frame times, counts that the images give back,
early frames blood-dominated and late frames uptake-dominated, the neck cut by the grid, poses."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.errors import InputError
from gcomreg.estimate.frames import frame_counts
from gcomreg.geometry import image_affine
from gcomreg.motion import RigidMotion
from gcomreg.simulate.brain_phantom import (
    BRAIN_REGIONS,
    DEFAULT_PROTOCOL,
    frame_times,
    head_motion,
    plasma_input,
    region_fractions,
    simulate_brain_pet,
)

SHORT = ((2, 30.0), (2, 300.0))


def test_default_protocol_is_30_frames_from_10_s_to_5_min():
    t = frame_times(DEFAULT_PROTOCOL)
    assert len(t) == 30
    assert t.duration_s.min() == 10 and t.duration_s.max() == 300
    assert np.allclose(t.start_s[1:], t.end_s[:-1])  # back to back


def test_the_images_give_back_the_counts_drawn():
    s = simulate_brain_pet(size=16, protocol=SHORT, seed=3)
    got = frame_counts(s.frames, s.times, half_life_s=s.half_life_s)
    assert np.allclose(got, s.counts, rtol=5e-3)  # the Gaussian blur loses a little at the grid's edge
    assert sum(s.counts) == pytest.approx(s.total_counts, rel=0.01)


def test_early_frames_are_blood_dominated_and_late_frames_uptake_dominated():
    s = simulate_brain_pet(size=8, seed=None, motion=False)
    tac = s.region_tacs
    early = int(np.argmax(plasma_input(s.times.mid_s)))
    assert tac["carotid_left"][early] > 3 * tac["grey_matter"][early]
    assert tac["grey_matter"][-1] > 1.5 * tac["white_matter"][-1] > tac["carotid_left"][-1]
    assert tac["csf"][-1] < 0.1 * tac["grey_matter"][-1]


def test_the_grid_cuts_the_neck():
    s = simulate_brain_pet(size=32, protocol=((1, 300.0),), seed=None, motion=False)
    bottom = s.frames[-1].data[:, :, 0]
    assert bottom.max() > 0.2 * s.frames[-1].data.max() / 3  # activity on the lowest plane: the neck goes on
    assert s.frames[-1].data[:, :, -1].max() < 0.05 * bottom.max()  # the top of the head is inside


def test_fractions_of_a_moved_head_are_the_moved_fractions_of_the_head():
    shape, aff = (24, 24, 24), image_affine((24, 24, 24), 10.0)
    m = RigidMotion.from_translation((10.0, 0.0, 0.0))  # one voxel along i
    f0 = region_fractions(shape, aff, supersample=2)
    f1 = region_fractions(shape, aff, motion=m, supersample=2)
    assert np.allclose(f1[:, 1:], f0[:, :-1], atol=1e-6)
    assert f0.sum(axis=0).max() <= 1 + 1e-6
    assert f0.shape[0] == len(BRAIN_REGIONS)


def test_head_motion_drifts_and_jumps_and_starts_at_rest():
    t = frame_times()
    poses = head_motion(t, seed=5, jumps=2, jump_deg=(3.0, 3.0), drift_deg=0.0, drift_mm=0.0)
    angles = np.array([p.rotation_angle_deg for p in poses])
    assert angles[0] == pytest.approx(0.0, abs=1e-9)
    steps = np.abs(np.diff(angles))
    assert (steps > 1.0).sum() in (1, 2)  # two jumps (possibly within one frame)
    assert head_motion(t, seed=5)[7].allclose(head_motion(t, seed=5)[7])


def test_motion_free_series_has_identity_poses_and_bad_sizes_are_refused():
    s = simulate_brain_pet(size=8, protocol=((1, 60.0),), seed=None, motion=False)
    assert s.motions[0].allclose(RigidMotion.identity())
    with pytest.raises(InputError):
        simulate_brain_pet(size=4)
    with pytest.raises(InputError):
        simulate_brain_pet(size=16, total_counts=-1)
