"""The shipped anthropomorphic study (workflows/anthropomorphic.yaml) runs end to end at the tiny
profile (32³, 2 OSEM iterations, 2 noise replicates) and its results.json holds sane numbers, for
every replicate, with statistics that follow from the per-replicate values.

Bounds are the values measured at this profile with margin (docs/studies.md lists them): GCOM at
most 2.5° / 3.8 mm mean displacement from the exact motion (bound 4° / 6 mm), GCOM + refine 0.97° /
1.4 mm (bound 2° / 3 mm). At 32³ principal axes swap two axes (the torso's two largest inertia
eigenvalues differ by about 1 %; 57° and 81° were measured), so for PA only the reference centre of
mass, which it maps onto the moving one whatever the rotation, is checked: within 1.0 mm (bound
3 mm)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from gcomreg.cli.main import main
from gcomreg.io.motionfile import read_motion_file
from gcomreg.motion import RigidMotion, rotation_error_deg
from gcomreg.simulate.phantoms import paper_states
from gcomreg.studies.anthropomorphic import METHOD_TITLE
from tests.helpers.workflow import MU_ESTIMATE_KINDS

WORKFLOW = Path(__file__).resolve().parents[2] / "workflows" / "anthropomorphic.yaml"
POSITIONS = ("position2", "position3", "position4")
METHODS = ("gcom", "pa", "gcom+refine")


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("anthropomorphic")
    assert main(["run", str(WORKFLOW), "--output", str(out), "--set", "profile=tiny", "--jobs", "2", "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def results(study) -> dict:
    return json.loads((study / "results.json").read_text(encoding="utf-8"))


def _by(entries: list[dict], *keys: str) -> dict:
    return {tuple(e[k] for k in keys) if len(keys) > 1 else e[keys[0]]: e for e in entries}


@pytest.mark.slow
def test_one_estimate_per_position_method_and_replicate_against_the_exact_motion(results):
    est = _by(results["estimates"], "case", "method", "replicate")
    assert results["replicates"] == 2
    assert sorted(est) == sorted((c, m, r) for c in POSITIONS for m in METHODS for r in (0, 1))
    exact = dict(paper_states("anthropomorphic"))
    for (case, _, _), e in est.items():
        assert e["study"] == "anthropomorphic"
        truth = RigidMotion.from_matrix(e["truth_matrix"])
        assert truth.allclose(exact[case], atol=1e-9)  # position 1 is the identity
        got = RigidMotion.from_matrix(e["matrix"], orthonormalize=True)
        assert e["rotation_error_deg"] == pytest.approx(rotation_error_deg(got, truth), abs=1e-6)
        for key in (
            "rotation_error_deg",
            "mean_displacement_error_mm",
            "rotation_error_vs_tracker_deg",
            "mean_displacement_error_vs_tracker_mm",
            "displacement_error_at_center_mm",
        ):
            assert math.isfinite(e[key]) and e[key] >= 0.0, (case, key)
    # The replicates are different noise draws: different estimates.
    assert est[("position2", "gcom", 0)]["matrix"] != est[("position2", "gcom", 1)]["matrix"]


@pytest.mark.slow
def test_gcom_and_refinement_recover_the_positions_and_pa_the_centre_of_mass(results):
    est = _by(results["estimates"], "case", "method", "replicate")
    for case in POSITIONS:
        for rep in (0, 1):
            gcom, pa, ref = (est[(case, m, rep)] for m in METHODS)
            assert gcom["mean_displacement_error_mm"] < 6.0 and gcom["rotation_error_deg"] < 4.0, case
            assert ref["mean_displacement_error_mm"] < 3.0 and ref["rotation_error_deg"] < 2.0, case
            assert ref["mean_displacement_error_mm"] <= gcom["mean_displacement_error_mm"] + 0.5, case
            assert pa["displacement_error_at_center_mm"] < 3.0, case
            assert pa["rotation_error_deg"] < 180.0
    # The simulated Polaris: 0.1 deg and 0.1 mm per axis and measurement.
    assert len(results["tracker"]) == 6
    for t in results["tracker"]:
        assert t["rotation_error_deg"] < 1.0 and t["mean_displacement_error_mm"] < 1.5


@pytest.mark.slow
def test_the_tracker_measures_the_four_positions_that_were_acquired(study):
    exact = [m for _, m in paper_states("anthropomorphic")]
    trackers = [read_motion_file(study / "mixed" / f"r{r}" / "tracker.json") for r in (0, 1)]
    for tracker in trackers:
        assert len(tracker.frames) == 4
        for frame, m in zip(tracker.frames, exact, strict=True):
            assert RigidMotion.from_matrix(frame.extra["truth_matrix"]).allclose(m, atol=1e-9)
        # Measured with errors of about 0.1 deg: close to, but not at, the exact poses.
        for frame, m in zip(tracker.frames[1:], exact[1:], strict=True):
            assert 0.0 < rotation_error_deg(frame.motion, m) < 1.0
    # Each replicate draws its own measurement errors.
    assert not trackers[0].frames[1].motion.allclose(trackers[1].frames[1].motion, atol=1e-6)
    for k in range(2, 5):
        phantom = read_motion_file(study / "phantom" / f"pos{k}" / "motion.json").frames[0].motion
        assert phantom.allclose(exact[k - 1], atol=1e-9)


@pytest.mark.slow
def test_compensation_beats_no_compensation(results):
    for rep in (0, 1):
        mc = _by([r for r in results["rmse"] if r["replicate"] == rep], "reconstruction")
        assert mc["gcom"]["truth"].startswith("recon-mc with the tracker")
        assert mc["gcom"]["relative_rmse"] < 0.25 * mc["none"]["relative_rmse"]
        assert mc["gcom+refine"]["rmse"] < mc["none"]["rmse"] and mc["exact"]["rmse"] < mc["none"]["rmse"]
        sums = _by([r for r in results["rmsd"] if r["replicate"] == rep], "sum")
        for name in ("gcom", "gcom+refine", "tracker"):
            assert sums[name]["rmsd"] < 0.25 * sums["none"]["rmsd"], name
        polar = _by([r for r in results["polar_maps"] if r["replicate"] == rep], "reconstruction")
        assert set(polar) == {"tracker", "none", "gcom", "gcom+refine", "exact"}
        assert polar["tracker"]["mean_abs_shape_difference_vs_tracker_pct"] == 0.0
        assert (
            polar["gcom"]["max_abs_shape_difference_vs_tracker_pct"]
            < 0.5 * polar["none"]["mean_abs_shape_difference_vs_tracker_pct"]
        )
        for p in polar.values():
            means = np.array([p["segment_means"][str(s)] for s in range(1, 18)])
            assert np.all(np.isfinite(means)) and np.all(means > 0)


@pytest.mark.slow
def test_statistics_follow_from_the_replicates(results):
    """Table IV's mean ± SD (min–max) and the paired comparisons, recomputed from the estimates."""
    title = {METHOD_TITLE[m]: m for m in METHODS}  # Table IV's motion column → method
    keys = {
        "rot. err. (deg)": "rotation_error_deg",
        "mean displ. err. (mm)": "mean_displacement_error_mm",
        "displ. vs Polaris (mm)": "mean_displacement_error_vs_tracker_mm",
        "RMSD": "rmsd",
    }
    est = results["estimates"]
    checked = 0
    for s in results["statistics"]["table_iv"]:
        if s["motion"] not in title or s["measure"] not in keys:
            continue
        vals = np.array(
            [e[keys[s["measure"]]] for e in est if e["dataset"] == s["dataset"] and e["method"] == title[s["motion"]]]
        )
        assert vals.size == s["n"] == 2
        assert s["mean"] == pytest.approx(vals.mean()) and s["sd"] == pytest.approx(vals.std(ddof=1))
        assert (s["min"], s["max"]) == (pytest.approx(vals.min()), pytest.approx(vals.max()))
        checked += 1
    assert checked == 3 * 3 * 4
    for c in results["statistics"]["comparisons"]:
        side = {
            m: {e["replicate"]: e[keys[c["measure"]]] for e in est if e["dataset"] == c["dataset"] and e["method"] == m}
            for m in (c["a"], c["b"])
        }
        d = np.array([side[c["a"]][r] - side[c["b"]][r] for r in (0, 1)])
        assert c["mean_difference"] == pytest.approx(d.mean()) and c["wins"] == int(np.sum(d < 0))
        assert c["p_value"] == pytest.approx(float(sps.wilcoxon(d[d != 0], method="exact").pvalue))
    claim = next(c for c in results["claims"] if c["source"] == "sec. III.B, Table IV")
    # one component per dataset (GCOM − PA), two of three needed; two replicates cannot reach α
    assert [x["label"] for x in claim["components"]] == ["dataset 2", "dataset 3", "dataset 4"] and claim["need"] == 2
    for comp in claim["components"]:
        assert comp == claim["numbers"][comp["label"].split()[-1]] | {"label": comp["label"], "unit": "mm"}
    ps = sorted(x["p_less"] for x in claim["components"])
    assert claim["p_for"] == pytest.approx(min(1.0, 2 * ps[1]))
    assert all(c["verdict"] == "inconclusive" for c in results["claims"])


@pytest.mark.slow
def test_report_and_figures_are_written(study, results):
    md = (study / "report.md").read_text(encoding="utf-8")
    assert "## Table IV" in md and "datasets 2 and 4" in md and "## The paper's claims, tested" in md
    assert " ± " in md and "replicate 0" in md
    # each claim's verdict is in the report (the verdict rule names the three words too)
    assert len(results["claims"]) == 4 and all(f"**{c['verdict']}**" in md for c in results["claims"])
    assert sum(md.count(f"**{v}**") for v in ("confirmed", "refuted", "inconclusive")) >= 4
    assert "**Verdict rule**" in md and "**Unit of replication: the replicate**" in md
    for c in results["statistics"]["comparisons"]:
        assert c["hodges_lehmann"]["n"] == c["n"] and (c["p_holm"] is None) == (c["min_p"] >= 1.0)
    for name in ("fig3_sums.png", "fig4_mc.png", "fig5_polar.png", "fig_cardiac.png"):
        assert f"]({name})" in md
        data = (study / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    assert results["parameters"]["size"] == 32 and results["parameters"]["iterations"] == 2


@pytest.mark.slow
def test_one_mu_map_reference_and_realigned_beside_own(study, results):
    """The μ-map dimension (issue 13): every position, method and replicate with its own μ-map,
    with position 1's (reference) and realigned; realigned only for PA and GCOM + refine."""
    mu = results["mu_estimates"]
    assert {(e["mu"], e["method"]) for e in mu} == MU_ESTIMATE_KINDS
    for m in ("pa", "gcom+refine"):
        for mu_map in ("own", "reference", "realigned"):
            got = {(e["dataset"], e["replicate"]) for e in mu if e["mu"] == mu_map and e["method"] == m}
            assert got == {(d, r) for d in ("2", "3", "4") for r in (0, 1)}, (m, mu_map)
    assert all(1 <= e["rounds"] <= 4 for e in mu if e["mu"] == "realigned")
    assert all(math.isfinite(e["mean_displacement_error_mm"]) for e in mu)
    md = (study / "report.md").read_text(encoding="utf-8")
    assert "one μ-map for every position (own / reference / realigned)" in md
