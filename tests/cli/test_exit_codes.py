"""One exit-code policy for every command (docs/conventions.md, "Errors and outputs").

2: the command line itself is wrong (an unknown or malformed option, options that need or
exclude each other); 1: a file named on it is missing, unreadable, of an unknown format or
does not fit. Either way: one ``Error:`` line on stderr, no traceback, nothing written.
"""

from __future__ import annotations

import pytest

from gcomreg.cli.main import COMMANDS, main

#: A command line of every (sub)command whose first input file does not exist.
MISSING_INPUT = {
    "simulate project": [
        "simulate",
        "project",
        "NO.nii.gz",
        "--mu",
        "NO_mu.nii.gz",
        "--counts-total",
        "1e5",
        "-o",
        "OUT.nii.gz",
    ],
    "simulate noise": ["simulate", "noise", "NO.nii.gz", "--seed", "1", "-o", "OUT.nii.gz"],
    "simulate acquisition": ["simulate", "acquisition", "mcat", "--states", "NO.json", "-o", "OUT.nii.gz"],
    "reconstruct": ["reconstruct", "NO.nii.gz", "-o", "OUT.nii.gz"],
    "recon-mc": ["recon-mc", "NO.nii.gz", "--schedule", "NO.json", "-o", "OUT.nii.gz"],
    "estimate": ["estimate", "NO.nii.gz", "NO2.nii.gz", "-o", "OUT.json"],
    "estimate-projections": ["estimate-projections", "NO.nii.gz", "-o", "OUT.json"],
    "realign": ["realign", "NO.nii.gz", "NO2.nii.gz", "--mu", "NO_mu.nii.gz", "-o", "OUT.json"],
    "sum": ["sum", "NO.nii.gz", "--no-compensation", "-o", "OUT.nii.gz"],
    "compare images": ["compare", "images", "NO.nii.gz", "NO2.nii.gz"],
    "compare motion": ["compare", "motion", "NO.json", "--truth", "NO2.json"],
    "compare slices": ["compare", "slices", "NO.nii.gz", "-o", "OUT.png"],
    "compare polar": ["compare", "polar", "NO.nii.gz", "-o", "OUT.png"],
    "convert": ["convert", "NO.nii.gz", "OUT.nii.gz"],
    "convert --like": ["convert", "NO.nii.gz", "OUT.dcm", "--like", "NO_dicom"],
    "motion invert": ["motion", "invert", "NO.json", "-o", "OUT.json"],
    "motion compose": ["motion", "compose", "NO.json", "NO2.json", "-o", "OUT.json"],
    "motion export": ["motion", "export", "NO.json", "--itk-out", "OUT.tfm"],
    "run": ["run", "NO.yaml", "--output", "OUT"],
}

#: A command line of every command that is wrong before any file is read.
USAGE = {
    "simulate phantom": ["simulate", "phantom", "mcat", "-o", "OUT", "--position", "2", "--rotate-deg", "1", "0", "0"],
    "simulate project": ["simulate", "project", "NO.nii.gz", "--mu", "NO.nii.gz", "-o", "OUT.nii.gz"],
    "simulate acquisition": [
        "simulate",
        "acquisition",
        "mcat",
        "--counts-heart",
        "1",
        "--counts-total",
        "1",
        "-o",
        "OUT.nii.gz",
    ],
    "reconstruct": ["reconstruct", "NO.nii.gz", "--mu-motion", "NO.json", "-o", "OUT.nii.gz"],
    "recon-mc": ["recon-mc", "NO.nii.gz", "-o", "OUT.nii.gz"],
    "estimate": ["estimate", "NO.nii.gz", "-o", "OUT.json", "--sigmas-vox", "1:2"],
    "realign": ["realign", "NO.nii.gz", "NO2.nii.gz", "-o", "OUT.json"],
    "estimate-projections": ["estimate-projections", "NO.nii.gz", "-o", "OUT.json", "--rounds", "0"],
    "sum": ["sum", "NO.nii.gz", "-o", "OUT.nii.gz"],
    "compare slices --at": ["compare", "slices", "NO.nii.gz", "-o", "OUT.png", "--at", "heart", "--at", "1", "2", "3"],
    "compare slices --lv-label": ["compare", "slices", "NO.nii.gz", "-o", "OUT.png", "--lv-label", "lv_wall"],
    "compare polar": ["compare", "polar", "NO.nii.gz", "-o", "OUT.png", "--normalize", "sum"],
    "convert": ["convert", "NO.nii.gz"],
    "motion export": ["motion", "export", "NO.json"],
    "run": ["run", "NO.yaml", "--jobs", "0"],
}


def _run(tmp_path, monkeypatch, capsys, argv):
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    _, err = capsys.readouterr()
    return code, err


def _one_error_line(err: str) -> bool:
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("Error:") and "Traceback" not in err


@pytest.mark.parametrize("name", sorted(MISSING_INPUT))
def test_a_missing_input_file_exits_1_with_one_error_line(name, tmp_path, monkeypatch, capsys):
    code, err = _run(tmp_path, monkeypatch, capsys, MISSING_INPUT[name])
    assert code == 1, err
    assert _one_error_line(err), err
    assert list(tmp_path.iterdir()) == [], "nothing written"


@pytest.mark.parametrize("name", sorted(USAGE))
def test_a_usage_error_exits_2_with_one_error_line(name, tmp_path, monkeypatch, capsys):
    code, err = _run(tmp_path, monkeypatch, capsys, USAGE[name])
    assert code == 2, err
    assert _one_error_line(err), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_unknown_option_exits_2_for_every_command(command, tmp_path, monkeypatch, capsys):
    code, err = _run(tmp_path, monkeypatch, capsys, [command, "--no-such-option"])
    assert code == 2 and _one_error_line(err), err


def test_every_command_is_covered():
    firsts = {argv[0] for argv in MISSING_INPUT.values()}
    assert firsts == set(COMMANDS)
