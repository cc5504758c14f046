"""Motion of every frame of a dynamic series against one reference (pure numpy/scipy).

:func:`estimate_frames` runs :func:`gcomreg.estimate.estimate_motion` (``gcom``, ``pa``, with or
without ``refine``) for each frame against a reference image chosen by a **reference policy**, on
threads across the frames, and applies the **early-frame rule** to the frames that cannot be
trusted. Every frame's motion maps reference points to that frame's points (world mm, RAS+), as
everywhere in gcomreg.

Reference policy (``reference=``)
---------------------------------
* an integer ``r``: frame ``r`` itself (negative counts from the end), identity motion;
* ``"max-uptake"``: the reliable frame of highest uptake (largest sum of its voxel values, i.e.
  of the activity concentration, whatever its duration);
* ``"late-mean"``: the duration-weighted mean of the late reliable frames (those starting at or
  after ``late_start_s``, by default half-way through the scan), each first aligned to the late
  frame of most counts (the *anchor*: the reference then has the anchor's pose and is sharper and
  less noisy than any one frame);
* a :class:`~gcomreg.volume.Volume`: that image (any grid of the frames' voxel size).

Early-frame rule (:class:`FrameRule`)
-------------------------------------
A frame is **estimated** unless

1. it is empty (no positive voxel) or in ``exclude``: **excluded**;
2. it starts before ``start_s`` or has fewer than ``min_counts`` counts: **carried** (not estimated);
3. its estimate is rejected: after alignment, the frame and the reference, both smoothed with a
   Gaussian of ``SIMILARITY_FWHM_MM``, correlate (Pearson, over the reference's head support) less
   than ``min_similarity``: its tracer distribution differs from the reference's (an early bolus or
   perfusion frame) or its noise swamps it, so the estimate is biased: **carried**.

A carried or excluded frame gets the motion of the nearest (in mid-frame time; by index without
times) estimated or reference frame, the later one on a tie, and says so (``source``, ``reason``).
The thresholds, how they were chosen and what they give on the dynamic brain phantom are in
docs/methods.md ("Dynamic PET: reference policy and early-frame rule").
"""

from __future__ import annotations

import math
import re
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg._helpers import Progress, default_threads, progress_or_noop, single_threaded_blas, thread_map
from gcomreg.errors import InputError, MethodWarning
from gcomreg.estimate import DEFAULT_ESTIMATION, Estimate, EstimationSettings, estimate_motion
from gcomreg.estimate.overlap import move_back
from gcomreg.fov import grid_box_contains, grid_coordinates_mm
from gcomreg.geometry import fwhm_to_sigma
from gcomreg.motion import RigidMotion
from gcomreg.resample import resample, voxel_map
from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume, check_same_grid

__all__ = [
    "DEFAULT_MIN_SIMILARITY",
    "REFERENCE_POLICIES",
    "SIMILARITY_FWHM_MM",
    "STATUSES",
    "FrameMotion",
    "FrameRule",
    "SeriesMotion",
    "estimate_frames",
    "frame_counts",
    "frame_similarity",
    "parse_reference",
]

#: What happened to a frame (see the module docstring).
STATUSES = ("reference", "estimated", "carried", "excluded")
#: The named reference policies (besides a frame index and an image).
REFERENCE_POLICIES = ("late-mean", "max-uptake")
#: Smoothing (FWHM, mm) of both images before their similarity is measured.
SIMILARITY_FWHM_MM = 12.0
#: Default lowest similarity (Pearson correlation after alignment) of an accepted estimate.
DEFAULT_MIN_SIMILARITY = 0.9
#: The head support of the similarity: voxels where the smoothed reference exceeds this fraction of its maximum.
SUPPORT_FRACTION = 0.05


@dataclass(frozen=True)
class FrameRule:
    """The early-frame rule (module docstring): ``start_s`` (s; frames starting earlier are not
    estimated), ``min_counts`` (frames with fewer counts are not estimated), ``min_similarity``
    (estimates whose frame correlates less with the reference after alignment are rejected;
    ``None``: no check), ``exclude`` (frame indices left out by the user)."""

    start_s: float | None = None
    min_counts: float | None = None
    min_similarity: float | None = DEFAULT_MIN_SIMILARITY
    exclude: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("start_s", "min_counts"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(float(v)) and float(v) >= 0):
                raise InputError(f"{name.replace('_', '-')} must be a number >= 0, got {v!r}")
        if self.min_similarity is not None and not -1.0 <= float(self.min_similarity) <= 1.0:
            raise InputError(f"min-similarity must be between -1 and 1, got {self.min_similarity!r}")
        object.__setattr__(self, "exclude", tuple(sorted({int(k) for k in self.exclude})))

    def as_dict(self) -> dict[str, Any]:
        return {
            "start_s": self.start_s,
            "min_counts": self.min_counts,
            "min_similarity": self.min_similarity,
            "similarity_fwhm_mm": SIMILARITY_FWHM_MM,
            "exclude": list(self.exclude),
        }


@dataclass(frozen=True)
class FrameMotion:
    """One frame's outcome: ``motion`` (reference → frame, world mm), ``status`` (one of
    :data:`STATUSES`), ``reason`` (one sentence), ``estimate`` (the :class:`Estimate` of an estimated
    frame, or the rejected one of a frame carried by the similarity check; else ``None``),
    ``counts`` (the frame's counts when known), ``similarity`` (after alignment, when measured) and
    ``source`` (the frame whose motion a carried or excluded frame took)."""

    index: int
    motion: RigidMotion
    status: str
    reason: str
    estimate: Estimate | None = None
    counts: float | None = None
    similarity: float | None = None
    source: int | None = None

    @property
    def flagged(self) -> bool:
        """True when the frame's motion is not its own estimate (carried or excluded)."""
        return self.status in ("carried", "excluded")


@dataclass(frozen=True)
class SeriesMotion:
    """The motions of a series: one :class:`FrameMotion` per frame, the reference image used and
    how it was made (``reference_policy``: ``"frame"``, ``"max-uptake"``, ``"late-mean"`` or
    ``"image"``; ``reference_frame``: the frame whose pose the reference has, ``None`` for a given
    image; ``late_frames``: the frames a late mean averaged), the frame ``times``, the method and the
    rule, and the wall time."""

    frames: tuple[FrameMotion, ...]
    reference: Volume
    reference_policy: str
    reference_frame: int | None
    late_frames: tuple[int, ...]
    times: FrameTimes | None
    method: str
    rule: FrameRule
    seconds: float
    warnings: tuple[str, ...] = field(default=())

    def motions(self) -> list[RigidMotion]:
        return [f.motion for f in self.frames]

    def statuses(self) -> list[str]:
        return [f.status for f in self.frames]

    def describe_reference(self) -> str:
        """One line for people: what the reference is."""
        if self.reference_policy == "image":
            return "a given image"
        if self.reference_policy == "late-mean":
            return (
                f"the duration-weighted mean of late frames {_ranges(self.late_frames)}, aligned to frame "
                f"{self.reference_frame}"
            )
        return f"frame {self.reference_frame}" + (" (highest uptake)" if self.reference_policy == "max-uptake" else "")


def _ranges(ks: Sequence[int]) -> str:
    out, ks = [], sorted(ks)
    i = 0
    while i < len(ks):
        j = i
        while j + 1 < len(ks) and ks[j + 1] == ks[j] + 1:
            j += 1
        out.append(str(ks[i]) if i == j else f"{ks[i]}–{ks[j]}")
        i = j + 1
    return ", ".join(out)


def parse_reference(text: str) -> int | str:
    """``"3"``/``"-1"`` → a frame index; ``"late-mean"``/``"max-uptake"`` → the policy; anything else
    is returned as text (a file name, for the caller to read)."""
    t = text.strip()
    if t.lstrip("+-").isdigit():
        return int(t)
    return t


def frame_counts(
    frames: Sequence[Volume],
    times: FrameTimes,
    *,
    unit_scale: float = 1.0,
    half_life_s: float | None = None,
) -> NDArray[np.float64]:
    """The counts each frame's image accounts for: ``Σ voxel · voxel mL · duration s · unit_scale``,
    times the mean decay factor over the frame when ``half_life_s`` is given (the image is
    decay-corrected to time 0 of ``times``; without it the result counts decay-corrected decays).

    ``unit_scale`` turns the image unit into Bq/mL (``kBq/mL`` → 1000). For an image in Bq/mL this is
    the number of decays in the field of view during the frame; a real scanner detects a fraction
    of them (its sensitivity), so a count threshold for real data is in these units, not in prompts.
    Negative voxels count as 0.
    """
    if len(frames) != len(times):
        raise InputError(f"{len(frames)} frames but frame times for {len(times)}")
    out = []
    for k, f in enumerate(frames):
        total = float(np.clip(f.data, 0, None).sum(dtype=np.float64)) * f.voxel_volume_ml
        d = float(times.duration_s[k])
        factor = 1.0
        if half_life_s is not None:
            lam = math.log(2.0) / float(half_life_s)
            factor = math.exp(-lam * float(times.start_s[k])) * -math.expm1(-lam * d) / (lam * d)
        out.append(total * d * unit_scale * factor)
    return np.asarray(out)


class _Smoothed:
    """A reference smoothed for the similarity check, sampled on a sub-lattice, with its support."""

    def __init__(self, reference: Volume) -> None:
        vox = float(reference.spacing_mm.mean())
        self.sigma_vox = float(fwhm_to_sigma(SIMILARITY_FWHM_MM)) / vox
        self.stride = max(1, round(self.sigma_vox))
        #: voxels this close to a grid face are left out: the smoothing there sees the cut (the neck)
        self.margin_vox = math.ceil(2.0 * self.sigma_vox) + 1.0
        sm = ndi.gaussian_filter(np.asarray(reference.data, np.float32), self.sigma_vox, mode="constant")
        self.shape = reference.shape
        self.affine = reference.affine
        s = self.stride
        self.sub = sm[::s, ::s, ::s]
        self.sub_affine = reference.affine.copy()
        self.sub_affine[:3, :3] = self.sub_affine[:3, :3] * s
        x, y, z = grid_coordinates_mm(self.sub.shape, self.sub_affine)
        inner = grid_box_contains(x, y, z, shape=self.shape, affine=self.affine, margin_vox=self.margin_vox)
        self.support = (self.sub > SUPPORT_FRACTION * float(self.sub.max())) & inner


def frame_similarity(reference: Volume, frame: Volume, motion: RigidMotion) -> float:
    """Pearson correlation of ``reference`` and ``frame`` moved back by ``motion``, both smoothed with
    a Gaussian of :data:`SIMILARITY_FWHM_MM`, over the voxels where the smoothed reference exceeds
    :data:`SUPPORT_FRACTION` of its maximum and that lie, in both images, farther than twice the
    smoothing width from the grid's faces (so that content cut by the grid, such as the neck, does
    not count as a difference); 1: the same distribution up to a scale."""
    return _similarity(_Smoothed(reference), frame, motion)


def _similarity(ref: _Smoothed, frame: Volume, motion: RigidMotion) -> float:
    sm = ndi.gaussian_filter(np.asarray(frame.data, np.float32), ref.sigma_vox, mode="constant")
    vm = voxel_map(reference_affine=ref.affine, moving_affine=frame.affine, motion=motion)
    moved = resample(sm, vm, output_shape=ref.shape, interp="linear", stride=ref.stride, threads=1)
    x, y, z = grid_coordinates_mm(ref.sub.shape, ref.sub_affine, motion_matrix=motion.matrix)
    keep = ref.support & grid_box_contains(x, y, z, shape=frame.shape, affine=frame.affine, margin_vox=ref.margin_vox)
    if keep.sum() < 10:
        return 0.0
    a = ref.sub[keep].astype(np.float64)
    b = moved[keep].astype(np.float64)
    da, db = a - a.mean(), b - b.mean()
    den = math.sqrt(float(da @ da) * float(db @ db))
    return float(da @ db) / den if den > 0 else 0.0


def estimate_frames(
    frames: Sequence[Volume],
    *,
    times: FrameTimes | None = None,
    counts: ArrayLike | None = None,
    reference: int | str | Volume = 0,
    rule: FrameRule | None = None,
    late_start_s: float | None = None,
    estimation: EstimationSettings = DEFAULT_ESTIMATION,
    threads: int | None = None,
    progress: Progress | None = None,
) -> SeriesMotion:
    """Estimate the motion of every frame of ``frames`` (one grid) against the reference that
    ``reference`` names, with the early-frame ``rule`` (module docstring).

    ``times`` (frame starts and durations, s) are needed by ``rule.start_s`` and ``"late-mean"``;
    ``counts`` (one number per frame, e.g. :func:`frame_counts`) by ``rule.min_counts``.
    ``estimation`` (:class:`~gcomreg.estimate.EstimationSettings`) is each estimate's. The frames
    are estimated on ``threads`` threads (default: all CPUs), one frame per thread, each frame
    single-threaded inside and BLAS limited to one thread. ``progress("frames", fraction)`` is
    called as frames finish (from worker threads).
    """
    t0 = time.perf_counter()
    rule = FrameRule() if rule is None else rule
    n = len(frames)
    if n == 0:
        raise InputError("the series holds no frame")
    for k in range(1, n):
        try:
            check_same_grid(frames[0], frames[k], what=f"frames 0 and {k}")
        except InputError as exc:
            raise InputError(f"{exc}; every frame of a series must be on one grid") from exc
    if times is not None and len(times) != n:
        raise InputError(f"{n} frames but frame times for {len(times)}")
    cnt = None if counts is None else np.asarray(counts, dtype=np.float64).reshape(-1)
    if cnt is not None and len(cnt) != n:
        raise InputError(f"{n} frames but {len(cnt)} frame counts")
    if rule.start_s is not None and times is None:
        raise InputError("start-s needs frame times (BIDS FrameTimesStart/FrameDuration or DICOM frame timing)")
    if rule.min_counts is not None and cnt is None:
        raise InputError("min-counts needs each frame's counts (frame times and the image units)")
    bad_ex = [k for k in rule.exclude if not -n <= k < n]
    if bad_ex:
        raise InputError(f"cannot exclude frame {bad_ex[0]}: the series has frames 0 … {n - 1}")
    excluded_by_user = {k % n for k in rule.exclude}
    report = progress_or_noop(progress)
    n_threads = default_threads() if threads is None else max(1, int(threads))

    # ---- 1. the rule before estimation
    pre: dict[int, tuple[str, str]] = {}
    for k, f in enumerate(frames):
        if k in excluded_by_user:
            pre[k] = ("excluded", "excluded by the user")
        elif not np.any(f.data > 0):
            pre[k] = ("excluded", "empty frame (no positive voxel)")
        elif rule.start_s is not None and times is not None and float(times.start_s[k]) < rule.start_s:
            pre[k] = ("carried", f"starts at {float(times.start_s[k]):g} s, before start-s {rule.start_s:g} s")
        elif rule.min_counts is not None and cnt is not None and cnt[k] < rule.min_counts:
            pre[k] = ("carried", f"{cnt[k]:.3g} counts, below min-counts {rule.min_counts:.3g}")
    reliable = [k for k in range(n) if k not in pre]
    if not reliable:
        raise InputError("no frame passes the early-frame rule (all excluded, too early or too few counts)")

    # ---- 2. the reference
    def one(ref: Volume, k: int) -> Estimate:
        return estimate_motion(ref, frames[k], estimation=estimation, threads=inner)

    late: tuple[int, ...] = ()
    inner = 1 if n_threads > 1 else None
    caught_msgs: list[str] = []
    with warnings.catch_warnings(record=True) as caught, single_threaded_blas():
        warnings.simplefilter("always", MethodWarning)
        if isinstance(reference, Volume):
            if not np.any(reference.data > 0):
                raise InputError("the reference image has no positive voxel")
            if not np.allclose(reference.spacing_mm, frames[0].spacing_mm, rtol=1e-3):
                raise InputError(
                    "the reference image and the frames have different voxel sizes "
                    f"({' x '.join(f'{v:.4g}' for v in reference.spacing_mm)} mm vs "
                    f"{' x '.join(f'{v:.4g}' for v in frames[0].spacing_mm)} mm); resample it onto the frames' grid"
                )
            ref_img, policy, ref_frame = reference, "image", None
        elif isinstance(reference, int | np.integer) and not isinstance(reference, bool):
            r = int(reference)
            if not -n <= r < n:
                raise InputError(f"reference frame {r}: the series has frames 0 … {n - 1}")
            r %= n
            if pre.get(r, ("", ""))[0] == "excluded":
                raise InputError(f"reference frame {r} cannot be used: {pre[r][1]}")
            if r in pre:
                warnings.warn(f"the reference frame {r} fails the early-frame rule ({pre[r][1]})", MethodWarning, 2)
                pre.pop(r)
            ref_img, policy, ref_frame = frames[r], "frame", r
        elif reference == "max-uptake":
            uptake = [float(frames[k].data.sum(dtype=np.float64)) for k in reliable]
            ref_frame = reliable[int(np.argmax(uptake))]
            ref_img, policy = frames[ref_frame], "max-uptake"
        elif reference == "late-mean":
            if times is None:
                raise InputError("the late-mean reference needs frame times (which frames are late)")
            start = 0.5 * float(times.end_s[-1]) if late_start_s is None else float(late_start_s)
            late = tuple(k for k in reliable if float(times.start_s[k]) >= start) or (reliable[-1],)
            weight = cnt if cnt is not None else times.duration_s
            ref_frame = max(late, key=lambda k: (float(weight[k]), k))
            anchor = frames[ref_frame]
            others = [k for k in late if k != ref_frame]
            pass1 = thread_map(lambda k: one(anchor, k), others, threads=n_threads)
            # the duration-weighted mean of the aligned late frames; where a frame's field of view
            # does not cover a voxel after its move, the frames that do stand in for it
            acc = np.asarray(anchor.data, np.float64) * float(times.duration_s[ref_frame])
            cover = np.full(anchor.shape, float(times.duration_s[ref_frame]))
            for k, est in zip(others, pass1, strict=True):
                moved, covered = move_back(frames[k], anchor, est.motion, interp="linear", threads=1)
                acc += moved * float(times.duration_s[k])
                cover += covered * float(times.duration_s[k])
            ref_img = anchor.with_data(np.divide(acc, cover, out=np.zeros_like(acc), where=cover > 0))
            policy = "late-mean"
        else:
            raise InputError(
                f"unknown reference {reference!r}: a frame index, {' or '.join(REFERENCE_POLICIES)}, or an image"
            )

        # ---- 3. estimate the reliable frames
        todo = [k for k in reliable if not (policy in ("frame", "max-uptake") and k == ref_frame)]
        smoothed = _Smoothed(ref_img)
        done = [0]
        lock = threading.Lock()

        def work(k: int) -> tuple[Estimate | None, str | None, float | None]:
            try:
                est = one(ref_img, k)
            except InputError as exc:
                return None, str(exc), None
            sim = _similarity(smoothed, frames[k], est.motion)
            with lock:
                done[0] += 1
                report("frames", done[0] / max(len(todo), 1))
            return est, None, sim

        results = dict(zip(todo, thread_map(work, todo, threads=n_threads), strict=True))
        caught_msgs = [str(w.message) for w in caught if issubclass(w.category, MethodWarning)]
    caught_msgs = _collapse(caught_msgs)
    for msg in caught_msgs:
        warnings.warn(msg, MethodWarning, stacklevel=2)

    # ---- 4. statuses, then carry
    out: dict[int, FrameMotion] = {}
    c = lambda k: None if cnt is None else float(cnt[k])  # noqa: E731
    if policy in ("frame", "max-uptake") and ref_frame is not None:
        out[ref_frame] = FrameMotion(
            ref_frame,
            RigidMotion.identity(),
            "reference",
            f"the reference ({policy})",
            counts=c(ref_frame),
            similarity=1.0,
        )
    for k, (e_k, err, sim) in results.items():
        if e_k is None:
            out[k] = FrameMotion(k, RigidMotion.identity(), "excluded", f"estimation failed: {err}", counts=c(k))
        elif rule.min_similarity is not None and sim is not None and sim < rule.min_similarity:
            out[k] = FrameMotion(
                k,
                e_k.motion,
                "carried",
                f"distribution differs from the reference (similarity {sim:.3f} < {rule.min_similarity:g} "
                "after alignment)",
                estimate=e_k,
                counts=c(k),
                similarity=sim,
            )
        else:
            out[k] = FrameMotion(k, e_k.motion, "estimated", "estimated", estimate=e_k, counts=c(k), similarity=sim)
    for k, (status, why) in pre.items():
        out[k] = FrameMotion(k, RigidMotion.identity(), status, why, counts=c(k))
    good = [k for k, fm in out.items() if fm.status in ("estimated", "reference")]
    if not good:
        first = next((fm.reason for fm in out.values() if fm.reason.startswith("estimation failed")), "")
        raise InputError(
            "no frame could be estimated reliably (every estimate was rejected or failed"
            + (f"; {first}" if first else "")
            + ")"
        )
    when = times.mid_s if times is not None else np.arange(n, dtype=np.float64)
    good_t = np.array([when[k] for k in good])
    for k in range(n):
        fm = out[k]
        if fm.status in ("carried", "excluded"):
            d = np.abs(good_t - when[k])
            near = [g for g, dd in zip(good, d, strict=True) if dd <= d.min() + 1e-9]
            src = max(near)
            out[k] = FrameMotion(
                k,
                out[src].motion,
                fm.status,
                f"{fm.reason}; motion of frame {src}",
                estimate=fm.estimate,
                counts=fm.counts,
                similarity=fm.similarity,
                source=src,
            )
    return SeriesMotion(
        frames=tuple(out[k] for k in range(n)),
        reference=ref_img,
        reference_policy=policy,
        reference_frame=ref_frame,
        late_frames=late,
        times=times,
        method=estimation.label,
        rule=rule,
        seconds=time.perf_counter() - t0,
        warnings=tuple(caught_msgs),
    )


def _collapse(messages: Sequence[str]) -> list[str]:
    """One warning per kind (the text with its numbers left out), the first one's numbers kept and
    how many frames gave that kind said: a 30-frame series does not print 30 near-identical lines."""
    kinds: dict[str, list[str]] = {}
    for m in messages:
        kinds.setdefault(re.sub(r"[-+]?\d[\d.e+-]*", "#", m), []).append(m)
    return [v[0] if len(v) == 1 else f"{v[0]} (and {len(v) - 1} more like it)" for v in kinds.values()]
