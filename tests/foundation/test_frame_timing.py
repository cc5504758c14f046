"""Frame times of dynamic series: the one validated type every reader converts to."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.errors import InputError
from gcomreg.timing import FrameTimes


def test_frame_times_give_ends_and_midpoints() -> None:
    t = FrameTimes.from_lists([0, 10, 30], [10, 20, 60])
    assert len(t) == 3
    assert t.end_s.tolist() == [10, 30, 90]
    assert t.mid_s.tolist() == [5, 20, 60]
    assert t.subset([0, 2]).start_s.tolist() == [0, 30]
    assert t.as_dict(1) == {"start_s": 10.0, "duration_s": 20.0}


def test_gaps_between_frames_are_allowed_and_millisecond_rounding_is_not_an_overlap() -> None:
    FrameTimes.from_lists([0, 15, 30.0], [10, 15.0005, 5])


@pytest.mark.parametrize(
    ("start", "duration", "message"),
    [
        ([0, 10], [10], "2 frame start times but 1"),
        ([], [], "no frame"),
        ([0, np.nan], [10, 10], "frame 1: start or duration is not a finite"),
        ([0, 10], [10, np.inf], "frame 1: start or duration is not a finite"),
        ([0, 10], [10, 0], "frame 1: duration 0 s"),
        ([0, 10], [-1, 10], "frame 0: duration -1 s"),
        ([10, 0], [10, 10], "frames 0 and 1 are not in time order"),
        ([0, 0], [10, 10], "frames 0 and 1 are not in time order"),
        ([0, 5], [10, 10], "frames 0 and 1 overlap"),
    ],
)
def test_bad_frame_times_are_refused_naming_the_frame(start: list[float], duration: list[float], message: str) -> None:
    with pytest.raises(InputError, match=message):
        FrameTimes.from_lists(start, duration)


def test_frame_times_are_read_only() -> None:
    t = FrameTimes.from_lists([0, 10], [10, 10])
    with pytest.raises(ValueError):
        t.start_s[0] = 5
