"""UTF-8 end to end for Interfile headers (issue 25, item 3).

gcomreg writes headers in UTF-8 and reads them as UTF-8; a header that is not UTF-8 (Latin-1,
from an older tool) is read as Latin-1 with a warning. The issue's case: ``convert proj.nii.gz
Müller.hs`` worked, reading it back failed ("data file MÃ¼ller.s is missing"), the same for
``.hv`` and ``.h00``. Round trips here use non-ASCII file names and folders, through the API and
the command line; a file name that is not UTF-8 on disk (Latin-1 bytes) round-trips too.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import MethodWarning
from gcomreg.geometry import AcquisitionGeometry, EnergyWindow, ProjectionData
from gcomreg.io.images import read_projection_file, read_volume, write_image, write_projection_file
from gcomreg.io.interfile import companion_files, read_interfile_header
from gcomreg.volume import Volume

NAMES = ["Müller", "Dürer Ölmotor", "José-Ñandú", "Łódź", "日本語", "Ελληνικά"]
WINDOWS = (EnergyWindow("photopeak", 140.5, 28.1), EnergyWindow("scatter_lower", 120.0, 6.0))


def _data() -> ProjectionData:
    angles = tuple(float(a) for a in (10.0 + 30.0 * np.arange(12)) % 360.0)
    g = AcquisitionGeometry(angles_deg=angles, radius_mm=(210.0,), n_u=6, n_v=5, bin_mm=4.0, windows=WINDOWS)
    rng = np.random.default_rng(7)
    return ProjectionData(g, {w.name: rng.poisson(6.0, (12, 6, 5)).astype(np.float32) for w in WINDOWS})


def _volume() -> Volume:
    return Volume(np.random.default_rng(8).random((5, 4, 3)).astype(np.float32), np.diag([2.0, 2.0, 3.0, 1.0]))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("suffix", [".hs", ".h00"])
def test_projections_with_non_ascii_names_and_folders_round_trip(tmp_path, name, suffix):
    folder = tmp_path / f"{name} folder" / "Ünter"
    path = folder / f"{name}{suffix}"
    data = _data()
    write_projection_file(path, data)
    head = path.read_bytes()
    assert name.encode("utf-8") in head, "the data file's name is written in UTF-8"
    head.decode("utf-8")  # the whole header is UTF-8
    back = read_projection_file(path)
    for w in WINDOWS:  # every window file found again, by its non-ASCII name
        np.testing.assert_array_equal(back.windows[w.name], data.windows[w.name])
    assert all(p.exists() for p in companion_files(path)), "the dependencies name real files"


@pytest.mark.parametrize("name", NAMES)
def test_images_with_non_ascii_names_and_folders_round_trip(tmp_path, name):
    path = tmp_path / f"Ordner {name}" / f"{name}.hv"
    vol = _volume()
    write_image(path, vol)
    back = read_volume(path)
    np.testing.assert_array_equal(back.data, vol.data)
    np.testing.assert_allclose(back.affine, vol.affine)


def test_the_issues_commands_round_trip(tmp_path, capsys):
    """`convert proj.nii.gz Müller.hs` and back, the same for .h00 and .hv, in a non-ASCII folder."""
    d = tmp_path / "Patiént Müller"
    write_projection_file(d / "proj.nii.gz", _data())
    write_image(d / "img.nii.gz", _volume())
    for src, out, back in [
        ("proj.nii.gz", "Müller.hs", "b1.nii.gz"),
        ("proj.nii.gz", "Müller.h00", "b2.nii.gz"),
        ("img.nii.gz", "Müller.hv", "b3.nii.gz"),
    ]:
        assert main(["convert", str(d / src), str(d / out)]) == 0
        assert main(["convert", str(d / out), str(d / back)]) == 0, capsys.readouterr().err
    np.testing.assert_array_equal(
        read_projection_file(d / "b1.nii.gz").photopeak, read_projection_file(d / "proj.nii.gz").photopeak
    )


def test_a_latin1_header_from_another_tool_is_read_with_a_warning(tmp_path):
    """A header in Latin-1 naming ``Müller.s`` (an older tool's way), the data file named in UTF-8
    on disk as usual today: read, with a warning that names the file and the encoding."""
    write_projection_file(
        tmp_path / "Müller.hs",
        ProjectionData(_data().geometry.with_windows(WINDOWS[:1]), {"photopeak": _data().photopeak}),
    )
    text = (tmp_path / "Müller.hs").read_text(encoding="utf-8")
    latin = tmp_path / "Müller_latin1.hs"
    latin.write_bytes(text.encode("latin-1"))
    with pytest.warns(MethodWarning, match=r"Müller_latin1\.hs: the header is not UTF-8 .* read as Latin-1"):
        back = read_projection_file(latin)
    np.testing.assert_array_equal(back.photopeak, read_projection_file(tmp_path / "Müller.hs").photopeak)
    with pytest.warns(MethodWarning):
        h = read_interfile_header(latin)
    assert h.encoding == "latin-1" and h.get("name of data file") == "Müller.s"


def test_an_ascii_or_utf8_header_is_read_without_a_warning(tmp_path, recwarn):
    write_image(tmp_path / "Müller.hv", _volume())
    read_volume(tmp_path / "Müller.hv")
    assert not [w for w in recwarn if issubclass(w.category, MethodWarning)]
    bom = tmp_path / "bom.hv"  # a UTF-8 byte-order mark, as some Windows editors write
    bom.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "Müller.hv").read_bytes())
    (tmp_path / "bom.v").write_bytes((tmp_path / "Müller.v").read_bytes())
    bom.write_bytes(bom.read_bytes().replace("Müller.v".encode(), b"bom.v"))
    np.testing.assert_array_equal(read_volume(bom).data, read_volume(tmp_path / "Müller.hv").data)


@pytest.mark.skipif(sys.platform != "linux", reason="file names as raw bytes: Linux file systems")
def test_a_file_name_that_is_not_utf8_on_disk_round_trips(tmp_path):
    """A Latin-1 ``ä`` in a file name (byte 0xE4, undecodable as UTF-8: Python's surrogate escape)
    was an internal error on writing the header; now the header names the data file in the very
    bytes on disk, and reading finds it (with the warning that the header is not UTF-8)."""
    name = os.fsdecode(b"L\xe4nge.hs")
    data = _data()
    write_projection_file(tmp_path / name, data)
    assert b"L\xe4nge.s" in (tmp_path / name).read_bytes() and (tmp_path / os.fsdecode(b"L\xe4nge.s")).exists()
    with pytest.warns(MethodWarning, match="not UTF-8"):
        back = read_projection_file(tmp_path / name)
    np.testing.assert_array_equal(back.photopeak, data.photopeak)
