"""Per-frame estimation of a dynamic series (gcomreg.estimate.frames): a known per-frame motion
recovered at the tiny size, the reference policies, the early-frame rule and its carrying."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import EstimationSettings
from gcomreg.estimate.frames import (
    FrameRule,
    estimate_frames,
    frame_counts,
    frame_similarity,
    parse_reference,
)
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.simulate.brain_phantom import HEAD_CENTER_MM, simulate_brain_pet
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume, grid_points_mm

POSES = (
    RigidMotion.identity(),
    RigidMotion.from_euler((3.0, 0.0, 0.0), translation_mm=(0.0, 2.0, -3.0), center_mm=HEAD_CENTER_MM),
    RigidMotion.from_euler((0.0, -2.0, 2.5), translation_mm=(4.0, 0.0, 1.5), center_mm=HEAD_CENTER_MM),
    RigidMotion.from_euler((-2.0, 1.5, 0.0), translation_mm=(-2.5, -3.0, 2.0), center_mm=HEAD_CENTER_MM),
)


@pytest.fixture(scope="module")
def late_series():
    """Four late 5-min frames (40–60 min) of the 32³ phantom (8 mm voxels) at known poses, noise-free."""
    warnings.simplefilter("ignore", MethodWarning)
    s = simulate_brain_pet(
        size=32, protocol=((1, 2400.0), (4, 300.0)), motions=(POSES[0], *POSES), seed=None, supersample=2
    )
    return replace(s, frames=s.frames[1:], times=s.times.subset([1, 2, 3, 4]), motions=s.motions[1:])


def brain_points(s):
    lab = s.labels.data
    return grid_points_mm(s.labels, (lab >= 6) & (lab <= 15))  # grey matter … ventricles


@pytest.mark.parametrize(("method", "refine"), [("pa", True), pytest.param("gcom", True, marks=pytest.mark.slow)])
def test_a_known_per_frame_motion_is_recovered_at_the_tiny_size(late_series, method, refine):
    res = estimate_frames(
        list(late_series.frames),
        times=late_series.times,
        reference=0,
        estimation=EstimationSettings(method=method, refine=refine),
    )
    assert res.statuses() == ["reference", "estimated", "estimated", "estimated"]
    pts = brain_points(late_series)
    voxel = float(late_series.frames[0].spacing_mm[0])
    for f in res.frames[1:]:
        err = motion_error(f.motion, POSES[f.index], points_mm=pts, center_mm=HEAD_CENTER_MM)
        # sub-voxel: a quarter of the 8 mm voxel (the grid cuts the neck, which biases the moments)
        assert err.mean_displacement_error_mm < 0.25 * voxel, (f.index, err)


def test_reference_policies(late_series):
    frames = list(late_series.frames)
    up = estimate_frames(
        frames, times=late_series.times, reference="max-uptake", estimation=EstimationSettings(method="pa")
    )
    sums = [float(f.data.sum()) for f in frames]
    assert up.reference_frame == int(np.argmax(sums)) and up.frames[up.reference_frame].status == "reference"
    late = estimate_frames(
        frames,
        times=late_series.times,
        reference="late-mean",
        late_start_s=2700.0,
        estimation=EstimationSettings(method="pa"),
    )
    assert late.reference_policy == "late-mean" and set(late.late_frames) == {1, 2, 3}
    assert late.reference_frame in late.late_frames
    # the mean has the anchor's pose: the anchor's own motion against it is small
    anchor = late.frames[late.reference_frame]
    assert anchor.status == "estimated" and anchor.motion.rotation_angle_deg < 1.0
    given = estimate_frames(frames, reference=frames[2], estimation=EstimationSettings(method="pa"))
    assert given.reference_policy == "image" and given.reference_frame is None
    assert all(f.status == "estimated" for f in given.frames)
    last = estimate_frames(frames, reference=-1, estimation=EstimationSettings(method="pa"))
    assert last.reference_frame == 3


def test_the_rule_carries_early_and_low_count_frames_from_the_nearest_estimated_frame(late_series):
    frames = list(late_series.frames)
    times = FrameTimes.from_lists([0, 10, 20, 600], [10, 10, 300, 300])
    counts = [1e3, 1e6, 1e6, 1e6]
    res = estimate_frames(
        frames,
        times=times,
        counts=counts,
        reference=3,
        rule=FrameRule(start_s=5.0, min_counts=1e4, min_similarity=None, exclude=(2,)),
        estimation=EstimationSettings(method="pa"),
    )
    st = res.statuses()
    assert st == ["carried", "estimated", "excluded", "reference"]
    assert "before start-s" in res.frames[0].reason  # the first test that fails is reported
    assert res.frames[0].source == 1 and res.frames[0].motion.allclose(res.frames[1].motion)
    # frame 2 (mid 170 s) is nearer frame 1 (mid 15 s) than frame 3 (mid 750 s)
    assert res.frames[2].source == 1 and "excluded by the user" in res.frames[2].reason
    only_counts = estimate_frames(
        frames,
        times=times,
        counts=counts,
        reference=3,
        rule=FrameRule(min_counts=1e4, min_similarity=None),
        estimation=EstimationSettings(method="pa"),
    )
    assert only_counts.statuses()[0] == "carried" and "below min-counts" in only_counts.frames[0].reason


def test_an_empty_frame_is_excluded_and_a_dissimilar_one_is_carried(late_series):
    frames = list(late_series.frames)
    frames[1] = frames[1].with_data(np.zeros(frames[1].shape, np.float32))
    rng = np.random.default_rng(0)
    frames[2] = frames[2].with_data(rng.exponential(1.0, frames[2].shape).astype(np.float32))  # no head in it
    res = estimate_frames(
        frames, reference=0, rule=FrameRule(min_similarity=0.9), estimation=EstimationSettings(method="pa")
    )
    assert res.statuses() == ["reference", "excluded", "carried", "estimated"]
    assert "empty" in res.frames[1].reason and "distribution differs" in res.frames[2].reason
    assert res.frames[2].estimate is not None and res.frames[2].similarity < 0.9
    assert res.frames[3].similarity > 0.95


def test_similarity_is_one_for_the_same_distribution_moved_back(late_series):
    f = late_series.frames
    assert frame_similarity(f[0], f[1], POSES[1]) > 0.98
    assert frame_similarity(f[0], f[1], RigidMotion.identity()) < frame_similarity(f[0], f[1], POSES[1])


def test_bad_inputs_are_refused(late_series):
    frames = list(late_series.frames)
    other = Volume(frames[0].data[:-1], frames[0].affine)
    with pytest.raises(InputError, match="one grid"):
        estimate_frames([frames[0], other])
    with pytest.raises(InputError, match="start-s needs frame times"):
        estimate_frames(frames, rule=FrameRule(start_s=10))
    with pytest.raises(InputError, match="late-mean reference needs frame times"):
        estimate_frames(frames, reference="late-mean")
    with pytest.raises(InputError, match="min-counts needs"):
        estimate_frames(frames, rule=FrameRule(min_counts=10))
    with pytest.raises(InputError, match="frame times for"):
        estimate_frames(frames, times=FrameTimes.from_lists([0], [1]))
    with pytest.raises(InputError, match="reference frame 9"):
        estimate_frames(frames, reference=9)
    with pytest.raises(InputError, match="unknown reference"):
        estimate_frames(frames, reference="first")
    with pytest.raises(InputError, match="no frame passes"):
        estimate_frames(frames, reference="max-uptake", rule=FrameRule(exclude=(0, 1, 2, 3)))


def test_parse_reference_and_counts():
    assert parse_reference("3") == 3 and parse_reference("-1") == -1 and parse_reference("late-mean") == "late-mean"
    v = Volume(np.ones((2, 2, 2), np.float32), np.diag([10.0, 10.0, 10.0, 1.0]))  # 1 mL voxels
    t = FrameTimes.from_lists([0.0], [60.0])
    assert frame_counts([v], t, unit_scale=1000.0)[0] == pytest.approx(8 * 60 * 1000)
    assert frame_counts([v], t, half_life_s=1e12)[0] == pytest.approx(8 * 60)
