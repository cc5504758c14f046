"""Motion inside one acquisition: step schedules, the per-segment fit, detection, the CLI.

Small grids (32³, 30–60 views); the full-size accuracy is the patient_motion study's.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.estimate.projections import (
    _center_of_mass,
    bin_projections,
    coarse_geometry,
    detect_steps,
    estimate_projection_motion,
    fit_segment_motion,
    move_image,
    segments_from_schedule,
    step_schedule,
)
from gcomreg.geometry import ProjectionData
from gcomreg.io.images import read_projection_file
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.io.projections import read_schedule, write_schedule
from gcomreg.motion import RigidMotion, rotation_error_deg
from gcomreg.schedule import MotionSchedule, check_steps, step_views, view_states
from gcomreg.simulate.acquisition import acquisition_geometry, orbit_schedule
from gcomreg.simulate.phantoms import make_phantom
from gcomreg.system.projector import SpectProjector


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def tiny():
    """The MCAT phantom at 32³ and a 30-view cardiac arc (LPO 45° → RAO 45°)."""
    ph = make_phantom("mcat", size=32, supersample=1)
    g = acquisition_geometry(
        n_u=32, n_v=32, bin_mm=12.5, n_views=30, arc_deg=180.0, heads=1, start_deg=225.0, radius_mm=250.0
    )
    return ph.activity.data, ph.mu_map_cm.data, g


def _step_data(x, mu, g, motion, k):
    """Noise-free counts of the model itself: views ≥ k of the object (and μ) moved by ``motion``."""
    a = g.image_affine()
    p = SpectProjector(g, mu_map_cm=mu)
    y = p.forward(x)
    moved = p.with_mu_map(move_image(mu, affine=a, motion=motion))
    y[k:] = moved.forward(move_image(x, affine=a, motion=motion), views=np.arange(k, g.n_views))
    return (y * np.float32(2e6 / float(y.sum()))).astype(np.float32)


# ---------------------------------------------------------------------- schedules
def test_step_views_are_checked():
    assert check_steps([10, 20], n_views=30, n_states=3) == (10, 20)
    for bad, msg in (
        ([20, 10], "increasing"),
        ([0], "between 1"),
        ([30], "between 1"),
        ([5, 10, 15], "need 4 motion states"),
        ([], "at least one"),
    ):
        with pytest.raises(InputError, match=msg):
            check_steps(bad, n_views=30, n_states=3)


def test_step_schedule_moves_all_heads_together():
    g = acquisition_geometry(n_u=8, n_v=8, bin_mm=4.0, n_views=6, arc_deg=90.0, heads=2, start_deg=0.0, radius_mm=100.0)
    s = orbit_schedule([RigidMotion.identity(), RigidMotion.from_translation((1, 0, 0))], g, kind="step", step_at=[4])
    lab = view_states(s)
    assert lab.tolist() == [0, 0, 0, 0, 1, 1] * 2  # head 0's views, then head 1's
    assert step_views(lab[:6]) == (4,)


def test_mixed_schedule_is_refused_for_segments(tiny):
    _, _, g = tiny
    mixed = MotionSchedule(
        states=(RigidMotion.identity(), RigidMotion.identity()), weights=np.full((g.n_views, 2), 0.5)
    )
    with pytest.raises(InputError, match="one state per view"):
        segments_from_schedule(mixed, g)
    short = step_schedule(np.zeros(g.n_views - 1, int), [RigidMotion.identity()])
    with pytest.raises(InputError, match="views but the projections have"):
        segments_from_schedule(short, g)


# ---------------------------------------------------------------------- pieces
def test_binned_projections_match_the_coarse_projector(tiny):
    x, mu, g = tiny
    fine = SpectProjector(g, mu_map_cm=mu).forward(x)
    gc = coarse_geometry(g, 2)
    xc = x.reshape(16, 2, 16, 2, 16, 2).sum(axis=(1, 3, 5))
    muc = mu.reshape(16, 2, 16, 2, 16, 2).mean(axis=(1, 3, 5))
    coarse = SpectProjector(gc, mu_map_cm=muc).forward(xc)
    binned = bin_projections(fine, 2)
    assert binned.sum() == pytest.approx(fine.sum(), rel=1e-5)
    # same counts scale; the shapes differ by the coarser sampling only
    assert coarse.sum() == pytest.approx(binned.sum(), rel=0.05)
    assert np.linalg.norm(coarse - binned) / np.linalg.norm(binned) < 0.15


# ---------------------------------------------------------------------- the fit
@pytest.mark.slow
def test_noise_free_step_motion_is_recovered_with_given_segments(tiny):
    """Given segments and the reference image: 0.1° / 0.1 mm from noise-free counts (32³)."""
    x, mu, g = tiny
    c = _center_of_mass(x, g.image_affine())
    truth = RigidMotion.from_euler((2.0, -3.0, 4.0), translation_mm=(6.0, -5.0, 4.0), center_mm=c)
    k = 12
    y = _step_data(x, mu, g, truth, k)
    data = ProjectionData(geometry=g, windows={"photopeak": y})
    labels = (np.arange(g.n_views) >= k).astype(int)
    res = estimate_projection_motion(data, mu_map_cm=mu, labels=labels, reference_image=x, rounds=1)
    est = res.motions[1]
    assert res.motions[0].allclose(RigidMotion.identity())
    assert rotation_error_deg(est, truth) < 0.1
    pts = c[None, :] + np.array([[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 0, 50]], float)
    assert np.max(np.linalg.norm(est.apply(pts) - truth.apply(pts), axis=1)) < 0.1 + 50 * np.deg2rad(0.1)
    assert np.linalg.norm(est.apply(c[None])[0] - truth.apply(c[None])[0]) < 0.1
    # the schedule carries the timing and the estimated states
    assert step_views(view_states(res.schedule)) == (k,)


@pytest.mark.slow
def test_fit_without_the_mu_map_moving_is_worse(tiny):
    """The μ-map moves with the object: a fit that keeps it still is biased (guards mu_to_reference=None)."""
    x, mu, g = tiny
    truth = RigidMotion.from_translation((0.0, 12.0, 0.0))
    y = _step_data(x, mu, g, truth, 0)
    views = np.arange(g.n_views)
    good = fit_segment_motion(y, g, x, views=views, mu_map_cm=mu)
    still = fit_segment_motion(y, g, x, views=views, mu_map_cm=mu, mu_to_reference=None)
    c = _center_of_mass(x, g.image_affine())
    err = [np.linalg.norm(f.motion.apply(c[None])[0] - truth.apply(c[None])[0]) for f in (good, still)]
    assert err[0] < 0.05
    assert err[1] > 2 * err[0]


@pytest.mark.slow
def test_mu_map_moved_lazily_ends_where_moving_it_for_every_candidate(tiny):
    """The μ-map moved only when a candidate strays 0.5 mm from where it was last moved, and put
    in place once the iterations converge: both within 0.1° / 0.1 mm of the truth (noise-free,
    the model's own data) and within 0.05° of each other."""
    x, mu, g = tiny
    c = _center_of_mass(x, g.image_affine())
    truth = RigidMotion.from_euler((2.0, -3.0, 4.0), translation_mm=(6.0, -5.0, 4.0), center_mm=c)
    y = _step_data(x, mu, g, truth, 12)
    views = np.arange(12, g.n_views)
    fits = [
        fit_segment_motion(
            y, g, x, views=views, mu_map_cm=mu, center_mm=c, mu_tolerance_mm=tol, max_iterations=[10, 20]
        )
        for tol in (0.0, 0.5)
    ]
    for f in fits:
        assert rotation_error_deg(f.motion, truth) < 0.1
        assert np.linalg.norm(f.motion.apply(c[None])[0] - truth.apply(c[None])[0]) < 0.1
    assert rotation_error_deg(fits[0].motion, fits[1].motion) < 0.05


# ---------------------------------------------------------------------- detection
def _poisson(y, seed):
    return np.random.default_rng(seed).poisson(y).astype(np.float32)


def test_detection_finds_a_step_and_none_in_a_static_acquisition(tiny):
    x, mu, g = tiny
    c = _center_of_mass(x, g.image_affine())
    truth = RigidMotion.from_euler((0.0, 0.0, 5.0), translation_mm=(8.0, -6.0, 5.0), center_mm=c)
    p = SpectProjector(g, mu_map_cm=mu)
    static_model = p.forward(x) * np.float32(2e6 / float(p.forward(x).sum()))
    for seed in (1, 2):
        moved = detect_steps(_poisson(_step_data(x, mu, g, truth, 17), seed), g, static_model=static_model)
        assert len(moved.step_at) == 1 and abs(moved.step_at[0] - 17) <= 1
        assert moved.ranges[0][0] <= moved.step_at[0] <= moved.ranges[0][1]
        still = detect_steps(_poisson(static_model, seed), g, static_model=static_model)
        assert still.step_at == ()
        assert np.all(still.labels == 0)


# ---------------------------------------------------------------------- CLI
def test_cli_simulate_step_and_round_trip_into_recon_mc(tmp_path, capsys):
    states = MotionSet(
        frames=[
            MotionRecord(motion=RigidMotion.identity(), index=0, moving="still"),
            MotionRecord(motion=RigidMotion.from_euler((0, 0, 4), translation_mm=(6, -4, 3)), index=1, moving="moved"),
        ]
    )
    write_motion_file(tmp_path / "states.json", states)
    proj = tmp_path / "step.nii.gz"
    common = [
        "simulate",
        "acquisition",
        "mcat",
        "--states",
        tmp_path / "states.json",
        "--schedule-kind",
        "step",
        "--size",
        "16",
        "--voxel-subsamples",
        "1",
        "--views",
        "24",
        "-q",
        "--seed",
        "4",
    ]
    for bad, msg in (("12,6", "need 3 motion states"), ("30", "between 1"), ("0", "between 1"), ("x", "comma")):
        code, _, err = run([*common, "--step-at-views", bad, "-o", tmp_path / "bad.nii.gz"], capsys)
        assert code != 0 and err.startswith("Error:") and msg in err
        assert not (tmp_path / "bad.nii.gz").exists()
    code, _, err = run([*common, "--step-at-views", "10", "-o", proj], capsys)
    assert code == 0, err
    sched = read_schedule(tmp_path / "step_schedule.json")
    assert view_states(sched).tolist() == [0] * 10 + [1] * 14
    code, _, err = run(
        ["simulate", "phantom", "mcat", "--size", "16", "--voxel-subsamples", "1", "-o", tmp_path / "ph", "-q"], capsys
    )
    assert code == 0, err
    mu = tmp_path / "ph" / "mu.nii.gz"
    out = tmp_path / "motion.json"
    code, stdout, err = run(
        [
            "estimate-projections",
            proj,
            "--mu",
            mu,
            "--schedule",
            tmp_path / "step_schedule.json",
            "--rounds",
            "1",
            "--schedule-out",
            tmp_path / "seg.json",
            "-o",
            out,
        ],
        capsys,
    )
    assert code == 0, err
    assert "round 1 (1/1 at full resolution)" in stdout
    ms = read_motion_file(out)
    assert len(ms.frames) == 2 and ms.frames[0].method == "baseline"
    assert ms.frames[0].motion.allclose(RigidMotion.identity())
    info = json.loads(out.read_text())["estimate_projections"]
    assert info["segments"] == "given" and info["step_at_views"] == [10]
    mc_args = ["--schedule", tmp_path / "step_schedule.json", "--states-from", out, "--mu", mu, "--iterations", "1"]
    code, _, err = run(["recon-mc", proj, *mc_args, "-o", tmp_path / "mc.nii.gz", "-q"], capsys)
    assert code == 0, err
    written = read_schedule(tmp_path / "seg.json")
    assert np.allclose(written.states[1].matrix, ms.frames[1].motion.matrix)
    # a schedule that does not fit the projections: a clean error, no output
    bad = tmp_path / "bad_schedule.json"
    write_schedule(bad, step_schedule(np.zeros(20, int), [RigidMotion.identity()]))
    code, _, err = run(["estimate-projections", proj, "--mu", mu, "--schedule", bad, "-o", tmp_path / "x.json"], capsys)
    assert code == 1 and err.startswith("Error:") and "20 views" in err
    assert not (tmp_path / "x.json").exists()
    data = read_projection_file(proj)
    assert data.geometry.n_views == 24
