"""Stage 4, compensate after reconstruction: move every frame back by its motion and sum
(:mod:`gcomreg.compensate.summation`; Feng et al. 2006, sec. II.A). Compensation inside the
reconstruction (a motion-modelled OSEM) is the reconstruction stage's
(:func:`gcomreg.recon.reconstruct_motion`).

The names below are the stage's front doors, re-exported.
"""

from __future__ import annotations

from gcomreg.compensate.summation import CorrectedSeries, SumResult, correct_series, sum_frames

__all__ = ["CorrectedSeries", "SumResult", "correct_series", "sum_frames"]
