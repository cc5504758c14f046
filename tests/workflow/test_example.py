"""The worked example in examples/batch/ runs as its README says, and a re-run does nothing."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers.workflow import run, statuses

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "batch"


@pytest.mark.slow
def test_the_batch_example_estimates_and_scores_every_subject(tmp_path):
    folder = tmp_path / "batch"
    shutil.copytree(EXAMPLE, folder, ignore=shutil.ignore_patterns("data", "__pycache__"))
    subprocess.run(
        [sys.executable, str(folder / "make_images.py"), "--out", str(folder / "data")],
        check=True,
        capture_output=True,
    )
    out = tmp_path / "out"
    args = (folder / "workflow.yaml", "--subjects", folder / "subjects.csv", "--output", out)
    assert run(*args, "--jobs", "2") == 0
    with (out / "summary.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["subject"] for r in rows] == ["s01", "s02", "s03"]
    for r in rows:
        assert r["status"] == "done" and r["done"] == "3"
        assert float(r["pa_rotation_error_deg"]) < 1.5
        assert float(r["gcom_displacement_error_mm"]) < 3.0
    assert run(*args) == 0
    assert set(statuses(out / "s02").values()) == {"skipped"}
