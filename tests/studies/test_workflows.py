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

from gcomreg.cli.main import main
from gcomreg.io.projections import read_projections
from tests.helpers.workflow import MU_ESTIMATE_KINDS

WORKFLOWS = Path(__file__).resolve().parents[2] / "workflows"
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
    code = main(["run", str(WORKFLOWS / f"{name}.yaml"), "--output", str(out), "--set", "profile=tiny", "--jobs", "2"])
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


def reference_hodges_lehmann(d: np.ndarray) -> float:
    """The median of the Walsh averages (dᵢ + dⱼ)/2, i ≤ j, written out."""
    return float(np.median([(d[i] + d[j]) / 2 for i in range(d.size) for j in range(i, d.size)]))


def reference_holm(ps: list[float]) -> list[float]:
    """Holm's adjusted ps, written out."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: ps[i])
    out, running = [0.0] * m, 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * ps[i]))
        out[i] = running
    return out


def check_statistics(results: dict, *, group: tuple[str, ...], summaries: list[dict]) -> int:
    """Every summary of an error or RMSD measure equals mean, sample SD, min and max recomputed
    from the per-replicate entries of its group; every paired comparison equals the mean paired
    difference, wins, scipy's Wilcoxon p and the Hodges–Lehmann estimate recomputed from the same
    entries, and the table's Holm-adjusted ps follow from its ps. Returns how many numbers were
    checked."""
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
        assert c["hodges_lehmann"]["estimate"] == pytest.approx(reference_hodges_lehmann(d), abs=1e-12)
        hl = c["hodges_lehmann"]
        assert hl["low"] <= hl["estimate"] <= hl["high"] and d.min() <= hl["low"] and hl["high"] <= d.max()
        checked += 1
    table = results["statistics"]["comparisons"]
    testable = [c for c in table if c["min_p"] < 1.0]
    assert [c["p_holm"] for c in testable] == pytest.approx(reference_holm([c["p_value"] for c in testable]))
    assert all(c["p_holm"] is None for c in table if c["min_p"] >= 1.0)
    return checked


def check_claims(results: dict, md: str, *, n_claims: int) -> None:
    """Each claim's p follows from its components as the verdict rule says, the Holm adjustment
    across the study's claims from those ps, and the verdict from the adjusted p."""
    claims = results["claims"]
    assert len(claims) == n_claims
    for c in claims:
        comps, k = c["components"], c["need"]
        m = len(comps)
        p_for = min(1.0, (m - k + 1) * sorted(x["p_less"] for x in comps)[k - 1])
        p_against = min(1.0, k * sorted(x["p_greater"] for x in comps)[m - k])
        assert (c["p_for"], c["p_against"]) == (pytest.approx(p_for), pytest.approx(p_against))
        assert c["p_value"] == pytest.approx(min(1.0, 2 * min(p_for, p_against)))
    assert [c["p_holm"] for c in claims] == pytest.approx(reference_holm([c["p_value"] for c in claims]))
    for c in claims:
        if c["p_holm"] >= c["alpha"]:
            assert c["verdict"] == "inconclusive"
        elif c["p_for"] <= c["p_against"]:
            assert c["verdict"] == ("inconclusive" if c["noise_free_agrees"] is False else "confirmed")
        else:
            assert c["verdict"] == "refuted"
    assert "**Verdict rule**" in md
    assert sum(md.count(f"**{v}**") for v in ("confirmed", "refuted", "inconclusive")) >= n_claims


@pytest.mark.slow
@pytest.mark.xdist_group("studies")
def test_mcat_noise_study(tmp_path, capsys):
    out = tmp_path / "mcat"
    res = run_study("mcat_noise", out, capsys)
    check_estimates(res, replicates=True)
    assert res["replicates"] == 2
    assert {e["method"] for e in res["estimates"]} == {"gcom", "pa", "gcom+refine"}
    # The fov dimension (issue 22): every entry says which field of view; the cut case at fov_noise (1M).
    assert {e["fov"] for e in res["estimates"]} == {"whole", "cut"}
    assert all(r["fov"] == "whole" for key in ("rmse", "rmsd", "mu_estimates") for r in res[key])
    cut = [e for e in res["estimates"] if e["fov"] == "cut"]
    assert {(e["case"], e["method"], e["replicate"]) for e in cut} == {
        ("1M", m, r) for m in ("gcom", "pa", "gcom+refine") for r in (0, 1)
    }
    res_whole = {**res, "estimates": [e for e in res["estimates"] if e["fov"] == "whole"]}
    reps = {(e["case"], e["method"]): set() for e in res_whole["estimates"]}
    for e in res_whole["estimates"]:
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
    # Statistics recomputed from the per-replicate values (the whole field of view's tables).
    summaries = [s | {"method": m} for m, ss in res["statistics"]["estimates"].items() for s in ss]
    assert all(s["fov"] == "whole" for s in summaries)
    assert check_statistics(res_whole, group=("case",), summaries=summaries) > 30
    # Claims: the components, the Holm adjustment and the verdict follow from the paired differences.
    md = (out / "report.md").read_text(encoding="utf-8")
    check_claims(res, md, n_claims=3)
    claims = {c["source"]: c for c in res["claims"]}
    acc = claims["sec. III.A, Tables I-II"]
    assert [x["label"] for x in acc["components"]] == [
        f"{lv} counts, {what}"
        for lv in ("1M", "0.5M", "0.1M")
        for what in ("rotation error", "mean displacement error")
    ]
    # PA − GCOM on the rotation error at 1M, recomputed from the estimates
    at_1m = [e for e in res_whole["estimates"] if e["case"] == "1M"]
    pa = {e["replicate"]: e["rotation_error_deg"] for e in at_1m if e["method"] == "pa"}
    gc = {e["replicate"]: e["rotation_error_deg"] for e in at_1m if e["method"] == "gcom"}
    assert acc["components"][0]["mean_difference"] == pytest.approx(np.mean([pa[r] - gc[r] for r in (0, 1)]))
    # Two replicates cannot reach α: every claim is inconclusive at the tiny profile.
    assert all(c["verdict"] == "inconclusive" and c["min_p"] >= 0.05 for c in res["claims"])
    ratios = claims["sec. III.A, Table III, Fig. 2"]["numbers"]["ratio_summary"]
    assert all(v["max"] < 1.0 for v in ratios.values())  # compensation: RMSE ratio below 1 everywhere
    assert "## The paper's claims, tested" in md and " ± " in md and "replicate 0" in md
    assert "one μ-map for both poses (own / reference / realigned)" in md
    assert "**Unit of replication: the noise replicate.**" in md
    # The fov section: both fields of view side by side, cut − whole paired per method and replicate.
    assert "## Beyond the paper — the field of view cuts the body (whole / cut)" in md
    fov = res["fov_statistics"]
    assert {(s["case"], s["fov"]) for s in fov["estimates"]["pa"]} == {("1M", "whole"), ("1M", "cut")}
    for c in fov["cut_minus_whole"]:
        key = MEASURE_KEYS[c["measure"]]
        side = {
            f: {e["replicate"]: e[key] for e in res["estimates"] if e["fov"] == f and e["method"] == c["method"]
                and e["case"] == c["case"]}
            for f in ("cut", "whole")
        }  # fmt: skip
        assert c["n"] == 2 and c["mean_difference"] == pytest.approx(
            np.mean([side["cut"][r] - side["whole"][r] for r in (0, 1)])
        )
    assert res["parameters"]["axial_fov_mm"] == 150
    # The cut acquisitions keep the central rows of the detector; their reconstructions the grid they see.
    whole_rows = read_projections(out / "proj/nf/config1.nii.gz").photopeak.shape
    cut_rows = read_projections(out / "proj/nf_cut/config1.nii.gz").photopeak.shape
    assert cut_rows[0] == whole_rows[0] and cut_rows[1] == whole_rows[1] and cut_rows[2] == 12 < whole_rows[2] == 32, (
        cut_rows,
        whole_rows,
    )
    # Replicates have their own seeds; the noise-free projections are shared (projected once).
    seeds = {read_projections(out / f"proj/r{r}/1M/config1.nii.gz").metadata["seed"] for r in (0, 1)}
    assert len(seeds) == 2
    prov = json.loads((out / "provenance.json").read_text())
    # the two poses whole, the mixed acquisition, and the two poses cut by the axial field of view
    assert sum(1 for s in prov["steps"] if s.get("command") == "simulate acquisition") == 5
    # The default forward model is independent of the reconstruction's: the analytic phantom
    # evaluated on the 2x finer grid and projected by the ray-driven projector (--grid-oversample 2).
    for nf in ("proj/nf/config1.nii.gz", "proj/nf/config2.nii.gz", "mixed/nf.nii.gz"):
        meta = read_projections(out / nf).metadata
        assert meta["projector"] == "gcomreg.simulate.raytrace.RayProjector" and meta["oversample"] == 2
        assert meta["fine_grid"] == "phantom evaluated analytically"
    assert res["parameters"]["oversample"] == 2
    for fig in ("fig1_sums.png", "fig2_mc.png", "fig_cardiac.png"):
        assert (out / fig).stat().st_size > 5000
    # A second run is a no-op.
    code = main(
        ["run", str(WORKFLOWS / "mcat_noise.yaml"), "--output", str(out), "--set", "profile=tiny", "--jobs", "2"]
    )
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
    # The motion files name the Cramér–Rao SDs for what they are: lower bounds (no sd_* key left).
    frame = json.loads((tmp_path / "pm" / "motion" / "one_r0_given.json").read_text())["frames"][1]
    assert len(frame["cramer_rao_sd_rotation_deg"]) == 3 and len(frame["cramer_rao_sd_translation_mm"]) == 3
    assert not any(k.startswith("sd_") for k in frame)
    bounds = res["cramer_rao_bounds"]
    assert bounds and all(b["rotation_error_over_bound"] > 0 for b in bounds)
    b0 = next(b for b in bounds if b["case"] == "one-step state 1" and b["replicate"] == 0)
    assert b0["cramer_rao_sd_rotation_deg"] == frame["cramer_rao_sd_rotation_deg"]
    assert b0["rotation_error_over_bound"] == pytest.approx(
        b0["rotation_error_deg"] / float(np.linalg.norm(frame["cramer_rao_sd_rotation_deg"]))
    )
    # Segments of one acquisition are clustered: the intervals count acquisitions, not segments.
    goal = res["goals"]["given_rot"]
    given = [e for e in res["estimates"] if e["method"] == "projections (given)" and e["segment_views"] >= 8]
    n_acq = len({(e["case"].split()[0], e["replicate"]) for e in given})
    assert goal["mean"]["n_clusters"] == n_acq and goal["mean"]["n_values"] >= n_acq
    assert goal["mean"]["low"] <= goal["mean"]["estimate"] <= goal["mean"]["high"]
    md = (tmp_path / "pm" / "report.md").read_text(encoding="utf-8")
    assert "**Unit of replication: the acquisition.**" in md and "the reconstruction's own projector" in md
    assert res["unit_of_replication"] == "acquisition" and res["parameters"]["oversample"] == 1
