"""The dynamic PET head-motion study (workflows/pet_head_motion.yaml): every profile validates, and
the tiny profile runs end to end with replicates, peers and a report whose numbers follow from its
own per-frame records."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcomreg.cli.main import main

WORKFLOW = Path(__file__).resolve().parents[2] / "workflows" / "pet_head_motion.yaml"


@pytest.mark.parametrize(
    "profile", ["tiny", pytest.param("quick", marks=pytest.mark.slow), pytest.param("full", marks=pytest.mark.slow)]
)
def test_every_profile_validates(profile, tmp_path, capsys):
    assert main(["run", str(WORKFLOW), "--set", f"profile={profile}", "--output", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "simulate pet-brain" in out or "simulate" in out


@pytest.mark.slow
def test_tiny_profile_runs_with_replicates_peers_and_goals(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        ["run", str(WORKFLOW), "--set", "profile=tiny", "--set", "replicates=1", "--output", str(out), "--jobs", "2"]
    )
    _, err = capsys.readouterr()
    assert code == 0, err
    res = json.loads((out / "results.json").read_text())
    assert (out / "report.md").read_text().startswith("# Dynamic PET head motion")
    for fig in ("fig_errors_counts.png", "fig_motion_traces.png", "fig_tacs.png"):
        assert (out / fig).stat().st_size > 5000
    methods = {e["method"] for e in res["estimates"]}
    assert {"none", "gcom", "pa", "refine"} <= methods
    for e in res["estimates"]:
        assert {"study", "case", "method", "matrix", "truth_matrix", "rotation_error_deg",
                "mean_displacement_error_mm", "replicate"} <= set(e)  # fmt: skip
        assert math.isfinite(e["mean_displacement_error_mm"])
    # the goal figures follow from the per-frame records
    for g in res["goal_frames"]:
        sel = [
            f["mean_displacement_error_mm"]
            for f in res["frames"]
            if f["method"] == g["method"] and f["dose"] == g["dose"] and f["replicate"] == g["replicate"]
            and f["counts"] >= 4e5
        ]  # fmt: skip
        assert g["frames"] == len(sel)
        assert g["within_1mm"] == pytest.approx(float(np.mean(np.array(sel) <= 1.0)))
        assert g["mean_error_mm"] == pytest.approx(float(np.mean(sel)))
    # correcting helps: gcom + refine is nearer the truth than no correction on the same frames
    mean = {g["method"]: g["mean_error_mm"] for g in res["goal_frames"]}
    assert mean["refine"] < mean["none"]
    # goal 1 pools the frames of a series and resamples whole series (the unit of replication)
    assert res["unit_of_replication"].startswith("series")
    for g in res["goal_frames_pooled"]:
        sel = [
            f["mean_displacement_error_mm"] <= 1.0
            for f in res["frames"]
            if f["method"] == g["method"] and f["dose"] == g["dose"] and f["counts"] >= 4e5
        ]
        assert g["n_values"] == len(sel) and g["n_clusters"] == 1
        assert g["estimate"] == pytest.approx(float(np.mean(sel))) and g["low"] == g["high"] == g["estimate"]
        want = "met" if g["low"] >= 0.95 else ("missed" if g["high"] < 0.95 else "undecided")
        assert g["verdict"] == want
    # goal 3 as claims, one per gcomreg method, Holm across them; one replicate cannot decide any
    claims = res["claims"]
    if any(g["method"] == "elastix" for g in res["goal_frames"]):
        assert [c["claim"].split()[0] for c in claims] == ["gcom", "pa", "refine"]
        assert all(c["verdict"] == "inconclusive" for c in claims)
        md = (out / "report.md").read_text()
        assert "**Verdict rule**" in md and "**Unit of replication: the series**" in md
