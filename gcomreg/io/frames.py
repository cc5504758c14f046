"""Frame references: the ``path#k`` labels that name one image of a file (docs/formats.md, "Frames").

A 3-D image file is one frame and is named by its path; frame ``k`` (from 0) of a 4-D file, of a
DICOM series with several volumes or of a motion file is ``path#k``. The label is split at the
**last** ``#`` and only when what follows is a whole number, so a path may itself hold a ``#``
(``scan#2.nii.gz`` is a path; ``scan#2.nii.gz#1`` is its frame 1). Motion files name their
images with these labels (``reference``, ``frames[].moving``); how a label is matched to a frame
of a motion file is :func:`gcomreg.io.motionfile.match_motions`.

>>> FrameRef.parse("gates.nii.gz#3")
FrameRef(path='gates.nii.gz', frame=3)
>>> str(FrameRef("gates.nii.gz", 3)), str(FrameRef.parse("ref.nii.gz"))
('gates.nii.gz#3', 'ref.nii.gz')
>>> FrameRef.parse("out/gates.nii.gz#3").display
'gates.nii.gz#3'
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["FrameRef"]


@dataclass(frozen=True)
class FrameRef:
    """One image: ``path`` (text, as written) and ``frame`` (``None``: the file's only image; else
    the frame index, from 0)."""

    path: str
    frame: int | None = None

    @classmethod
    def parse(cls, label: str | os.PathLike[str] | FrameRef) -> FrameRef:
        """``"a.nii.gz#2"`` → ``FrameRef("a.nii.gz", 2)``; ``"a.nii.gz"`` → ``FrameRef("a.nii.gz")``."""
        if isinstance(label, FrameRef):
            return label
        text = str(label)
        head, sep, tail = text.rpartition("#")
        if sep and tail.isdigit() and tail.isascii():
            return cls(head, int(tail))
        return cls(text, None)

    @classmethod
    def of_series(cls, path: str | os.PathLike[str], n_frames: int) -> list[FrameRef]:
        """The labels of a file's frames as every command writes them: the path for one frame,
        ``path#0`` … ``path#(n−1)`` for several."""
        if n_frames == 1:
            return [cls(str(path))]
        return [cls(str(path), k) for k in range(n_frames)]

    def __str__(self) -> str:
        return self.path if self.frame is None else f"{self.path}#{self.frame}"

    @property
    def display(self) -> str:
        """The file name (without folders) and frame, for tables."""
        short = Path(self.path).name or self.path
        return short if self.frame is None else f"{short}#{self.frame}"

    @property
    def frame_or_zero(self) -> int:
        """The frame index, a lone image being frame 0 of its file."""
        return 0 if self.frame is None else self.frame
