"""The motion-file frames (gcomreg-motion/1, docs/formats.md) that several commands write."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcomreg.estimate import Estimate
    from gcomreg.io.motionfile import MotionRecord, MotionSet
    from gcomreg.motion import RigidMotion
    from gcomreg.simulate.acquire import TrackerPoses
    from gcomreg.timing import FrameTimes


__all__ = ["estimate_record", "state_records", "tracker_file", "truth_records"]


def estimate_record(est: Estimate, *, index: int, moving: str, extra: dict[str, Any]) -> MotionRecord:
    """The frame of one estimated motion (``estimate``, ``realign``): the motion of the image or
    acquisition ``moving``, its method, centre (world mm) and RMSDs, with ``extra`` beside them."""
    from gcomreg.io.motionfile import MotionRecord

    return MotionRecord(
        motion=est.motion,
        index=index,
        moving=moving,
        method=est.method,
        center_mm=tuple(est.center_mm),
        rmsd=est.rmsd,
        relative_rmsd=est.relative_rmsd,
        extra=extra,
    )


def state_records(
    names: Sequence[str],
    motions: Sequence[RigidMotion],
    *,
    method: str,
    center_mm: tuple[float, float, float],
    extras: Sequence[dict[str, Any]],
) -> list[MotionRecord]:
    """One frame per motion state of an acquisition, frame ``k`` the motion of state ``k``
    relative to state 0, whose frame (method ``baseline``) all others are relative to: the
    layout of the tracker file of ``simulate acquisition`` and of ``estimate-projections``."""
    from gcomreg.io.motionfile import MotionRecord

    return [
        MotionRecord(
            motion=m, index=k, moving=name, method="baseline" if k == 0 else method, center_mm=center_mm, extra=x
        )
        for k, (name, m, x) in enumerate(zip(names, motions, extras, strict=True))
    ]


def tracker_file(name: str, tracker: TrackerPoses) -> MotionSet:
    """The tracker-like motion file of ``simulate acquisition`` of phantom ``name``: frame ``k`` the
    tracker's measurement of state ``k`` relative to state 0 (:func:`state_records`), with the true
    motion and the measurement error beside it."""
    from gcomreg.io.motionfile import MotionSet

    truth = [{"truth_matrix": m.matrix} for m in tracker.truth]
    frames = state_records(
        list(tracker.names), tracker.measured, method="tracker", center_mm=tracker.center_mm, extras=truth
    )
    return MotionSet(
        frames=frames,
        reference=tracker.names[0],
        extra={
            "phantom": name,
            "source": "simulated tracker (gcomreg simulate acquisition)",
            "jitter": tracker.describe(),
        },
    )


def truth_records(
    names: Sequence[str],
    motions: Sequence[RigidMotion],
    *,
    center_mm: tuple[float, float, float],
    extras: Sequence[dict[str, Any]],
    times: FrameTimes | None = None,
) -> list[MotionRecord]:
    """One frame (method ``truth``) per true motion of a simulation: frame ``k`` the motion
    (reference → image, world mm) of the image ``names[k]`` about ``center_mm``, with ``extras[k]``
    beside it and, for the frames of a dynamic series, their ``times``: the true-motion files of
    ``simulate phantom`` and ``simulate pet-brain``."""
    from gcomreg.io.motionfile import MotionRecord

    return [
        MotionRecord(
            motion=m,
            index=k,
            moving=name,
            method="truth",
            center_mm=center_mm,
            extra=x,
            start_s=None if times is None else float(times.start_s[k]),
            duration_s=None if times is None else float(times.duration_s[k]),
        )
        for k, (name, m, x) in enumerate(zip(names, motions, extras, strict=True))
    ]
