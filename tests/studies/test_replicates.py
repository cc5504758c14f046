"""The machinery behind the studies' noise replicates: a matrix key given a count, Poisson noise
on shared noise-free projections (``simulate noise``), and the per-replicate tracker."""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest

from gcomreg.cli.catalog import ClickCatalog
from gcomreg.cli.main import cli, main
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.projections import read_projections
from gcomreg.motion import RigidMotion, rotation_error_deg
from gcomreg.simulate.acquisition import seed_from_text
from gcomreg.studies.anthropomorphic import tracker
from gcomreg.workflow import load_workflow, plan_run
from gcomreg.workflow.errors import WorkflowValidationError
from gcomreg.workflow.variables import parse_override
from tests.helpers.cli import simulate_project
from tests.helpers.workflow import write_workflow

REPLICATED = """
schema: gcomreg-workflow/1
name: reps
vars:
  replicates: 3
steps:
  - id: sim
    python: tests.helpers.workflow:write_text
    matrix: {replicate: "${replicates}", noise: [1M, 0.1M]}
    params: {text: "r${replicate}-${noise}", seed: "7-r${replicate}-${noise}"}
    outputs: {out: "sim/r${replicate}/${noise}.txt"}
  - id: fixed
    python: tests.helpers.workflow:write_text
    matrix: {k: 2}
    params: {text: "k${k}"}
    outputs: {out: "fixed/${k}.txt"}
"""


def test_a_matrix_count_expands_to_replicates_0_to_n_minus_1(tmp_path):
    wf = write_workflow(tmp_path, REPLICATED)
    p = plan_run(load_workflow(wf), out_dir=tmp_path / "out", catalog=ClickCatalog(cli))
    sims = [s for s in p.steps if s.base_id == "sim"]
    assert [s.matrix for s in sims] == [{"replicate": r, "noise": n} for r in (0, 1, 2) for n in ("1M", "0.1M")]
    assert sims[0].id == "sim[replicate=0,noise=1M]" and sims[-1].params["seed"] == "7-r2-0.1M"
    assert [s.matrix["k"] for s in p.steps if s.base_id == "fixed"] == [0, 1]
    one = plan_run(
        load_workflow(wf),
        out_dir=tmp_path / "out",
        catalog=ClickCatalog(cli),
        overrides=[parse_override("replicates=1")],
    )
    assert [s.id for s in one.steps if s.base_id == "sim"] == [
        "sim[replicate=0,noise=1M]",
        "sim[replicate=0,noise=0.1M]",
    ]
    with pytest.raises(WorkflowValidationError, match=r"0\.\.N-1"):
        plan_run(
            load_workflow(wf),
            out_dir=tmp_path / "out",
            catalog=ClickCatalog(cli),
            overrides=[parse_override("replicates=0")],
        )
    bad = write_workflow(tmp_path / "bad", REPLICATED.replace("{k: 2}", "{k: 0}"))
    with pytest.raises(WorkflowValidationError, match=r"0\.\.N-1"):
        load_workflow(bad)


@pytest.fixture(scope="module")
def phantom(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("noise")
    assert (
        main(["simulate", "phantom", "mcat", "--size", "16", "--voxel-subsamples", "1", "-o", str(d / "ph"), "-q"]) == 0
    )
    return d


def _project(d: Path, name: str, *extra: str) -> Path:
    return simulate_project(d / "ph", d / f"{name}.nii.gz", "--views", "8", *extra)


def _noise(nf: Path, out: Path, *extra: str) -> int:
    """``gcomreg simulate noise`` of the noise-free projections ``nf`` to ``out``: the exit code."""
    return main(["simulate", "noise", str(nf), *extra, "-o", str(out)])


def test_noise_on_shared_projections_is_the_direct_simulation(phantom):
    d = phantom
    nf = _project(d, "nf", "--counts-heart", "1M", "--noise-free", "--scatter-model", "--upper-window")
    direct = read_projections(
        _project(d, "direct", "--counts-heart", "0.1M", "--seed", "2006-r1", "--scatter-model", "--upper-window")
    )
    assert _noise(nf, d / "noisy.nii.gz", "--counts-heart", "0.1M", "--seed", "2006-r1", "-q") == 0
    noisy = read_projections(d / "noisy.nii.gz")
    assert list(noisy.windows) == ["photopeak", "scatter_lower", "scatter_upper"]
    # The same expectation and the same draws (one default_rng, one draw per window in order):
    # the expectation is rescaled from float32, so a rare bin may differ by a count.
    for w in noisy.windows:
        a, b = noisy.windows[w], direct.windows[w]
        assert np.mean(a != b) < 1e-3 and np.abs(a - b).max() <= 1, w
    meta = noisy.metadata
    assert meta["noise"] == "poisson" and meta["seed"] == direct.metadata["seed"]
    assert meta["expected_primary_counts_heart"] == pytest.approx(1e5)
    assert meta["expected_counts_photopeak"] == pytest.approx(direct.metadata["expected_counts_photopeak"], rel=1e-6)
    # Without counts: the file's own counts; another seed, another draw.
    assert _noise(nf, d / "own.nii.gz", "--seed", "5", "-q") == 0
    own = read_projections(d / "own.nii.gz")
    expected = read_projections(nf).photopeak
    assert own.photopeak.sum() == pytest.approx(expected.sum(), rel=0.01)
    assert not np.array_equal(own.photopeak, noisy.photopeak)


def test_noise_refuses_noisy_input_and_two_counts(phantom, capsys):
    d = phantom
    noisy = _project(d, "noisy_in", "--counts-heart", "1M", "--seed", "1")
    out = d / "x.nii.gz"
    assert _noise(noisy, out, "--seed", "1") == 1
    assert "not a noise-free simulation" in capsys.readouterr().err and not out.exists()
    nf = _project(d, "nf_total", "--counts-total", "1M", "--noise-free")
    assert _noise(nf, out, "--counts-heart", "1M", "--seed", "1") == 1
    assert "expected counts from the heart" in capsys.readouterr().err and not out.exists()
    assert _noise(nf, out, "--counts-heart", "1M", "--counts-total", "1M", "--seed", "1") == 2
    assert _noise(nf, out, "--counts-total", "2M", "--seed", "1", "-q") == 0
    assert read_projections(out).photopeak.sum() == pytest.approx(2e6, rel=0.01)


def test_tracker_redraws_the_measurement_error_per_seed(tmp_path):
    d = tmp_path
    assert (
        main(
            [
                "simulate",
                "acquisition",
                "anthropomorphic",
                "--size",
                "16",
                "--voxel-subsamples",
                "1",
                "--views",
                "4",
                "--noise-free",
                "-o",
                str(d / "mixed.nii.gz"),
                "-q",
            ]
        )
        == 0
    )
    poses = d / "mixed_tracker.json"

    def draw(seed: str, name: str):
        ctx = types.SimpleNamespace(
            inputs={"poses": poses}, outputs={"motion": d / name}, params={"jitter": [0.1, 0.1], "seed": seed}
        )
        tracker(ctx)
        return read_motion_file(d / name)

    a, b, a2 = draw("2006-r0-tracker", "a.json"), draw("2006-r1-tracker", "b.json"), draw("2006-r0-tracker", "c.json")
    exact = read_motion_file(poses)
    assert len(a.frames) == len(exact.frames) == 4
    assert a.frames[0].motion.allclose(RigidMotion.identity(), atol=1e-12)
    for fa, fb, fa2, fe in zip(a.frames[1:], b.frames[1:], a2.frames[1:], exact.frames[1:], strict=True):
        assert np.allclose(fa.extra["truth_matrix"], fe.extra["truth_matrix"])
        assert fa.motion.allclose(fa2.motion, atol=1e-12)  # same seed, same draw
        assert not fa.motion.allclose(fb.motion, atol=1e-6)
        assert 0.0 < rotation_error_deg(fa.motion, fe.motion) < 1.0
    assert a.extra["jitter"]["seed"] == seed_from_text("2006-r0-tracker") and seed_from_text(12) == 12


def test_study_report_modules_are_found_without_the_source_tree_on_sys_path(monkeypatch):
    """The workflow validator locates python-step modules without importing them; in an
    installed (also editable) gcomreg, ``gcomreg`` is not found by a sys.path scan from another
    folder, so the lookup must use the loaded package or the import system's other finders."""
    import sys

    import gcomreg
    from gcomreg.workflow.hashing import locate_module

    root = str(Path(gcomreg.__file__).resolve().parent.parent)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() != Path(root)])
    origin = locate_module("gcomreg.studies.mcat")
    assert origin is not None and origin.endswith("mcat.py")
    with pytest.raises(ModuleNotFoundError):
        locate_module("gcomreg.studies.no_such_study")
