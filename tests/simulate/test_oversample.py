"""Simulation with the independent forward model: ``oversample=K`` in the cores and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.io.projections import read_projections
from gcomreg.simulate.acquisition import (
    ObjectState,
    acquisition_geometry,
    project_states,
    replicate_state,
    simulate_phantom_acquisition,
    state_grid,
)
from gcomreg.simulate.phantoms import make_phantom, paper_states
from gcomreg.simulate.raytrace import RayProjector
from gcomreg.system.projector import SpectProjector
from gcomreg.volume import Volume
from tests.helpers.spect import attenuated_cylinder_profile


def geometry(n=16, views=8):
    return acquisition_geometry(n_u=n, n_v=n, bin_mm=400.0 / n, n_views=views, arc_deg=180.0, start_deg=225.0)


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
    whole = RayProjector(g, oversample=2, mu_map_cm=fine.mu_map_cm.data).forward(fine.activity.data)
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
    swapped = simulate_phantom_acquisition("mcat", states[::-1], g, projector_for=factory_for(g, 1), **kw)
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
        ["simulate", "phantom", "mcat", "-o", tmp_path / "ph", "--size", "16", "--voxel-subsamples", "1", "-q"],
        capsys,
    )
    assert code == 0, err
    ph = tmp_path / "ph"
    outs = {}
    for k in (1, 2):
        out = tmp_path / f"p{k}.nii.gz"
        code, _, err = run(
            [
                "simulate",
                "project",
                ph / "activity.nii.gz",
                "--mu",
                ph / "mu.nii.gz",
                "--heart",
                ph / "heart.nii.gz",
                "--counts-heart",
                "1e5",
                "--views",
                "6",
                "--noise-free",
                "--grid-oversample",
                k,
                "-o",
                out,
                "-q",
            ],
            capsys,
        )
        assert code == 0, err
        outs[k] = read_projections(out)
    meta = outs[2].metadata
    assert meta["projector"] == "gcomreg.simulate.raytrace.RayProjector" and meta["oversample"] == 2
    assert outs[1].metadata["projector"] == "gcomreg.system.projector.SpectProjector"
    assert meta["expected_primary_counts_heart"] == pytest.approx(1e5)
    assert outs[2].photopeak.shape == outs[1].photopeak.shape == (6, 16, 16)
    assert rel_l2(outs[2].photopeak, outs[1].photopeak) < 0.08
    acq = ["mcat", "--size", "16", "--voxel-subsamples", "1", "--views", "6", "--grid-oversample", "2", "--seed", "3"]
    code, _, err = run(["simulate", "acquisition", *acq, "-o", tmp_path / "m.nii.gz", "-q"], capsys)
    assert code == 0, err
    m = read_projections(tmp_path / "m.nii.gz")
    assert m.metadata["projector"] == "gcomreg.simulate.raytrace.RayProjector"
    assert m.metadata["oversample"] == 2 and m.geometry.n_views == 6
    code, _, err = run(
        [
            "simulate",
            "acquisition",
            "mcat",
            "--size",
            "16",
            "--grid-oversample",
            "5",
            "-o",
            tmp_path / "x.nii.gz",
            "-q",
        ],
        capsys,
    )
    assert code == 2 and "--grid-oversample" in err
    assert not (tmp_path / "x.nii.gz").exists()


def test_replicated_voxel_image_is_projected_on_the_fine_grid():
    g = geometry(n=8, views=2)
    vol = Volume(np.ones((8, 8, 8), np.float32), g.image_affine())
    st = replicate_state(ObjectState(activity=vol, mu_map_cm=vol.with_data(np.zeros((8, 8, 8)))), g, oversample=3)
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
    i = ok.argv.index("--grid-oversample")
    assert ok.argv[i + 1] == "2"
    bad = catalog.build_argv(
        "simulate project",
        inputs={"activity": "a.nii.gz", "mu": "mu.nii.gz"},
        outputs={"output": "p.nii.gz"},
        args={"oversample": 9, "counts-total": "1M"},
    )
    assert bad.problems


# ------------------------------------------------------------- the phantom evaluated on the fine grid
def test_a_phantom_evaluated_on_the_fine_grid_differs_from_its_replicated_voxels_at_edges_only():
    """``oversample=2`` evaluates the analytic phantom on the finer grid: where a coarse voxel
    straddles a boundary its replicated value is a partial-volume average, the fine evaluation
    resolves it; elsewhere the two agree. The total activity is the same (both approximate the
    same integral)."""
    from scipy import ndimage as ndi

    from gcomreg.simulate.raytrace import replicate

    coarse = make_phantom("mcat", size=32, supersample=3)
    fine = make_phantom("mcat", size=64, voxel_mm=400.0 / 64, supersample=3)
    for name in ("activity", "mu_map_cm"):
        c = getattr(coarse, name).data
        f = getattr(fine, name).data
        rep = replicate(c, 2)
        assert f.sum() / 8 == pytest.approx(c.sum(), rel=0.01)
        # coarse voxels with another value among their 26 neighbours: the image's edges
        edge = replicate((ndi.maximum_filter(c, size=3) != ndi.minimum_filter(c, size=3)).astype(np.float32), 2) > 0
        diff = np.abs(f - rep)
        assert diff[edge].max() > 0.3 * c.max()  # edges resolved, not copied
        assert np.mean(diff[~edge] > 1e-3 * c.max()) < 0.002  # the interior is the same
        assert np.mean(diff[edge] > 1e-3 * c.max()) > 0.2


def test_an_oversampled_phantom_acquisition_projects_the_fine_evaluation_not_replicated_voxels():
    g = geometry(n=16, views=6)
    state = [paper_states("mcat")[1]]
    kw = dict(counts_heart=1e5, noise=False, supersample=2)
    acq = simulate_phantom_acquisition("mcat", state, g, projector_for=factory_for(g, 2), oversample=2, **kw)
    sim = acq.simulated
    assert sim.projections.metadata["fine_grid"] == "phantom evaluated analytically"
    fine = make_phantom("mcat", size=32, voxel_mm=12.5, motion=state[0][1], supersample=2)
    ray = RayProjector(g, oversample=2, mu_map_cm=fine.mu_map_cm.data)
    direct = ray.forward(fine.activity.data) * sim.scale
    assert np.allclose(sim.expected["photopeak"], direct, rtol=1e-4, atol=1e-5 * direct.max())
    coarse = ObjectState.from_phantom(make_phantom("mcat", size=16, motion=state[0][1], supersample=2))
    rep = project_states([replicate_state(coarse, g, oversample=2)], g, projector_for=factory_for(g, 2), oversample=2)
    err = rel_l2(rep.total * sim.scale, sim.expected["photopeak"])
    assert err > 0.01  # another object, not the same voxels copied


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 45.0, 200.0])
def test_a_fine_evaluated_uniform_cylinder_projects_to_the_analytic_attenuated_line_integral(theta_deg):
    """An analytic cylinder (radius R, activity 1, μ 0.15 cm⁻¹) evaluated on the 2× finer grid
    and projected without the collimator blur: p(u) = (1 − e^{−μL(u)})/μ / bin_mm with
    L = 2√(R² − u²), averaged over each bin's two fine rays."""
    from gcomreg.geometry import AcquisitionGeometry
    from gcomreg.simulate.phantoms import Compartment, EllipticCylinder, PhantomModel, evaluate

    g = AcquisitionGeometry(angles_deg=(theta_deg,), radius_mm=(200.0,), n_u=32, n_v=4, bin_mm=4.0)
    r_mm, mu_cm, k = 50.0, 0.15, 2
    model = PhantomModel(
        name="cylinder",
        compartments=(Compartment("body", "body", EllipticCylinder((0.0, 0.0, 0.0), (r_mm, r_mm), 100.0), 1.0, mu_cm),),
        activity_unit="relative",
        heart_center_mm=(0.0, 0.0, 0.0),
    )
    ph = evaluate(model, size=state_grid(g, oversample=k)[0], voxel_mm=g.bin_mm / k, supersample=6)
    rp = RayProjector(g, oversample=k, mu_map_cm=ph.mu_map_cm.data, resolution_model=False)
    prof = rp.forward(ph.activity.data)[0].mean(axis=1)
    expected, u = attenuated_cylinder_profile(g, radius_mm=r_mm, mu_cm=mu_cm, oversample=k)
    core = np.abs(u) <= 0.8 * r_mm
    assert np.allclose(prof[core], expected[core], rtol=0.01)
    assert prof.max() < 0.6 * 2.0 * r_mm / g.bin_mm  # attenuated: half the unattenuated chord or less
