"""The motion-file frames (gcomreg-motion/1, docs/formats.md) that several commands write."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcomreg.estimate import Estimate
    from gcomreg.io.motionfile import MotionRecord
    from gcomreg.motion import RigidMotion


__all__ = ["estimate_record", "state_records"]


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
