"""Frame times of a dynamic series (PET time frames): when each frame was measured.

BIDS-PET names them ``FrameTimesStart`` and ``FrameDuration`` (seconds, the start relative to
``TimeZero``); DICOM PT has ``FrameReferenceTime`` (ms) and ``ActualFrameDuration`` (ms). The
readers in :mod:`gcomreg.io` convert to this one type, and the motion file carries it per frame
(``frames[].start_s``, ``frames[].duration_s``). Pure numpy: no file I/O here.

>>> t = FrameTimes(start_s=[0.0, 10.0, 30.0], duration_s=[10.0, 20.0, 60.0])
>>> t.mid_s.tolist(), t.end_s.tolist()
([5.0, 20.0, 60.0], [10.0, 30.0, 90.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcomreg.errors import InputError

__all__ = ["OVERLAP_TOLERANCE_S", "FrameTimes"]

#: Frames may overlap by this much (s) before they count as overlapping: DICOM stores times in
#: whole milliseconds and BIDS sidecars written from them carry that rounding.
OVERLAP_TOLERANCE_S = 1e-3


@dataclass(frozen=True)
class FrameTimes:
    """Start and duration (s) of each frame of a series, in frame order.

    ``start_s[k]`` is relative to the series' time zero (BIDS ``TimeZero``; for DICOM, the
    series' reference time), ``duration_s[k] > 0``. Frames are sorted by start and do not
    overlap (``start_s[k] + duration_s[k] <= start_s[k + 1]``, to
    :data:`OVERLAP_TOLERANCE_S`); gaps between frames are allowed. Anything else is an
    :class:`~gcomreg.errors.InputError` naming the frames.
    """

    start_s: NDArray[np.float64]
    duration_s: NDArray[np.float64]

    def __post_init__(self) -> None:
        start = np.atleast_1d(np.asarray(self.start_s, dtype=np.float64))
        dur = np.atleast_1d(np.asarray(self.duration_s, dtype=np.float64))
        if start.ndim != 1 or dur.ndim != 1:
            raise InputError("frame times must be one start and one duration per frame (1-D lists)")
        if len(start) != len(dur):
            raise InputError(f"{len(start)} frame start times but {len(dur)} frame durations")
        if len(start) == 0:
            raise InputError("frame times hold no frame")
        bad = np.flatnonzero(~(np.isfinite(start) & np.isfinite(dur)))
        if bad.size:
            raise InputError(f"frame {int(bad[0])}: start or duration is not a finite number of seconds")
        bad = np.flatnonzero(dur <= 0)
        if bad.size:
            k = int(bad[0])
            raise InputError(f"frame {k}: duration {dur[k]:g} s; a frame lasts more than 0 s")
        back = np.flatnonzero(np.diff(start) <= 0)
        if back.size:
            k = int(back[0])
            raise InputError(
                f"frames {k} and {k + 1} are not in time order (start {start[k]:g} s, then {start[k + 1]:g} s)"
            )
        over = np.flatnonzero(start[:-1] + dur[:-1] > start[1:] + OVERLAP_TOLERANCE_S)
        if over.size:
            k = int(over[0])
            raise InputError(
                f"frames {k} and {k + 1} overlap: frame {k} runs {start[k]:g}–{start[k] + dur[k]:g} s, "
                f"frame {k + 1} starts at {start[k + 1]:g} s"
            )
        start.setflags(write=False)
        dur.setflags(write=False)
        object.__setattr__(self, "start_s", start)
        object.__setattr__(self, "duration_s", dur)

    @classmethod
    def from_lists(cls, start_s: ArrayLike, duration_s: ArrayLike) -> FrameTimes:
        """The same as the constructor, for readers that hold plain lists."""
        return cls(np.asarray(start_s, dtype=np.float64), np.asarray(duration_s, dtype=np.float64))

    def __len__(self) -> int:
        return int(self.start_s.shape[0])

    @property
    def end_s(self) -> NDArray[np.float64]:
        """End of each frame (s): start + duration."""
        return self.start_s + self.duration_s

    @property
    def mid_s(self) -> NDArray[np.float64]:
        """Middle of each frame (s), where its time-activity sample is plotted."""
        return self.start_s + 0.5 * self.duration_s

    def subset(self, indices: ArrayLike) -> FrameTimes:
        """The times of the frames ``indices`` (in increasing order)."""
        idx = np.asarray(indices, dtype=int)
        return FrameTimes(self.start_s[idx], self.duration_s[idx])

    def as_dict(self, k: int) -> dict[str, float]:
        """Frame ``k``'s times as the motion file writes them."""
        return {"start_s": float(self.start_s[k]), "duration_s": float(self.duration_s[k])}
