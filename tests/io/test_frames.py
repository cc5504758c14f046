"""``path#k`` labels (FrameRef) and the one rule that matches motion-file frames to images.

The edge cases are those on which the three old rules (sum's, compare's, recon-mc's) disagreed:
a ``#`` inside a path (one rule split at the first ``#``), ``a`` against ``a#0``, ``#02`` against
``#2``, an estimate with a baseline frame against a truth without one, frames named out of order.
"""

from __future__ import annotations

import pytest

from gcomreg.errors import FileFormatError
from gcomreg.io.frames import FrameRef
from gcomreg.io.motionfile import MotionRecord, MotionSet, match_motions
from gcomreg.motion import RigidMotion
from gcomreg.schedule import alternating

A = RigidMotion.from_translation((1.0, 0.0, 0.0))
B = RigidMotion.from_translation((0.0, 2.0, 0.0))
I = RigidMotion.identity()


def _same(got, want):
    return len(got) == len(want) and all(g.allclose(w) for g, w in zip(got, want, strict=True))


@pytest.mark.parametrize(
    ("text", "path", "frame"),
    [
        ("gates.nii.gz#3", "gates.nii.gz", 3),
        ("ref.nii.gz", "ref.nii.gz", None),
        ("scan#2.nii.gz", "scan#2.nii.gz", None),  # a '#' inside the path is the path's
        ("dir#1/img.nii.gz#2", "dir#1/img.nii.gz", 2),  # split at the last '#'
        ("m.json#x", "m.json#x", None),  # no number: no frame
        ("m.json#", "m.json#", None),
        ("m.json#²", "m.json#²", None),  # a digit, but not a frame number
        ("g.nii.gz#02", "g.nii.gz", 2),
    ],
)
def test_frame_ref_parses_at_the_last_hash_followed_by_a_number(text, path, frame):
    ref = FrameRef.parse(text)
    assert (ref.path, ref.frame) == (path, frame)
    if frame is None or not text.split("#")[-1].startswith("0"):
        assert str(ref) == text  # prints back as written
    assert FrameRef.parse(str(ref)) == ref


def test_frame_ref_is_a_small_value_type():
    assert FrameRef("a.nii.gz", 1) == FrameRef.parse("a.nii.gz#1")
    assert len({FrameRef("a", 1), FrameRef.parse("a#1"), FrameRef("a")}) == 2
    with pytest.raises(AttributeError):
        FrameRef("a").frame = 2  # type: ignore[misc]
    assert FrameRef.of_series("x/g.nii.gz", 1) == [FrameRef("x/g.nii.gz")]
    assert [str(r) for r in FrameRef.of_series("x/g.nii.gz", 2)] == ["x/g.nii.gz#0", "x/g.nii.gz#1"]
    assert FrameRef.parse("x/g.nii.gz#1").display == "g.nii.gz#1"


def test_images_match_frames_by_name_in_any_order_and_the_reference_gets_the_identity():
    ms = MotionSet(
        frames=[MotionRecord(motion=A, moving="x/m1.nii.gz"), MotionRecord(motion=B, moving="x/m2.nii.gz")],
        reference="x/ref.nii.gz",
    )
    assert _same(match_motions(["x/ref.nii.gz", "x/m2.nii.gz", "x/m1.nii.gz"], ms), [I, B, A])
    assert _same(match_motions(["elsewhere/m2.nii.gz"], ms), [B])  # then by file name


def test_a_hash_inside_a_path_and_frame_numbers_match():
    # The old sum rule split at the first '#': 'dir#1/g.nii.gz#1' was file 'dir', frame '1/g.nii.gz#1'.
    ms = MotionSet(
        frames=[MotionRecord(motion=A, moving="dir#1/g.nii.gz#0"), MotionRecord(motion=B, moving="dir#1/g.nii.gz#1")]
    )
    assert _same(match_motions(["dir#1/g.nii.gz#1", "dir#1/g.nii.gz#0"], ms), [B, A])
    # Frames compare as numbers ('#01' is frame 1), and a lone image is frame 0 of its file.
    assert _same(match_motions(["dir#1/g.nii.gz#01"], ms), [B])
    assert _same(match_motions(["dir#1/g.nii.gz"], ms), [A])


def test_a_relative_moving_path_is_taken_against_the_motion_files_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    ms = MotionSet(frames=[MotionRecord(motion=A, moving="m.nii.gz"), MotionRecord(motion=B, moving="other.nii.gz")])
    got = match_motions(
        [tmp_path / "sub" / "other.nii.gz", tmp_path / "sub" / "m.nii.gz"],
        ms,
        motion_file=tmp_path / "sub" / "motion.json",
    )
    assert _same(got, [B, A])


def test_without_names_frames_are_taken_in_order_or_with_the_first_image_as_reference():
    ms = MotionSet(frames=[MotionRecord(motion=A), MotionRecord(motion=B)])
    assert _same(match_motions(["p", "q"], ms), [A, B])
    assert _same(match_motions(["p", "q", "r"], ms), [I, A, B])
    assert _same(match_motions([None, None, None], ms), [I, A, B])  # unnamed images (schedule states)
    with pytest.raises(FileFormatError, match="no frame for"):
        match_motions(["p", "q", "r", "s"], ms)


def test_a_partial_match_by_name_is_an_error_naming_the_images_without_a_frame():
    ms = MotionSet(frames=[MotionRecord(motion=A, moving="m1.nii.gz"), MotionRecord(motion=B, moving="m2.nii.gz")])
    with pytest.raises(FileFormatError, match=r"no frame for m3\.nii\.gz"):
        match_motions(["m1.nii.gz", "m3.nii.gz"], ms)


def test_recon_mc_states_from_matches_the_schedule_states_by_name():
    from pathlib import Path

    from gcomreg.cli.reconstruct import states_from

    schedule = alternating((I, A, B), n_views=6, names=("s0", "s1", "s2"))
    # A tracker-like file naming the states, written in another order: matched by name.
    named = MotionSet(
        frames=[
            MotionRecord(motion=B, moving="s2"),
            MotionRecord(motion=I, moving="s0"),
            MotionRecord(motion=A, moving="s1"),
        ],
        reference="s0",
    )
    got = states_from(named, schedule, source=Path("t.json"))
    assert _same(list(got.states), [I, A, B])
    # An estimate's file (one frame fewer, naming images): in order, state 1 the reference.
    est = MotionSet(
        frames=[MotionRecord(motion=B, moving="m1.nii.gz"), MotionRecord(motion=A, moving="m2.nii.gz")],
        reference="ref.nii.gz",
    )
    assert _same(list(states_from(est, schedule, source=Path("e.json")).states), [I, B, A])
