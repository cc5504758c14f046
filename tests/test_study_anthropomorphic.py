"""The shipped anthropomorphic study (workflows/anthropomorphic.yaml) runs end to end at the tiny
profile (32³, 2 OSEM iterations) and its results.json holds sane numbers.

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

from gcomreg.cli.main import main
from gcomreg.io.motionfile import read_motion_file
from gcomreg.motion import RigidMotion, rotation_error_deg
from gcomreg.phantoms import paper_states

WORKFLOW = Path(__file__).resolve().parent.parent / "workflows" / "anthropomorphic.yaml"
POSITIONS = ("position2", "position3", "position4")
METHODS = ("gcom", "pa", "gcom+refine")


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("anthropomorphic")
    assert main(["run", str(WORKFLOW), "--out", str(out), "--set", "profile=tiny", "--jobs", "2", "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def results(study) -> dict:
    return json.loads((study / "results.json").read_text(encoding="utf-8"))


def _by(entries: list[dict], *keys: str) -> dict:
    return {tuple(e[k] for k in keys) if len(keys) > 1 else e[keys[0]]: e for e in entries}


def test_one_estimate_per_position_and_method_against_the_exact_motion(results):
    est = _by(results["estimates"], "case", "method")
    assert sorted(est) == sorted((c, m) for c in POSITIONS for m in METHODS)
    exact = dict(paper_states("anthropomorphic"))
    for (case, _), e in est.items():
        assert e["study"] == "anthropomorphic"
        truth = RigidMotion.from_matrix(e["truth_matrix"])
        assert truth.allclose(exact[case], atol=1e-9)  # position 1 is the identity
        got = RigidMotion.from_matrix(e["matrix"], orthonormalize=True)
        assert e["rotation_error_deg"] == pytest.approx(rotation_error_deg(got, truth), abs=1e-6)
        for key in ("rotation_error_deg", "mean_displacement_error_mm", "rotation_error_vs_tracker_deg",
                    "mean_displacement_error_vs_tracker_mm", "displacement_error_at_center_mm"):
            assert math.isfinite(e[key]) and e[key] >= 0.0, (case, key)


def test_gcom_and_refinement_recover_the_positions_and_pa_the_centre_of_mass(results):
    est = _by(results["estimates"], "case", "method")
    for case in POSITIONS:
        gcom, pa, ref = (est[(case, m)] for m in METHODS)
        assert gcom["mean_displacement_error_mm"] < 6.0 and gcom["rotation_error_deg"] < 4.0, case
        assert ref["mean_displacement_error_mm"] < 3.0 and ref["rotation_error_deg"] < 2.0, case
        assert ref["mean_displacement_error_mm"] <= gcom["mean_displacement_error_mm"] + 0.5, case
        assert pa["displacement_error_at_center_mm"] < 3.0, case
        assert pa["rotation_error_deg"] < 180.0
    # The simulated Polaris: 0.1 deg and 0.1 mm per axis and measurement.
    for t in results["tracker"]:
        assert t["rotation_error_deg"] < 1.0 and t["mean_displacement_error_mm"] < 1.5


def test_the_tracker_measures_the_four_positions_that_were_acquired(study):
    exact = [m for _, m in paper_states("anthropomorphic")]
    tracker = read_motion_file(study / "mixed" / "mixed_tracker.json")
    assert len(tracker.frames) == 4
    for frame, m in zip(tracker.frames, exact, strict=True):
        assert RigidMotion.from_matrix(frame.extra["truth_matrix"]).allclose(m, atol=1e-9)
    for k in range(2, 5):
        phantom = read_motion_file(study / "phantom" / f"pos{k}" / "motion.json").frames[0].motion
        assert phantom.allclose(exact[k - 1], atol=1e-9)


def test_compensation_beats_no_compensation(results):
    mc = _by(results["rmse"], "reconstruction")
    assert mc["gcom"]["truth"].startswith("recon-mc with the tracker")
    assert mc["gcom"]["relative_rmse"] < 0.25 * mc["none"]["relative_rmse"]
    assert mc["gcom+refine"]["rmse"] < mc["none"]["rmse"] and mc["exact"]["rmse"] < mc["none"]["rmse"]
    sums = _by(results["rmsd"], "sum")
    for name in ("gcom", "gcom+refine", "tracker"):
        assert sums[name]["rmsd"] < 0.25 * sums["none"]["rmsd"], name
    polar = _by(results["polar_maps"], "reconstruction")
    assert set(polar) == {"tracker", "none", "gcom", "gcom+refine", "exact"}
    assert polar["tracker"]["mean_abs_shape_difference_vs_tracker_pct"] == 0.0
    assert (polar["gcom"]["max_abs_shape_difference_vs_tracker_pct"]
            < 0.5 * polar["none"]["mean_abs_shape_difference_vs_tracker_pct"])
    for p in polar.values():
        means = np.array([p["segment_means"][str(s)] for s in range(1, 18)])
        assert np.all(np.isfinite(means)) and np.all(means > 0)


def test_report_and_figures_are_written(study, results):
    md = (study / "report.md").read_text(encoding="utf-8")
    assert "## Table IV" in md and "datasets 2 and 4" in md
    for name in ("fig3_sums.png", "fig4_mc.png", "fig5_polar.png"):
        assert f"]({name})" in md
        data = (study / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    assert results["parameters"]["size"] == 32 and results["parameters"]["iterations"] == 2
