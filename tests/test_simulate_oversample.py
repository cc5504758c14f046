"""Simulation with the independent forward model: ``oversample=K`` in the cores and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.io.projections import read_projections
from gcomreg.phantoms import make_phantom, paper_states
from gcomreg.projector import SpectProjector
from gcomreg.raytrace import RayProjector
from gcomreg.simulate import (
    ObjectState,
    acquisition_geometry,
    project_states,
    replicate_state,
    simulate_phantom_acquisition,
    state_grid,
)
from gcomreg.volume import Volume


def geometry(n=16, views=8):
    return acquisition_geometry(
        n_u=n, n_v=n, bin_mm=400.0 / n, n_views=views, arc_deg=180.0, start_deg=225.0
    )


def factory_for(g, k):
    if k == 1:
        base = SpectProjector(g)
        return lambda mu: base.with_mu_map(mu.data)
    ray = RayProjector(g, oversample=k)
    return lambda mu: ray.with_mu_map(mu.data)


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_state_grid_is_the_finer_grid_of_the_same_field_of_view():
    g = geometry()
    shape, affine = state_grid(g, oversample=2)
    assert shape == (32, 32, 32)
    assert np.allclose(np.diag(affine)[:3], 12.5)
    # the outer voxel faces coincide with the coarse grid's
    coarse = g.image_affine()
    assert affine[0, 3] - 6.25 == pytest.approx(coarse[0, 3] - 12.5)
    with pytest.raises(InputError, match="positive integer"):
        state_grid(g, oversample=0)


def test_states_on_the_wrong_grid_are_refused():
    g = geometry()
    ph = make_phantom("mcat", size=16, supersample=1)
    st = ObjectState.from_phantom(ph)
    with pytest.raises(InputError, match="image grid"):
        project_states([st], g, projector_for=factory_for(g, 2), oversample=2)
    fine = replicate_state(st, g, oversample=2)
    assert fine.activity.shape == (32, 32, 32) and fine.heart is not None
    assert fine.activity.data.sum() == pytest.approx(8 * ph.activity.data.sum(), rel=1e-5)
    out = project_states([fine], g, projector_for=factory_for(g, 2), oversample=2)
    assert out.total.shape == (8, 16, 16) and out.heart is not None
    # the heart and the rest, projected in one pass, add up to the whole
    whole = RayProjector(g, oversample=2, mu_map_cm=fine.mu.data).forward(fine.activity.data)
    assert np.allclose(out.total, whole, rtol=1e-4, atol=1e-5 * whole.max())


def test_oversampled_acquisition_moves_the_phantom_per_view_like_the_reconstruction_model():
    """Both states evaluated on the fine grid and acquired with the schedule: the projections
    agree with the reconstruction projector's (K = 1) to a few %, and each state's views
    follow that state (a schedule with the states swapped is far off)."""
    g = geometry(n=24, views=8)  # at 16³ (25 mm voxels) the two grids differ by 13 %
    states = list(paper_states("mcat"))
    kw = dict(schedule_kind="periodic", period_steps=2, supersample=2, counts_heart=1e5, noise=False)
    fine = simulate_phantom_acquisition("mcat", states, g, projector_for=factory_for(g, 2), oversample=2, **kw)
    own = simulate_phantom_acquisition("mcat", states, g, projector_for=factory_for(g, 1), **kw)
    swapped = simulate_phantom_acquisition(
        "mcat", states[::-1], g, projector_for=factory_for(g, 1), **kw
    )
    sim = fine.simulated
    assert sim.heart_counts == pytest.approx(1e5)
    assert sim.projections.metadata["oversample"] == 2
    assert np.array_equal(fine.schedule.weights, own.schedule.weights)
    p_fine = sim.expected["photopeak"]
    err_own = rel_l2(p_fine, own.simulated.expected["photopeak"])
    err_swapped = rel_l2(p_fine, swapped.simulated.expected["photopeak"])
    assert err_own < 0.09
    assert err_swapped > 3 * err_own
    # the baseline centre of mass is that of the same object, on either grid
    assert np.allclose(fine.baseline_center_mm, own.baseline_center_mm, atol=1.0)


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_project_and_acquisition_with_oversampling(tmp_path, capsys):
    code, _, err = run(
        ["simulate", "phantom", "mcat", "-o", tmp_path / "ph", "--size", "16", "--supersample", "1", "-q"],
        capsys,
    )
    assert code == 0, err
    ph = tmp_path / "ph"
    outs = {}
    for k in (1, 2):
        out = tmp_path / f"p{k}.nii.gz"
        code, _, err = run(
            ["simulate", "project", ph / "activity.nii.gz", "--mu", ph / "mu.nii.gz",
             "--heart", ph / "heart.nii.gz", "--counts-heart", "1e5", "--views", "6",
             "--noise-free", "--oversample", k, "-o", out, "-q"],
            capsys,
        )
        assert code == 0, err
        outs[k] = read_projections(out)
    meta = outs[2].metadata
    assert meta["projector"] == "gcomreg.raytrace.RayProjector" and meta["oversample"] == 2
    assert outs[1].metadata["projector"] == "gcomreg.projector.SpectProjector"
    assert meta["expected_primary_counts_heart"] == pytest.approx(1e5)
    assert outs[2].photopeak.shape == outs[1].photopeak.shape == (6, 16, 16)
    assert rel_l2(outs[2].photopeak, outs[1].photopeak) < 0.08
    code, _, err = run(
        ["simulate", "acquisition", "mcat", "--size", "16", "--supersample", "1", "--views", "6",
         "--oversample", "2", "--seed", "3", "-o", tmp_path / "m.nii.gz", "-q"],
        capsys,
    )
    assert code == 0, err
    m = read_projections(tmp_path / "m.nii.gz")
    assert m.metadata["projector"] == "gcomreg.raytrace.RayProjector"
    assert m.metadata["oversample"] == 2 and m.geometry.n_views == 6
    code, _, err = run(
        ["simulate", "acquisition", "mcat", "--size", "16", "--oversample", "5",
         "-o", tmp_path / "x.nii.gz", "-q"],
        capsys,
    )
    assert code == 2 and "--oversample" in err
    assert not (tmp_path / "x.nii.gz").exists()


def test_replicated_voxel_image_is_projected_on_the_fine_grid():
    g = geometry(n=8, views=2)
    vol = Volume(np.ones((8, 8, 8), np.float32), g.image_affine())
    st = replicate_state(ObjectState(activity=vol, mu=vol.with_data(np.zeros((8, 8, 8)))), g, oversample=3)
    assert st.activity.shape == (24, 24, 24) and st.heart is None
    with pytest.raises(InputError, match="image grid"):
        replicate_state(st, g, oversample=2)


def test_a_workflow_step_turns_oversampling_on_with_the_oversample_arg():
    from gcomreg.cli.catalog import ClickCatalog
    from gcomreg.cli.main import cli

    catalog = ClickCatalog(cli)
    ok = catalog.build_argv(
        "simulate acquisition",
        inputs={},
        outputs={"output": "mixed/nf.nii.gz"},
        args={"name": "mcat", "oversample": 2, "noise-free": True},
    )
    assert not ok.problems
    i = ok.argv.index("--oversample")
    assert ok.argv[i + 1] == "2"
    bad = catalog.build_argv(
        "simulate project",
        inputs={"activity": "a.nii.gz", "mu": "mu.nii.gz"},
        outputs={"output": "p.nii.gz"},
        args={"oversample": 9, "counts-total": "1M"},
    )
    assert bad.problems
