"""Hardening of the I/O side (issue 11), one section per class of failure:

1. nothing gcomreg did not write is ever deleted (DICOM folders and files, ``--overwrite``);
2. atomic writes done right (fsync, umask permissions without touching the umask);
3. commands with several outputs are all or nothing, and check every output first;
4. malformed input is a clean error (size claims checked before allocating; peak memory);
5. suspicious results get a word (moved frames and motion states that leave the grid).
"""

from __future__ import annotations

import gzip
import os
import stat
import struct
import threading
import time
import tracemalloc
import warnings
from pathlib import Path

import nibabel as nib
import numpy as np
import pydicom
import pytest

from gcomreg.cli.main import main
from gcomreg.compensate.summation import sum_frames
from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import ProjectionData
from gcomreg.io import atomic
from gcomreg.io.atomic import atomic_path, atomic_write_text, check_writable, output_transaction
from gcomreg.io.dicom import read_dicom_series, write_dicom_image
from gcomreg.io.dicom.common import OUTPUT_MARKER
from gcomreg.io.images import write_image
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import read_nifti_series, write_nifti
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import OsemSettings, reconstruct_motion
from gcomreg.schedule import alternating
from gcomreg.volume import Volume
from tests.helpers.dicom import mr_slice
from tests.helpers.spect import make_geometry


def _vol(shape=(8, 8, 6), value: float = 1.0) -> Volume:
    data = np.zeros(shape, np.float32)
    data[2:-2, 2:-2, 1:-1] = value
    return Volume(data, np.diag([3.0, 3.0, 4.0, 1.0]))


def _clinical_series(folder: Path, n: int = 3) -> dict[str, bytes]:
    """A hand-built MR series (not written by gcomreg), as a clinic would have it."""
    folder.mkdir(parents=True)
    uid = pydicom.uid.generate_uid()
    for k in range(n):
        ds = mr_slice(
            np.full((4, 5), 100 + k, np.uint16),
            ipp=(0.0, 0.0, 2.0 * k),
            iop=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            series_uid=uid,
            instance=k + 1,
        )
        ds.save_as(str(folder / f"IM{k:04d}"), enforce_file_format=True)
    return {f.name: f.read_bytes() for f in folder.iterdir()}


def _contents(folder: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in folder.iterdir()}


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    code = main(args)
    return code, capsys.readouterr().err


# ============================================================ 1. no data loss
def test_convert_into_a_clinical_dicom_folder_is_refused_and_the_folder_kept(tmp_path, capsys):
    ct = tmp_path / "ct"
    before = _clinical_series(ct)
    write_nifti(tmp_path / "mov.nii.gz", _vol())
    code, err = _run(["convert", str(tmp_path / "mov.nii.gz"), str(ct)], capsys)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error:")
    assert "--overwrite" in lines[0] and "new folder" in lines[0]
    assert _contents(ct) == before  # every byte of the series is still there
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ct", "mov.nii.gz"]  # no temporaries


def test_overwrite_replaces_a_folder_of_dicom_files_only(tmp_path, capsys):
    ct = tmp_path / "ct"
    _clinical_series(ct)
    write_nifti(tmp_path / "mov.nii.gz", _vol())
    code, err = _run(["convert", str(tmp_path / "mov.nii.gz"), str(ct), "--overwrite", "-q"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in ct.iterdir()) == [OUTPUT_MARKER, "0001.dcm"]
    # a folder that holds anything but DICOM files is never replaced, --overwrite or not
    notes = tmp_path / "notes"
    _clinical_series(notes)
    (notes / "report.txt").write_text("keep me")
    before = _contents(notes)
    code, err = _run(["convert", str(tmp_path / "mov.nii.gz"), str(notes), "--overwrite"], capsys)
    assert code == 1 and "report.txt" in err and "new or empty folder" in err
    assert _contents(notes) == before


def test_own_output_is_replaced_but_not_once_someone_else_adds_to_it(tmp_path):
    out = tmp_path / "recon"
    write_image(out, [_vol(), _vol(value=2.0)])
    write_image(out, _vol(value=3.0))  # our own earlier output for this path: replaced
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "0001.dcm"]
    np.testing.assert_allclose(read_dicom_series(out)[0].data.max(), 3.0)
    (out / "0002.dcm").write_bytes((out / "0001.dcm").read_bytes())  # a file we did not write
    with pytest.raises(InputError, match="did not write"):
        write_image(out, _vol())
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "0001.dcm", "0002.dcm"]


def test_a_copied_output_folder_is_not_ours_at_its_new_path(tmp_path):
    out = tmp_path / "recon"
    write_image(out, _vol())
    moved = tmp_path / "elsewhere"
    os.rename(out, moved)  # the marker names the old path
    with pytest.raises(InputError, match="--overwrite"):
        write_image(moved, _vol())
    write_image(moved, _vol(), overwrite=True)


def test_an_existing_dicom_file_is_replaced_only_if_gcomreg_wrote_it(tmp_path, capsys):
    foreign = tmp_path / "slice.dcm"
    ds = mr_slice(
        np.ones((4, 5), np.uint16), ipp=(0.0, 0.0, 0.0), iop=(1, 0, 0, 0, 1, 0), series_uid=pydicom.uid.generate_uid()
    )
    ds.save_as(str(foreign), enforce_file_format=True)
    before = foreign.read_bytes()
    with pytest.raises(InputError, match="not written by gcomreg"):
        write_dicom_image(foreign, _vol())
    assert foreign.read_bytes() == before
    ours = write_dicom_image(tmp_path / "ours.dcm", _vol())
    write_dicom_image(ours, _vol(value=5.0))  # ours: replaced
    write_nifti(tmp_path / "v.nii.gz", _vol())
    code, err = _run(["convert", str(tmp_path / "v.nii.gz"), str(foreign)], capsys)
    assert code == 1 and "--overwrite" in err and foreign.read_bytes() == before
    code, err = _run(["convert", str(tmp_path / "v.nii.gz"), str(foreign), "--overwrite", "-q"], capsys)
    assert code == 0 and foreign.read_bytes() != before


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_new_files_and_folders_get_the_umask_permissions(tmp_path, mask):
    old = os.umask(mask)
    try:
        folder = write_image(tmp_path / "deep" / "dcm", [_vol(), _vol()])
        nii = write_nifti(tmp_path / "a.nii.gz", _vol())
        atomic_write_text(tmp_path / "t.json", "{}")
    finally:
        os.umask(old)
    for d in (tmp_path / "deep", folder):
        assert stat.S_IMODE(d.stat().st_mode) == 0o777 & ~mask, d
    for f in (folder / "0001.dcm", folder / OUTPUT_MARKER, nii, tmp_path / "t.json"):
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~mask, f


# ============================================================ 2. atomic writes done right
def test_writes_fsync_the_file_and_its_folder(tmp_path, monkeypatch):
    synced: list[str] = []
    real = os.fsync

    def spy(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else "?")
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    atomic_write_text(tmp_path / "a.txt", "hello")
    assert len(synced) == 2
    assert ".a.txt." in synced[0] and synced[1] == str(tmp_path)  # the temporary, then the folder
    synced.clear()
    write_image(tmp_path / "d", _vol())
    assert any(s.endswith("0001.dcm") for s in synced) and str(tmp_path) in synced


def test_the_umask_is_never_changed_even_under_threads(tmp_path, monkeypatch):
    def forbidden(_mask: int) -> int:
        raise AssertionError("os.umask changed the whole process's umask")

    mask = os.umask(0o022)
    os.umask(mask)
    monkeypatch.setattr(os, "umask", forbidden)
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for j in range(5):
                atomic_write_text(tmp_path / f"t{k}_{j}.txt", "x")
            write_nifti(tmp_path / f"v{k}.nii", _vol())
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    modes = {stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {0o666 & ~mask}
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk died")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


# ============================================================ 3. all or nothing
def test_estimate_with_an_unwritable_itk_path_fails_first_and_writes_nothing(tmp_path, capsys, monkeypatch):
    import gcomreg.estimate as est  # the command imports its core when it runs

    def never(*_a, **_k):  # proves the check happens before the search
        raise AssertionError("the estimation ran although an output cannot be written")

    monkeypatch.setattr(est, "estimate_motion", never)
    write_nifti(tmp_path / "ref.nii.gz", _vol())
    (tmp_path / "afile").write_text("a file, not a folder")
    t0 = time.perf_counter()
    code, err = _run(
        [
            "estimate",
            str(tmp_path / "ref.nii.gz"),
            str(tmp_path / "ref.nii.gz"),
            "-o",
            str(tmp_path / "m.json"),
            "--itk-out",
            str(tmp_path / "afile" / "x.tfm"),
            "-q",
        ],
        capsys,
    )
    seconds = time.perf_counter() - t0
    assert code == 1 and "afile" in err and err.startswith("Error:") and "internal" not in err
    assert seconds < 5.0
    assert not (tmp_path / "m.json").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_transaction_commits_all_outputs_or_none(tmp_path):
    a, b = tmp_path / "new" / "a.txt", tmp_path / "new" / "b.txt"
    with pytest.raises(RuntimeError), output_transaction([a, b]):
        atomic_write_text(a, "A")
        assert not a.exists()  # staged, not yet in place
        raise RuntimeError("the computation failed after the first output")
    assert not (tmp_path / "new").exists()  # the folder made for them is gone too
    with output_transaction([a, b]):
        atomic_write_text(a, "A")
        atomic_write_text(b, "B")
        with output_transaction([b]):  # a nested transaction joins the outer one
            atomic_write_text(b, "B2")
        assert not a.exists() and not b.exists()
    assert a.read_text() == "A" and b.read_text() == "B2"
    assert sorted(p.name for p in a.parent.iterdir()) == ["a.txt", "b.txt"]


def test_a_failing_commit_puts_the_earlier_files_back(tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old A")
    real = os.replace
    calls = {"n": 0}

    def flaky(src, dst):  # type: ignore[no-untyped-def]
        if Path(dst) == b:
            raise OSError("the disk went away")
        calls["n"] += 1
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="went away"), output_transaction([a, b]):
        atomic_write_text(a, "new A")
        atomic_write_text(b, "new B")
    monkeypatch.setattr(os, "replace", real)
    assert a.read_text() == "old A" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_simulate_acquisition_writes_its_four_files_or_none(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    bad = tmp_path / "afile" / "s.json"
    code, err = _run(
        [
            "simulate",
            "acquisition",
            "mcat",
            "--size",
            "16",
            "-o",
            str(tmp_path / "p.nii.gz"),
            "--schedule-out",
            str(bad),
            "-q",
        ],
        capsys,
    )
    assert code == 1 and "afile" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_check_writable_refuses_folders_files_and_missing_rights(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        check_writable(tmp_path / "d")
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        check_writable(tmp_path / "f", folder=True)
    with pytest.raises(InputError, match="not a folder"):
        check_writable(tmp_path / "f" / "x.json")
    check_writable(tmp_path / "new" / "deeper" / "x.json")  # creatable: fine, nothing created
    assert not (tmp_path / "new").exists()
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        with pytest.raises(InputError, match="not writable"):
            check_writable(ro / "x.json")


# ============================================================ 4. malformed input
def _claim_600_cubed_in_100_bytes(gz: bool) -> bytes:
    """A NIfTI-1 header claiming 600³ float32 voxels (864 MB) in a file of exactly 100 bytes:
    gzip-compressed with incompressible padding, or (uncompressed) the first 100 header bytes."""
    hdr = nib.Nifti1Header()
    hdr.set_data_shape((600, 600, 600))
    hdr.set_data_dtype(np.float32)
    raw = bytes(hdr.binaryblock) + b"\0\0\0\0"
    if not gz:
        return raw[:100]
    pad = np.random.default_rng(0).bytes(200)
    for k in range(200):
        out = gzip.compress(raw + pad[:k], mtime=0)
        if len(out) == 100:
            return out
    raise AssertionError("no padding gives 100 bytes")


@pytest.mark.parametrize("gz", [False, True])
def test_a_header_claiming_600_cubed_in_100_bytes_is_refused_in_little_memory(tmp_path, gz):
    path = tmp_path / ("big.nii.gz" if gz else "big.nii")
    path.write_bytes(_claim_600_cubed_in_100_bytes(gz))
    assert path.stat().st_size == 100
    expected = "600x600x600 voxels of float32.*cannot hold" if gz else "too short for a NIfTI header"
    tracemalloc.start()
    try:
        with pytest.raises(FileFormatError, match=expected):
            read_nifti_series(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2**20, f"peak {peak} bytes for an 864 MB claim"  # not 864e6
    # the same claim with the whole header present (452 bytes) is refused as cheaply
    hdr = nib.Nifti1Header()
    hdr.set_data_shape((600, 600, 600))
    hdr.set_data_dtype(np.float32)
    (tmp_path / "hdr.nii").write_bytes(bytes(hdr.binaryblock) + bytes(104))
    with pytest.raises(FileFormatError, match=r"claims 600x600x600.*holds 452 bytes"):
        read_nifti_series(tmp_path / "hdr.nii")


def test_truncated_and_impossible_nifti_are_named(tmp_path):
    good = nib.Nifti1Image(np.ones((6, 5, 4), np.float32), np.eye(4)).to_bytes()
    (tmp_path / "cut.nii").write_bytes(good[:400])
    with pytest.raises(FileFormatError, match="holds 400 bytes"):
        read_nifti_series(tmp_path / "cut.nii")
    (tmp_path / "cut.nii.gz").write_bytes(gzip.compress(good)[:-30])
    with pytest.raises(FileFormatError, match=r"truncated|corrupt"):
        read_nifti_series(tmp_path / "cut.nii.gz")
    claim = bytearray(good)
    struct.pack_into("<3h", claim, 42, 20, 20, 20)  # 32 kB claimed: within deflate's ratio
    (tmp_path / "claim.nii.gz").write_bytes(gzip.compress(bytes(claim)))
    with pytest.raises(FileFormatError, match="holds 832 bytes when decompressed"):
        read_nifti_series(tmp_path / "claim.nii.gz")  # decided by ISIZE, then by streaming
    neg = bytearray(good)
    struct.pack_into("<h", neg, 44, -5)
    (tmp_path / "neg.nii").write_bytes(bytes(neg))
    with pytest.raises(FileFormatError, match=r"impossible image size|cannot read"):
        read_nifti_series(tmp_path / "neg.nii")


def test_a_multi_member_gzip_nifti_still_reads(tmp_path):
    # gzip's ISIZE only counts the last member: the size check must not trust it blindly
    data = np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4)
    raw = nib.Nifti1Image(data, np.eye(4)).to_bytes()
    (tmp_path / "mm.nii.gz").write_bytes(gzip.compress(raw[:300]) + gzip.compress(raw[300:]))
    np.testing.assert_array_equal(read_nifti_series(tmp_path / "mm.nii.gz")[0].data, data)


def test_non_numeric_dicom_integers_and_truncated_pixels_are_named(tmp_path):
    src = write_dicom_image(tmp_path / "a.dcm", _vol())
    ds = pydicom.dcmread(str(src))
    tag = pydicom.tag.Tag("NumberOfFrames")
    ds._dict[tag] = pydicom.dataelem.RawDataElement(tag, "IS", 4, b"abc ", 0, False, True)
    ds.save_as(str(tmp_path / "b.dcm"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(FileFormatError, match="NumberOfFrames is not an integer"):
            read_dicom_series(tmp_path / "b.dcm")
    raw = src.read_bytes()
    (tmp_path / "cut.dcm").write_bytes(raw[: len(raw) - 100])
    with pytest.raises(FileFormatError, match="truncated") as info:
        read_dicom_series(tmp_path / "cut.dcm")
    assert "decoder" not in str(info.value)  # not a codec problem


def test_motion_file_fields_of_the_wrong_type_are_named(tmp_path):
    doc = (
        '{"schema": "gcomreg-motion/1", "frames": [{"matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],'
        '[0,0,0,1]], "center_mm": [1, 2], "index": "zero"}]}'
    )
    (tmp_path / "m.json").write_text(doc)
    with pytest.raises(FileFormatError, match="'index' must be an integer"):
        read_motion_file(tmp_path / "m.json")
    (tmp_path / "m.json").write_text(doc.replace('"index": "zero"', '"index": 0'))
    with pytest.raises(FileFormatError, match=r"center_mm.*3 finite numbers"):
        read_motion_file(tmp_path / "m.json")


# ============================================================ 5. suspicious results
def test_sum_warns_when_a_moved_frame_leaves_the_grid(tmp_path, capsys):
    frames = [_vol(), _vol()]
    with pytest.warns(MethodWarning, match=r"frame 1: .*outside the image grid"):
        sum_frames(frames, [RigidMotion.identity(), RigidMotion.from_translation((30.0, 0, 0))])
    with warnings.catch_warnings():
        warnings.simplefilter("error", MethodWarning)  # a small motion: no word
        sum_frames(frames, [RigidMotion.identity(), RigidMotion.from_translation((1.0, 0, 0))])


def test_recon_mc_warns_when_a_motion_state_leaves_the_grid():
    g = make_geometry(n_u=16, n_v=6, n_views=6)
    y = np.ones((6, 16, 6), np.float32)
    data = ProjectionData(geometry=g, windows={"photopeak": y})
    far = RigidMotion.from_translation((200.0, 0.0, 0.0))  # the grid is 64 mm wide
    with pytest.warns(MethodWarning, match=r"motion state 2 .*outside the image grid"):
        reconstruct_motion(
            data, alternating((RigidMotion.identity(), far), n_views=6), osem=OsemSettings(iterations=1, subsets=2)
        )
    near = RigidMotion.from_translation((2.0, 0.0, 0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error", MethodWarning)
        reconstruct_motion(
            data, alternating((RigidMotion.identity(), near), n_views=6), osem=OsemSettings(iterations=1, subsets=2)
        )


def test_atomic_module_never_calls_umask():
    source = Path(atomic.__file__).read_text()
    assert "os.umask(" not in source


def test_commands_refuse_a_foreign_dicom_output_before_computing(tmp_path, capsys, monkeypatch):
    import gcomreg.compensate.summation as sm  # the commands import their cores when they run
    import gcomreg.recon.osem as rc

    def never(*_a, **_k):
        raise AssertionError("the computation ran although the output would be refused")

    monkeypatch.setattr(rc, "reconstruct", never)
    monkeypatch.setattr(sm, "sum_frames", never)
    ct = tmp_path / "ct"
    before = _clinical_series(ct)
    write_nifti(tmp_path / "a.nii.gz", _vol())
    g = make_geometry(n_u=8, n_v=6, n_views=4)
    from gcomreg.io.projections import write_projections

    write_projections(
        tmp_path / "p.nii.gz", ProjectionData(geometry=g, windows={"photopeak": np.ones((4, 8, 6), np.float32)})
    )
    import gcomreg.simulate.acquisition as sim

    monkeypatch.setattr(sim, "simulate_acquisition", never)
    foreign = tmp_path / "f.dcm"
    mr_slice(
        np.ones((4, 5), np.uint16), ipp=(0.0, 0.0, 0.0), iop=(1, 0, 0, 0, 1, 0), series_uid=pydicom.uid.generate_uid()
    ).save_as(str(foreign), enforce_file_format=True)
    foreign_bytes = foreign.read_bytes()
    g16 = Volume(np.ones((16, 16, 16), np.float32), np.diag([4.0, 4.0, 4.0, 1.0]))
    write_nifti(tmp_path / "act.nii.gz", g16)
    write_nifti(tmp_path / "mu.nii.gz", g16.with_data(np.full((16, 16, 16), 0.15, np.float32)))
    cases = [
        ["sum", str(tmp_path / "a.nii.gz"), "--no-compensation", "-o", str(ct)],
        ["reconstruct", str(tmp_path / "p.nii.gz"), "-o", str(ct)],
        ["reconstruct", str(tmp_path / "p.nii.gz"), "-o", str(ct / "IM0000"), "--format", "dicom"],
        [
            "simulate",
            "project",
            str(tmp_path / "act.nii.gz"),
            "--mu",
            str(tmp_path / "mu.nii.gz"),
            "--counts-total",
            "1000",
            "-o",
            str(foreign),
        ],
        ["convert", str(tmp_path / "a.nii.gz"), str(foreign)],
    ]
    for args in cases:
        code, err = _run(args, capsys)
        assert code == 1 and err.startswith("Error:") and "internal" not in err, (args, err)
        assert "--overwrite" in err or "not a folder" in err, (args, err)
    assert _contents(ct) == before and foreign.read_bytes() == foreign_bytes


def test_simulate_phantom_dicom_into_a_folder_with_a_foreign_file_writes_nothing(tmp_path, capsys):
    out = tmp_path / "ph"
    out.mkdir()
    foreign = mr_slice(
        np.ones((4, 5), np.uint16), ipp=(0.0, 0.0, 0.0), iop=(1, 0, 0, 0, 1, 0), series_uid=pydicom.uid.generate_uid()
    )
    foreign.save_as(str(out / "mu.dcm"), enforce_file_format=True)
    before = _contents(out)
    code, err = _run(["simulate", "phantom", "mcat", "--size", "16", "--format", "dicom", "-o", str(out), "-q"], capsys)
    assert code == 1 and "mu.dcm" in err and "--overwrite" in err
    assert _contents(out) == before  # not even activity.dcm, which had no conflict
    code, err = _run(
        ["simulate", "phantom", "mcat", "--size", "16", "--format", "dicom", "-o", str(out), "-q", "--overwrite"],
        capsys,
    )
    assert code == 0, err
    assert {"activity.dcm", "mu.dcm", "heart.dcm", "labels.nii.gz", "labels.json", "motion.json"} <= {
        p.name for p in out.iterdir()
    }


def test_compare_polar_checks_its_csv_before_drawing(tmp_path, capsys):
    write_nifti(tmp_path / "a.nii.gz", _vol())
    (tmp_path / "afile").write_text("x")
    code, err = _run(
        [
            "compare",
            "polar",
            str(tmp_path / "a.nii.gz"),
            "-o",
            str(tmp_path / "p.png"),
            "--segments-csv",
            str(tmp_path / "afile" / "s.csv"),
        ],
        capsys,
    )
    assert code == 1 and "afile" in err
    assert not (tmp_path / "p.png").exists()
