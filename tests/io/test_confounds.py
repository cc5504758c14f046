"""The confounds table (gcomreg.io.confounds): fMRIPrep/PETPrep column names, units and values, the
framewise displacement computed here by hand, the sidecar describing the columns."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gcomreg.errors import FileFormatError
from gcomreg.io.confounds import CONFOUND_COLUMNS, read_confounds, write_confounds
from gcomreg.motion import RigidMotion
from gcomreg.timing import FrameTimes

CENTER = (1.0, -2.0, 15.0)
MOTIONS = [
    RigidMotion.identity(),
    RigidMotion.from_euler((2.0, 0.0, 0.0), translation_mm=(1.0, 0.0, -0.5), center_mm=CENTER),
    RigidMotion.from_euler((2.0, -1.0, 3.0), translation_mm=(1.5, 2.0, -0.5), center_mm=CENTER),
]


def test_columns_units_and_values(tmp_path):
    t = FrameTimes.from_lists([0, 60, 120], [60, 60, 300])
    p = write_confounds(
        tmp_path / "c_desc-confounds_timeseries.tsv",
        MOTIONS,
        center_mm=CENTER,
        times=t,
        statuses=["reference", "estimated", "carried"],
    )
    header = p.read_text().splitlines()[0].split("\t")
    assert (
        header[:7]
        == list(CONFOUND_COLUMNS)
        == ["trans_x", "trans_y", "trans_z", "rot_x", "rot_y", "rot_z", "framewise_displacement"]
    )
    assert header[7:] == ["frame_start_s", "frame_duration_s", "motion_status"]
    c = read_confounds(p)
    # translations about the centre (mm), rotations in radians (Euler Rz·Ry·Rx)
    assert c["trans_x"][1] == pytest.approx(1.0) and c["trans_z"][1] == pytest.approx(-0.5)
    assert c["rot_x"][1] == pytest.approx(math.radians(2.0))
    assert c["rot_y"][2] == pytest.approx(math.radians(-1.0)) and c["rot_z"][2] == pytest.approx(math.radians(3.0))
    assert c["trans_y"][2] == pytest.approx(2.0)
    # framewise displacement by hand (Power et al. 2012, r = 50 mm), n/a for the first frame
    fd1 = 1.0 + 0.0 + 0.5 + 50.0 * math.radians(2.0)
    fd2 = 0.5 + 2.0 + 0.0 + 50.0 * (math.radians(1.0) + math.radians(3.0))
    assert c["framewise_displacement"][0] is None
    assert p.read_text().splitlines()[1].split("\t")[6] == "n/a"
    assert c["framewise_displacement"][1] == pytest.approx(fd1)
    assert c["framewise_displacement"][2] == pytest.approx(fd2)
    assert c["frame_duration_s"] == [60.0, 60.0, 300.0] and c["motion_status"][2] == "carried"
    side = json.loads(p.with_suffix(".json").read_text())
    assert side["trans_x"]["Units"] == "mm" and side["rot_z"]["Units"] == "rad"
    assert side["framewise_displacement"]["RadiusMm"] == 50.0


def test_without_times_and_statuses_only_the_standard_columns(tmp_path):
    p = write_confounds(tmp_path / "c.tsv", MOTIONS[:2], center_mm=CENTER)
    assert list(read_confounds(p)) == list(CONFOUND_COLUMNS)
    with pytest.raises(FileFormatError):
        write_confounds(tmp_path / "c.csv", MOTIONS, center_mm=CENTER)
    with pytest.raises(FileFormatError):
        write_confounds(tmp_path / "d.tsv", MOTIONS, center_mm=CENTER, statuses=["estimated"])
    assert not (tmp_path / "d.tsv").exists() and not (tmp_path / "d.json").exists()


def test_pandas_free_reading_matches_numpy_loadtxt(tmp_path):
    p = write_confounds(tmp_path / "c.tsv", MOTIONS, center_mm=CENTER)
    arr = np.genfromtxt(p, delimiter="\t", names=True, missing_values="n/a")
    assert np.isnan(arr["framewise_displacement"][0])
    assert arr["rot_x"][1] == pytest.approx(math.radians(2.0))
