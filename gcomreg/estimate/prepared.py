"""The reference side of an estimate, computed once for every moving image against it.

Estimating many images against one reference (the frames of a dynamic series, the gates of a
study) repeats work that depends on the reference alone: its intensity scale, its presmoothing
(one FFT, then one inverse FFT per σ), its GCOM points at every σ, its whole-image principal axes,
its sub-lattices. :func:`prepared` keeps that work for the last few references estimated against
(keyed by the reference :class:`~gcomreg.volume.Volume` object; thread-safe), so that
:func:`gcomreg.estimate.estimate_motion` pays for it once. Nothing here changes a result: every
cached value is what the estimator would compute again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from gcomreg.errors import InputError
from gcomreg.volume import Volume

__all__ = ["LARGEST_SCALE_RATIO", "SMALLEST_SCALE", "PreparedReference", "prepared"]

T = TypeVar("T")

#: The smallest largest-value an image may have (float32's smallest normal number, times 2**24 so
#: that its values keep a float32's precision), and the largest ratio of the moving image's scale
#: to the reference's (beyond it a square of the divided values leaves float32's range).
SMALLEST_SCALE = float(np.finfo(np.float32).tiny) * 2.0**24
LARGEST_SCALE_RATIO = 1e15
#: References kept (least recently used dropped).
KEPT = 2


def _peak(vol: Volume, name: str) -> float:
    d = vol.data
    if not np.all(np.isfinite(d)):
        raise InputError(f"the {name} image holds NaN or infinite values")
    peak = float(np.max(np.abs(d))) if d.size else 0.0
    if 0.0 < peak < SMALLEST_SCALE:
        raise InputError(
            f"the {name} image's values are too small to compute with (largest |value| {peak:.3g}, below "
            f"{SMALLEST_SCALE:.3g}: float32 has lost their precision); rescale the image, e.g. to counts or Bq/mL"
        )
    return peak


class PreparedReference:
    """A reference image divided by its intensity scale, and the work derived from it.

    ``scale``: the reference's largest absolute value (1 for an all-zero image); ``volume``: the
    reference divided by it (values of order 1 whatever the unit), the one object every estimate
    against this reference uses, so that keys derived from it stay valid. :meth:`get` returns a
    cached value or computes and keeps it.
    """

    def __init__(self, reference: Volume) -> None:
        self.source = reference
        peak = _peak(reference, "reference")
        self.scale = peak if peak > 0 else 1.0
        self.volume = reference.with_data(reference.data * np.float32(1.0 / self.scale))
        self._cache: dict[Any, Any] = {}
        self._lock = threading.RLock()

    def moving(self, moving: Volume) -> Volume:
        """A moving image divided by the reference's scale; refused when the two images' scales
        are more than :data:`LARGEST_SCALE_RATIO` apart."""
        peak = _peak(moving, "moving")
        if peak > 0 and self.scale > 0:
            ratio = max(peak / self.scale, self.scale / peak)
            if ratio > LARGEST_SCALE_RATIO:
                raise InputError(
                    f"the reference and moving images differ in scale by {ratio:.3g} (largest values "
                    f"{self.scale:.3g} and {peak:.3g}): not two images of one kind; rescale one of them"
                )
        return moving.with_data(moving.data * np.float32(1.0 / self.scale))

    def get(self, key: Any, make: Callable[[], T]) -> T:
        """The value for ``key``, made by ``make()`` the first time (once, across threads)."""
        with self._lock:
            if key in self._cache:
                return self._cache[key]
            value = make()
            self._cache[key] = value
            return value


_KEPT: OrderedDict[int, PreparedReference] = OrderedDict()
_KEPT_LOCK = threading.Lock()


def prepared(reference: Volume) -> PreparedReference:
    """The :class:`PreparedReference` of ``reference`` (the same object for the same reference
    while it is among the last :data:`KEPT` references)."""
    with _KEPT_LOCK:
        hit = _KEPT.get(id(reference))
        if hit is not None and hit.source is reference:
            _KEPT.move_to_end(id(reference))
            return hit
    prep = PreparedReference(reference)
    with _KEPT_LOCK:
        _KEPT[id(reference)] = prep
        _KEPT.move_to_end(id(reference))
        while len(_KEPT) > KEPT:
            _KEPT.popitem(last=False)
    return prep
