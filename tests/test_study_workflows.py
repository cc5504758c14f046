"""The shipped study workflows run end to end at a tiny size, with replicates and sane results
(issues 6 and 12). Replicate statistics in results.json are recomputed here from the file's own
per-replicate values."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps
from workflow_helpers import MU_ESTIMATE_KINDS

from gcomreg.cli.main import main
from gcomreg.io.projections import read_projections

WORKFLOWS = Path(__file__).resolve().parent.parent / "workflows"
ESTIMATE_KEYS = {
    "study",
    "case",
    "method",
    "matrix",
    "truth_matrix",
    "rotation_error_deg",
    "mean_displacement_error_mm",
}
#: Measure titles of the report tables → results.json keys.
MEASURE_KEYS = {
    "rot. err. (deg)": "rotation_error_deg",
    "mean displ. err. (mm)": "mean_displacement_error_mm",
    "RMSD (eq. 3)": "rmsd",
    "RMSD": "rmsd",
}


def run_study(name: str, out: Path, capsys) -> dict:
    code = main(["run", str(WORKFLOWS / f"{name}.yaml"), "--out", str(out), "--set", "profile=tiny", "--jobs", "2"])
    _, err = capsys.readouterr()
    assert code == 0, err
    assert (out / "report.md").stat().st_size > 500
    assert (out / "provenance.json").exists()
    return json.loads((out / "results.json").read_text())


def check_estimates(results: dict, *, replicates: bool = False) -> None:
    assert results["estimates"]
    for e in results["estimates"]:
        assert ESTIMATE_KEYS <= set(e)
        if replicates:
            assert isinstance(e["replicate"], int) and e["replicate"] >= 0
        assert math.isfinite(e["rotation_error_deg"]) and math.isfinite(e["mean_displacement_error_mm"])
        assert len(e["matrix"]) == 4 and len(e["truth_matrix"]) == 4


def check_statistics(results: dict, *, group: tuple[str, ...], summaries: list[dict]) -> int:
    """Every summary of an error or RMSD measure equals mean, sample SD, min and max recomputed
    from the per-replicate entries of its group; every paired comparison equals the mean paired
    difference, wins and scipy's Wilcoxon p recomputed from the same entries. Returns how many
    numbers were checked."""
    est = results["estimates"]
    checked = 0
    for s in summaries:
        key = MEASURE_KEYS.get(s["measure"])
        if key is None:
            continue
        method = s.get("method")
        vals = np.array(
            [e[key] for e in est if all(e[g] == s[g] for g in group) and (method is None or e["method"] == method)]
        )
        assert s["n"] == vals.size
        assert s["mean"] == pytest.approx(vals.mean(), rel=1e-12)
        assert s["min"] == pytest.approx(vals.min()) and s["max"] == pytest.approx(vals.max())
        if vals.size > 1:
            assert s["sd"] == pytest.approx(vals.std(ddof=1), rel=1e-9)
        else:
            assert s["sd"] is None
        checked += 1
    for c in results["statistics"]["comparisons"]:
        key = MEASURE_KEYS[c["measure"]]

        def side(method, c=c, key=key):
            rows = [e for e in est if e["method"] == method and all(e[g] == c[g] for g in group)]
            return {e["replicate"]: e[key] for e in rows}

        a, b = side(c["a"]), side(c["b"])
        assert sorted(a) == sorted(b)
        d = np.array([a[r] - b[r] for r in sorted(a)])
        assert c["n"] == d.size and c["mean_difference"] == pytest.approx(d.mean(), rel=1e-12, abs=1e-12)
        assert c["wins"] == int(np.sum(d < 0)) and c["ties"] == int(np.sum(d == 0))
        nz = d[d != 0]
        p = 1.0 if nz.size == 0 else float(sps.wilcoxon(nz, method="exact").pvalue)
        assert c["p_value"] == pytest.approx(p)
        checked += 1
    return checked


@pytest.mark.slow
@pytest.mark.xdist_group("studies")
def test_mcat_noise_study(tmp_path, capsys):
    out = tmp_path / "mcat"
    res = run_study("mcat_noise", out, capsys)
    check_estimates(res, replicates=True)
    assert res["replicates"] == 2
    assert {e["method"] for e in res["estimates"]} == {"gcom", "pa", "gcom+refine"}
    reps = {(e["case"], e["method"]): set() for e in res["estimates"]}
    for e in res["estimates"]:
        reps[(e["case"], e["method"])].add(e["replicate"])
    # The noise-free case runs once; every noisy case once per replicate.
    for (case, _), got in reps.items():
        assert got == ({0} if case == "nf" else {0, 1}), case
    assert {c for c, _ in reps} == {"nf", "1M", "0.5M", "0.1M"}
    for key in ("rmse", "rmsd"):
        assert {(r["case"], r["replicate"]) for r in res[key]} == {("nf", 0)} | {
            (c, r) for c in ("1M", "0.5M", "0.1M") for r in (0, 1)
        }
    # Even at 32³ the estimates are of the right size (the true rotation is 15 degrees).
    for e in res["estimates"]:
        assert e["rotation_error_deg"] < 10.0 and e["mean_displacement_error_mm"] < 10.0
    # At 32³ (12.5 mm voxels) the refinement cannot do much better than its start: its
    # guarantee (never a higher eq. 3 RMSD) keeps it within a few degrees here.
    refine = [e for e in res["estimates"] if e["method"] == "gcom+refine"]
    assert all(e["rotation_error_deg"] < 5.0 and e["mean_displacement_error_mm"] < 5.0 for e in refine)
    for r in res["rmse"]:
        if r["reconstruction"] == "gcom":
            none = next(
                x
                for x in res["rmse"]
                if x["reconstruction"] == "none" and x["case"] == r["case"] and x["replicate"] == r["replicate"]
            )
            assert r["relative_rmse"] < none["relative_rmse"]  # Table III: compensation helps
    # The μ-map dimension (issue 13): own / reference / realigned at 1M, every replicate.
    mu = res["mu_estimates"]
    assert {(e["mu"], e["method"]) for e in mu} == MU_ESTIMATE_KINDS
    assert {(e["case"], e["replicate"]) for e in mu} == {("1M", 0), ("1M", 1)}
    assert all(1 <= e["rounds"] <= 4 for e in mu if e["mu"] == "realigned")

    def mean_err(mu_map, method):
        return np.mean([e["mean_displacement_error_mm"] for e in mu if e["mu"] == mu_map and e["method"] == method])

    assert mean_err("reference", "pa") > mean_err("own", "pa")  # one μ-map misplaces the correction
    assert mean_err("realigned", "pa") < mean_err("reference", "pa")
    # GCOM conditioning is reported for every GCOM estimate.
    for e in res["estimates"]:
        if e["method"] != "pa":
            assert e["points_spread_mm"] > 0 and e["points_line_distance_mm"] >= 0
    # Statistics recomputed from the per-replicate values.
    summaries = [s | {"method": m} for m, ss in res["statistics"]["estimates"].items() for s in ss]
    assert check_statistics(res, group=("case",), summaries=summaries) > 30
    # Claims: the verdict follows from the paired differences.
    claims = {c["source"]: c for c in res["claims"]}
    acc = claims["sec. III.A, Tables I-II"]
    assert acc["holds"] == all(
        v["rotation_error_deg"]["mean_difference"] > 0 and v["mean_displacement_error_mm"]["mean_difference"] > 0
        for v in acc["numbers"].values()
    )
    assert claims["sec. III.A, Table III, Fig. 2"]["holds"]  # compensation: RMSE ratio < 0.5
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "## The paper's claims, tested" in md and " ± " in md and "replicate 0" in md
    assert "one μ-map for both poses (own / reference / realigned)" in md
    assert md.count("**holds**") + md.count("**does not hold**") == len(res["claims"]) == 3
    # Replicates have their own seeds; the noise-free projections are shared (projected once).
    seeds = {read_projections(out / f"proj/r{r}/1M/config1.nii.gz").metadata["seed"] for r in (0, 1)}
    assert len(seeds) == 2
    prov = json.loads((out / "provenance.json").read_text())
    assert sum(1 for s in prov["steps"] if s.get("command") == "simulate acquisition") == 3
    # The default forward model is independent of the reconstruction's: the analytic phantom
    # evaluated on the 2x finer grid and projected by the ray-driven projector (--oversample 2).
    for nf in ("proj/nf/config1.nii.gz", "proj/nf/config2.nii.gz", "mixed/nf.nii.gz"):
        meta = read_projections(out / nf).metadata
        assert meta["projector"] == "gcomreg.raytrace.RayProjector" and meta["oversample"] == 2
        assert meta["fine_grid"] == "phantom evaluated analytically"
    assert res["parameters"]["oversample"] == 2
    for fig in ("fig1_sums.png", "fig2_mc.png", "fig_cardiac.png"):
        assert (out / fig).stat().st_size > 5000
    # A second run is a no-op.
    code = main(["run", str(WORKFLOWS / "mcat_noise.yaml"), "--out", str(out), "--set", "profile=tiny", "--jobs", "2"])
    text, _ = capsys.readouterr()
    assert code == 0 and "0 done" in text and "skipped" in text


@pytest.mark.slow
@pytest.mark.xdist_group("studies")
def test_gated_study(tmp_path, capsys):
    res = run_study("gated_ed_es", tmp_path / "gated", capsys)
    check_estimates(res, replicates=True)
    assert {e["method"] for e in res["estimates"]} == {"gcom", "pa", "gcom+refine"}
    assert sorted({e["replicate"] for e in res["estimates"]}) == [0, 1]
    assert res["paper"]["gcom"]["translation_cm"] == [2.47, 2.93, 1.99]
    for rep in (0, 1):
        sums = {r["sum"]: r["rmsd"] for r in res["rmsd"] if r["replicate"] == rep}
        assert sums["gcom"] < sums["none"] and sums["gcom+refine"] < sums["none"]
    summaries = [s | {"case": "ES moved"} for s in res["statistics"]["estimates"]]
    assert check_statistics(res, group=("case",), summaries=summaries) > 10
    assert (tmp_path / "gated" / "fig6_gated.png").exists()
    for frame in ("ed", "es", "es0"):
        meta = read_projections(tmp_path / "gated" / f"proj/nf/{frame}.nii.gz").metadata
        assert meta["oversample"] == 2 and meta["fine_grid"] == "phantom evaluated analytically"
    assert res["parameters"]["oversample"] == 2


@pytest.mark.slow
@pytest.mark.xdist_group("studies")
def test_patient_motion_study(tmp_path, capsys):
    res = run_study("patient_motion", tmp_path / "pm", capsys)
    check_estimates(res)
    assert {e["method"] for e in res["estimates"]} <= {"projections (given)", "projections (detect)"}
    det = {(d["case"], d["replicate"]): d for d in res["detections"]}
    # the count form of replicates: two of each case, each replicate with its own step view(s)
    assert set(det) == {(c, r) for c in ("one-step", "two-step", "motion-free") for r in (0, 1)}
    assert det[("one-step", 0)]["true_steps"] != det[("one-step", 1)]["true_steps"]
    assert all(len(det[("two-step", r)]["true_steps"]) == 2 for r in (0, 1))
    assert all(det[("one-step", r)]["within_one_view"] for r in (0, 1))
    assert all(det[("motion-free", r)]["detected_steps"] == [] for r in (0, 1))
    assert {r["reconstruction"] for r in res["rmse"]} == {"none", "given", "detect"}
    assert (tmp_path / "pm" / "fig_polar.png").stat().st_size > 1000
