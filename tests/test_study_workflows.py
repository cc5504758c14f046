"""The shipped study workflows run end to end at a tiny size, with sane results (issue 6)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from gcomreg.cli.main import main

WORKFLOWS = Path(__file__).resolve().parent.parent / "workflows"
ESTIMATE_KEYS = {"study", "case", "method", "matrix", "truth_matrix", "rotation_error_deg",
                 "mean_displacement_error_mm"}


def run_study(name: str, out: Path, capsys) -> dict:
    code = main(["run", str(WORKFLOWS / f"{name}.yaml"), "--out", str(out), "--set", "profile=tiny", "--jobs", "2"])
    _, err = capsys.readouterr()
    assert code == 0, err
    assert (out / "report.md").stat().st_size > 500
    assert (out / "provenance.json").exists()
    return json.loads((out / "results.json").read_text())


def check_estimates(results: dict) -> None:
    assert results["estimates"]
    for e in results["estimates"]:
        assert ESTIMATE_KEYS <= set(e)
        assert math.isfinite(e["rotation_error_deg"]) and math.isfinite(e["mean_displacement_error_mm"])
        assert len(e["matrix"]) == 4 and len(e["truth_matrix"]) == 4


@pytest.mark.xdist_group("studies")
def test_mcat_noise_study(tmp_path, capsys):
    res = run_study("mcat_noise", tmp_path / "mcat", capsys)
    check_estimates(res)
    assert {e["method"] for e in res["estimates"]} == {"gcom", "pa", "gcom+refine"}
    assert {e["case"] for e in res["estimates"]} == {"nf", "1M", "0.5M", "0.1M"}
    # Even at 32³ the estimates are of the right size (the true rotation is 15 degrees).
    for e in res["estimates"]:
        assert e["rotation_error_deg"] < 10.0 and e["mean_displacement_error_mm"] < 10.0
    # At 32³ (12.5 mm voxels) the refinement cannot do much better than its start: its
    # guarantee (never a higher eq. 3 RMSD) keeps it within a few degrees here; the accuracy
    # tests are in test_estimate_*.py.
    refine = [e for e in res["estimates"] if e["method"] == "gcom+refine"]
    assert all(e["rotation_error_deg"] < 5.0 and e["mean_displacement_error_mm"] < 5.0 for e in refine)
    rmse = {(r["case"], r["reconstruction"]): r["relative_rmse"] for r in res["rmse"]}
    sums = {(r["case"], r["sum"]): r["relative_rmsd"] for r in res["rmsd"]}
    for case in ("nf", "1M", "0.5M", "0.1M"):
        assert rmse[(case, "gcom")] < rmse[(case, "none")]  # Table III: compensation helps
        assert sums[(case, "gcom")] < sums[(case, "none")]  # Fig. 1
    for fig in ("fig1_sums.png", "fig2_mc.png"):
        assert (tmp_path / "mcat" / fig).stat().st_size > 5000
    # A second run is a no-op.
    code = main(["run", str(WORKFLOWS / "mcat_noise.yaml"), "--out", str(tmp_path / "mcat"), "--set",
                 "profile=tiny", "--jobs", "2"])
    out, _ = capsys.readouterr()
    assert code == 0 and "0 done" in out and "skipped" in out


@pytest.mark.xdist_group("studies")
def test_gated_study(tmp_path, capsys):
    res = run_study("gated_ed_es", tmp_path / "gated", capsys)
    check_estimates(res)
    assert {e["method"] for e in res["estimates"]} == {"gcom", "pa", "gcom+refine"}
    assert res["paper"]["gcom"]["translation_cm"] == [2.47, 2.93, 1.99]
    sums = {r["sum"]: r["rmsd"] for r in res["rmsd"]}
    assert sums["gcom"] < sums["none"] and sums["gcom+refine"] < sums["none"]
    assert (tmp_path / "gated" / "fig6_gated.png").exists()


@pytest.mark.xdist_group("studies")
def test_patient_motion_study(tmp_path, capsys):
    res = run_study("patient_motion", tmp_path / "pm", capsys)
    check_estimates(res)
    assert {e["method"] for e in res["estimates"]} <= {"projections (given)", "projections (detect)"}
    det = {d["case"]: d for d in res["detections"]}
    assert det["one-step K=10"]["detected_steps"] == [10]
    assert det["motion-free r0"]["detected_steps"] == []
    assert {r["reconstruction"] for r in res["rmse"]} == {"none", "given", "detect"}
    assert (tmp_path / "pm" / "fig_polar.png").stat().st_size > 1000
