"""Fuzzing the DICOM series assembler (issue 25 item 8): shuffled, duplicated and gapped PET series.

A dynamic PET series of 3 frames × 4 slices is built by hand (tests/helpers/pet_dicom.py); each
example deletes instances (single slices or whole frames), copies files (same SOP Instance UID: a
``(copy).dcm`` beside the file or a ``DICOM_backup/`` folder beside ``DICOM/``), clones instances
(new UID, same position and time), shuffles file names and Instance Numbers, and drops or flattens
the timing attributes (no Image Index; Acquisition Time = Series Time, so the Frame Reference Time
must give the starts; neither, so the Content Time must). An oracle computed from the same
operations says what the series is: refused (a clone, slices missing from some frames but not
others, three slices left unevenly spaced, nothing left) or which frames, with which voxels and times. The
property: the reader raises a GcomregError exactly when the oracle refuses, and otherwise returns
exactly the oracle's frames, voxels and times; anything else (a wrong frame, a wrong time, another
exception) fails. Examples are derandomised (fuzz_helpers.fuzz_test); the counts of each outcome
are checked, and printed with ``-s``.
"""

from __future__ import annotations

import copy
import io
import itertools
import shutil
import tempfile
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydicom.uid import generate_uid

from gcomreg.errors import GcomregError
from gcomreg.io.dynamic import read_dynamic
from tests.helpers.fuzz import fuzz_test
from tests.helpers.pet_dicom import SERIES_SECONDS, hms, pt_series, stored_frames

N_FRAMES, N_SLICES = 3, 4
STARTS = [0.0, 10.0, 30.0]
DURATIONS = [10.0, 20.0, 60.0]
SLOPE = 0.5
STORED = stored_frames(N_FRAMES, shape=(N_SLICES, 4, 5), seed=11)
BASE = pt_series(STORED, STARTS, DURATIONS, slope=SLOPE)
INSTANCES = [(t, k) for t in range(N_FRAMES) for k in range(N_SLICES)]
#: Examples of the fuzz test (derandomised).
N_EXAMPLES = 200
#: Timing variants: what the files carry besides Actual Frame Duration.
TIME_MODES = ("normal", "no_image_index", "flat_acquisition", "content_only")


@pytest.fixture(scope="module")
def workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="gcomreg-fuzz-series-") as d:
        yield Path(d)


@dataclass(frozen=True)
class Plan:
    dropped: frozenset[int]  # indices into INSTANCES
    copies: frozenset[int]
    copy_style: str  # "suffix" or "backup"
    clones: frozenset[int]
    names: tuple[int, ...]  # a permutation of the instances: file name order
    instance_numbers: tuple[int, ...]
    time_mode: str


@st.composite
def plans(draw: st.DrawFn) -> Plan:
    n = len(INSTANCES)
    dropped: set[int] = set()
    for t in draw(st.sets(st.integers(0, N_FRAMES - 1), max_size=2)):  # whole frames
        dropped |= {i for i, (tt, _) in enumerate(INSTANCES) if tt == t}
    choice = draw(st.integers(0, 3))
    if choice == 0:  # single slices: frames with a gap
        dropped |= draw(st.sets(st.integers(0, n - 1), min_size=1, max_size=4))
    elif choice == 1:  # one slice position from every frame: a smaller volume, or a hole in it
        k = draw(st.integers(0, N_SLICES - 1))
        dropped |= {i for i, (_, kk) in enumerate(INSTANCES) if kk == k}
    present = sorted(set(range(n)) - dropped)
    copies = draw(st.sets(st.sampled_from(present), max_size=n)) if present else set()
    clones = draw(st.sets(st.sampled_from(present), max_size=1)) if present and draw(st.integers(0, 5)) == 0 else set()
    return Plan(
        frozenset(dropped),
        frozenset(copies),
        draw(st.sampled_from(("suffix", "backup"))),
        frozenset(clones),
        tuple(draw(st.permutations(range(n)))),
        tuple(draw(st.permutations(range(1, n + 1)))),
        draw(st.sampled_from(TIME_MODES)),
    )


@dataclass(frozen=True)
class Expected:
    refused: str  # why, or "" when the series must be read
    frames: tuple[int, ...] = ()
    slices: tuple[int, ...] = ()
    starts: tuple[float, ...] = ()


def oracle(plan: Plan) -> Expected:
    present = [INSTANCES[i] for i in range(len(INSTANCES)) if i not in plan.dropped]
    if not present:
        return Expected("nothing left")
    if plan.clones:
        return Expected("clone")
    by_frame: dict[int, set[int]] = {}
    for t, k in present:
        by_frame.setdefault(t, set()).add(k)
    sets = {frozenset(s) for s in by_frame.values()}
    if len(sets) > 1:
        return Expected("gap")
    slices = sorted(next(iter(sets)))
    if len({b - a for a, b in itertools.pairwise(slices)}) > 1:
        return Expected("missing slice")  # 3 slices unevenly spaced: a slice missing inside
    frames = sorted(by_frame)
    if len(frames) == 1 and plan.time_mode in ("flat_acquisition", "content_only"):
        starts = (0.0,)  # one frame: its Acquisition Time (the Series Time here) is its start
    elif plan.time_mode == "content_only":
        starts = tuple(STARTS[t] + DURATIONS[t] + 5.0 for t in frames)  # pt_series' Content Time
    else:
        starts = tuple(STARTS[t] for t in frames)
    return Expected("", tuple(frames), tuple(slices), starts)


_BYTES: dict[tuple[str, int, int, bool], bytes] = {}


def _instance_bytes(mode: str, i: int, number: int, *, clone: bool) -> bytes:
    """The file of instance ``i`` in a timing ``mode`` with an Instance Number (cached: the same
    bytes recur across examples, and writing DICOM is the slow part of building a case)."""
    key = (mode, i, number, clone)
    if key not in _BYTES:
        t, k = INSTANCES[i]
        ds = copy.deepcopy(BASE[t][k])
        ds.InstanceNumber = number
        if mode != "normal":
            del ds.ImageIndex
        if mode in ("flat_acquisition", "content_only"):
            ds.AcquisitionTime = hms(SERIES_SECONDS)
        if mode == "content_only":
            del ds.FrameReferenceTime
        if clone:
            ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
        buf = io.BytesIO()
        ds.save_as(buf, enforce_file_format=True)
        _BYTES[key] = buf.getvalue()
    return _BYTES[key]


def build(plan: Plan, folder: Path) -> Path:
    """Write the plan's files; returns what to read (the folder, or its parent for a backup)."""
    base = folder / "DICOM"
    base.mkdir(parents=True)
    for i in range(len(INSTANCES)):
        if i in plan.dropped:
            continue
        data = _instance_bytes(plan.time_mode, i, plan.instance_numbers[i], clone=False)
        path = base / f"IM{plan.names[i]:04d}.dcm"
        path.write_bytes(data)
        if i in plan.copies:
            if plan.copy_style == "suffix":
                path.with_name(f"{path.stem} (copy).dcm").write_bytes(data)
            else:
                (folder / "DICOM_backup").mkdir(exist_ok=True)
                (folder / "DICOM_backup" / path.name).write_bytes(data)
        if i in plan.clones:
            clone = _instance_bytes(plan.time_mode, i, plan.instance_numbers[i], clone=True)
            (base / f"CLONE{i:04d}.dcm").write_bytes(clone)
    if not any(base.iterdir()):
        return base
    return folder if plan.copies and plan.copy_style == "backup" else base


def _expected_voxels(t: int, slices: tuple[int, ...]) -> np.ndarray:
    return np.transpose(STORED[t][list(slices)], (2, 1, 0)).astype(np.float32) * SLOPE


@pytest.mark.slow
def test_fuzz_series_assembly_against_the_oracle(workdir: Path) -> None:
    counts: Counter[str] = Counter()
    serial = iter(range(10**9))

    @fuzz_test(N_EXAMPLES)
    @given(plans())
    def one(plan: Plan) -> None:
        folder = workdir / f"case{next(serial)}"
        target = build(plan, folder)
        want = oracle(plan)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                got = read_dynamic(target)
            except GcomregError as exc:
                assert want.refused, f"refused a valid series ({plan}): {exc}"
                counts[f"refused: {want.refused}"] += 1
                return
            finally:
                shutil.rmtree(folder, ignore_errors=True)
        assert not want.refused, f"read a series that must be refused ({want.refused}): {plan}"
        assert len(got) == len(want.frames), plan
        for vol, t in zip(got.volumes, want.frames, strict=True):
            np.testing.assert_array_equal(vol.data, _expected_voxels(t, want.slices))
        assert got.times is not None, plan
        np.testing.assert_allclose(got.times.start_s, want.starts, atol=1e-6)
        np.testing.assert_allclose(got.times.duration_s, [DURATIONS[t] for t in want.frames], atol=1e-9)
        duplicate_warned = any("duplicate file" in str(w.message) for w in caught)
        assert duplicate_warned == bool(plan.copies), plan
        counts["read" + (", with copies" if plan.copies else "") + f" ({plan.time_mode})"] += 1

    one()
    print("\nDICOM series assembly fuzz outcomes:", dict(sorted(counts.items())))
    assert sum(counts.values()) >= 0.9 * N_EXAMPLES
    for outcome in ("refused: clone", "refused: gap", "refused: missing slice"):
        assert counts[outcome] >= 5, counts
    for mode in TIME_MODES:
        assert counts[f"read ({mode})"] + counts[f"read, with copies ({mode})"] >= 5, counts
