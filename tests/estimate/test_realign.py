"""One μ-map for every pose: ``move_image``, ``reconstruct --mu-motion`` and ``gcomreg realign``."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy import ndimage as ndi

from gcomreg.cli.main import main
from gcomreg.cli.realign import recon_paths
from gcomreg.errors import InputError
from gcomreg.estimate import EstimationSettings
from gcomreg.estimate.realign import motion_change, realign
from gcomreg.io.images import read_projection_file, read_volume, write_image
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import OsemSettings, mu_map_in_pose, reconstruct
from gcomreg.resample import move_image
from gcomreg.simulate.phantoms import MCAT_MOTION, make_phantom
from gcomreg.volume import Volume, grid_points_mm
from tests.helpers.cli import mcat_pair


def _run(capsys, args):
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _assert_error(code, err, match):
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error:"), err
    assert match in lines[0], lines[0]


# ---------------------------------------------------------------------- move_image
def test_move_image_follows_the_motion_convention():
    """A point at x in the reference is at M·x after the move: its voxel lands at A⁻¹·M·A·ijk."""
    affine = np.diag([2.0, 2.0, 2.0, 1.0])
    affine[:3, 3] = -15.0
    img = np.zeros((16, 16, 16), np.float32)
    img[5, 6, 7] = 1.0
    m = RigidMotion.from_euler((0, 0, 90), translation_mm=(2.0, 0.0, 4.0))
    moved = move_image(img, affine=affine, motion=m, interp="nearest")
    x = affine[:3, :3] @ [5, 6, 7] + affine[:3, 3]
    ijk = np.linalg.solve(affine[:3, :3], m.apply(x) - affine[:3, 3])
    assert [int(v) for v in np.argwhere(moved > 0.5)[0]] == [round(v) for v in ijk]
    # ... and moving back by the inverse undoes it.
    back = move_image(moved, affine=affine, motion=m.inverse(), interp="nearest")
    assert np.array_equal(back, img)


@pytest.fixture(scope="module")
def mcat_mu_pair():
    """The MCAT μ-map in configuration 1 and, simulated analytically, in configuration 2."""
    ref = make_phantom("mcat", size=64)
    moved = make_phantom("mcat", size=64, motion=MCAT_MOTION)
    return ref.mu_map_cm, moved.mu_map_cm


def test_mu_motion_reproduces_the_mu_map_simulated_in_the_moved_pose(mcat_mu_pair):
    """The reference μ-map moved by the paper's MCAT motion (15° about y + translation) against
    the phantom evaluated in that pose (64³, partial-volume rasterised): relative L2 0.062
    (measured; the unmoved μ-map is 0.55 away). The residual sits at the edges: voxels whose
    3×3×3 neighbourhood is uniform in the simulated moved map keep their value exactly."""
    mu1, mu2 = mcat_mu_pair
    moved = mu_map_in_pose(mu1.data, affine=mu1.affine, motion=MCAT_MOTION)
    truth = mu2.data
    rel = np.linalg.norm(moved - truth) / np.linalg.norm(truth)
    rel_unmoved = np.linalg.norm(mu1.data - truth) / np.linalg.norm(truth)
    assert rel < 0.08, rel
    assert rel < 0.15 * rel_unmoved
    uniform = (ndi.maximum_filter(truth, size=5) == ndi.minimum_filter(truth, size=5)) & (truth > 0)
    assert uniform.sum() > 0.2 * (truth > 0).sum()
    assert np.abs(moved[uniform] - truth[uniform]).max() < 1e-5
    # Value-conserving: no overshoot beyond the input's range, no negative μ.
    assert moved.min() >= 0 and moved.max() <= mu1.data.max() + 1e-6


def test_mu_map_in_pose_leaves_the_identity_alone(mcat_mu_pair):
    mu1, _ = mcat_mu_pair
    same = mu_map_in_pose(mu1.data, affine=mu1.affine, motion=RigidMotion.identity())
    assert np.array_equal(same, mu1.data)


# ---------------------------------------------------------------------- the tiny MCAT pair
@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The MCAT pair at 32³: configurations 1 and 2, 60 views over 180°, 1M counts in the heart."""
    d = tmp_path_factory.mktemp("realign")
    mcat_pair(d, size=32, seed="13-{c}")
    write_motion_file(
        d / "truth2.json",
        MotionSet(
            frames=[MotionRecord(motion=RigidMotion.identity(), index=0), MotionRecord(motion=MCAT_MOTION, index=1)]
        ),
    )
    return d


def test_reconstruct_mu_motion_moves_the_mu_map_before_attenuation_correction(pair, capsys, tmp_path):
    """``--mu mu1 --mu-motion truth.json#1`` is the reconstruction with the moved μ-map itself."""
    d = pair
    out = tmp_path / "r.nii.gz"
    mu_motion = f"{d / 'truth2.json'}#1"
    args = ["reconstruct", d / "p2.nii.gz", "--mu", d / "config1/mu.nii.gz", "--mu-motion", mu_motion, "-o", out]
    code, _, err = _run(capsys, [*args, "--iterations", 1, "--subsets", 10])
    assert code == 0, err
    data = read_projection_file(d / "p2.nii.gz")
    mu1 = read_volume(d / "config1/mu.nii.gz")
    expected = reconstruct(
        data,
        mu_map_cm=move_image(mu1.data, affine=mu1.affine, motion=MCAT_MOTION),
        osem=OsemSettings(iterations=1, subsets=10),
    )
    assert np.allclose(read_volume(out).data, expected.image, rtol=1e-5, atol=1e-6 * expected.image.max())
    unmoved = reconstruct(data, mu_map_cm=mu1.data, osem=OsemSettings(iterations=1, subsets=10))
    assert not np.allclose(unmoved.image, expected.image, rtol=1e-3)


@pytest.mark.parametrize(
    ("spec", "extra", "match"),
    [
        ("truth2.json", [], "has 2 frames; pick one"),
        ("truth2.json#5", [], "no frame 5"),
        ("truth2.json#x", [], "must be a number"),
        ("missing.json", [], "no such motion file"),
    ],
)
def test_reconstruct_mu_motion_bad_specs_are_one_line_errors(pair, capsys, tmp_path, spec, extra, match):
    d = pair
    out = tmp_path / "r.nii.gz"
    code, _, err = _run(
        capsys,
        ["reconstruct", d / "p2.nii.gz", "--mu", d / "config1/mu.nii.gz", "--mu-motion", d / spec, "-o", out, *extra],
    )
    _assert_error(code, err, match)
    assert not out.exists()


def test_reconstruct_mu_motion_needs_mu(pair, capsys, tmp_path):
    code, _, err = _run(
        capsys, ["reconstruct", pair / "p2.nii.gz", "--mu-motion", pair / "truth2.json#1", "-o", tmp_path / "r.nii.gz"]
    )
    _assert_error(code, err, "give --mu too")


@pytest.mark.slow
def test_realign_converges_and_ends_closer_to_the_truth_than_its_first_round(pair, capsys, tmp_path):
    """From the identity (the reference μ-map for both poses, the clinic without realignment),
    GCOM + refine on the 32³ pair: round 1 is 5 mm off (mean displacement); the rounds settle
    within the tolerances and end at least 2x closer to the truth than round 1 (measured over
    three seeds: round 1 4.3–5.1° / 5.4–5.8 mm, final 0.6–2.2° / 0.7–1.8 mm)."""
    d = pair
    out = tmp_path / "motion.json"
    rec = tmp_path / "rec"
    args = ["realign", d / "p1.nii.gz", d / "p2.nii.gz", "--mu", d / "config1/mu.nii.gz", "-o", out, "--recon-dir", rec]
    stop = ["--rounds", 10, "--tol-deg", 0.1, "--tol-mm", 0.1]
    code, stdout, err = _run(
        capsys, [*args, "--refine", "--start", "identity", *stop, "--iterations", 2, "--subsets", 10]
    )
    assert code == 0, err
    assert "round 1: change" in err and "(settled)" in err
    assert "realign: settled after" in stdout
    doc = json.loads(out.read_text())
    hist = doc["realign"]
    assert hist["converged"] is True and hist["start"] == "identity"
    rounds = hist["rounds"]
    assert rounds[0]["round"] == 0 and len(rounds) == hist["rounds_run"] + 1
    last = rounds[-1]["frames"][0]
    assert last["change_deg"] < 0.1 and last["change_mm"] < 0.1
    # The μ-map of each round is the previous round's motion.
    for prev, cur in itertools.pairwise(rounds[1:]):
        assert np.allclose(cur["frames"][0]["mu_matrix"], prev["frames"][0]["matrix"])
    ms = read_motion_file(out)
    assert len(ms.frames) == 1 and ms.frames[0].moving == str(rec / "p2.nii.gz")
    assert np.allclose(ms.frames[0].motion.matrix, last["matrix"])
    obj = read_volume(d / "config1/activity.nii.gz")
    pts = grid_points_mm(obj, obj.data > 0)

    def err_deg_mm(matrix):
        e = motion_error(
            RigidMotion.from_matrix(matrix, orthonormalize=True), MCAT_MOTION, points_mm=pts, center_mm=pts.mean(axis=0)
        )
        return e.rotation_error_deg, e.mean_displacement_error_mm

    first = err_deg_mm(rounds[1]["frames"][0]["matrix"])
    final = err_deg_mm(last["matrix"])
    assert first[0] > 2.0 and first[1] > 2.0, first
    assert final[0] < first[0] / 2 and final[1] < first[1] / 2, (first, final)
    # --recon-dir kept both reconstructions; the moving one was made with the μ-map moved.
    assert read_volume(rec / "p1.nii.gz").shape == (32, 32, 32)
    assert read_volume(rec / "p2.nii.gz").data.max() > 0


@pytest.mark.slow
def test_realign_core_nac_start_and_history(pair):
    """The NAC start estimates round 0 without a μ-map; a one-round run reports no convergence
    unless the change is within the tolerances, and round 1's μ-map is the start's motion."""
    d = pair
    p1, p2 = read_projection_file(d / "p1.nii.gz"), read_projection_file(d / "p2.nii.gz")
    mu = read_volume(d / "config1/mu.nii.gz").data
    seen = []
    res = realign(
        p1,
        [p2],
        mu_map_cm=mu,
        start="nac",
        rounds=1,
        on_round=seen.append,
        osem=OsemSettings(iterations=1, subsets=10),
        estimation=EstimationSettings(method="pa"),
    )
    assert [r.round for r in seen] == [0, 1] and res.n_rounds == 1
    assert seen[0].rmsd and seen[0].max_change_deg > 5.0  # the start is already near the 15° motion
    assert res.rounds[1].mu_motions[0].allclose(res.rounds[0].motions[0])
    deg, _ = motion_change(res.motions[0], res.rounds[0].motions[0], points_mm=np.zeros((1, 3)))
    assert deg == pytest.approx(res.rounds[1].change_deg[0], abs=1e-9)
    assert res.converged == (res.rounds[1].max_change_deg < 0.05 and res.rounds[1].max_change_mm < 0.05)
    assert res.history_json()["rounds"][1]["frames"][0]["mu_matrix"] == res.rounds[0].motions[0].matrix.tolist()


def test_realign_refuses_inputs_it_cannot_use(pair, capsys, tmp_path):
    d = pair
    p1 = read_projection_file(d / "p1.nii.gz")
    mu = read_volume(d / "config1/mu.nii.gz")
    with pytest.raises(InputError, match="at least one moving"):
        realign(p1, [], mu_map_cm=mu.data)
    with pytest.raises(InputError, match="no positive voxel"):
        realign(p1, [p1], mu_map_cm=np.zeros_like(mu.data))
    with pytest.raises(InputError, match="unknown start"):
        realign(p1, [p1], mu_map_cm=mu.data, start="psychic")
    write_image(tmp_path / "mu_small.nii.gz", Volume(mu.data[:, :, :30], mu.affine))
    out = tmp_path / "m.json"
    code, _, err = _run(
        capsys, ["realign", d / "p1.nii.gz", d / "p2.nii.gz", "--mu", tmp_path / "mu_small.nii.gz", "-o", out]
    )
    _assert_error(code, err, "mu_small.nii.gz")
    assert not out.exists()
    code, _, err = _run(
        capsys, ["realign", d / "p1.nii.gz", tmp_path / "nothing.nii.gz", "--mu", d / "config1/mu.nii.gz", "-o", out]
    )
    _assert_error(code, err, "nothing.nii.gz")
    assert not out.exists()


def test_recon_paths_are_unique():
    from pathlib import Path

    assert recon_paths(Path("r"), [Path("a/p1.nii.gz"), Path("b/p2.dcm")]) == [Path("r/p1.nii.gz"), Path("r/p2.nii.gz")]
    assert recon_paths(Path("r"), [Path("a/p.nii.gz"), Path("b/p.nii.gz")]) == [
        Path("r/0_p.nii.gz"),
        Path("r/1_p.nii.gz"),
    ]


def test_recon_mc_moves_the_mu_map_with_each_state_from_an_estimated_motion_file():
    """recon-mc --states-from: the states come from the motion file (as 'estimate' or 'realign'
    writes it, one frame fewer than states) and each state's attenuation uses the reference
    μ-map moved by that state's motion, with the state's interpolation (here Gaussian); the
    reference state keeps the μ-map unresampled."""
    from pathlib import Path

    from gcomreg.cli.reconstruct import states_from
    from gcomreg.recon.osem import MotionModelledSystem
    from gcomreg.resample import interpolation_matrix, voxel_map
    from gcomreg.schedule import alternating
    from gcomreg.system.projector import SpectProjector
    from tests.helpers.spect import ellipsoid, make_geometry

    g = make_geometry(n_u=16, n_v=8, bin_mm=6.0, n_views=8)
    mu = ellipsoid(g, center_mm=(0, 0, 0), semi_axes_mm=(40, 28, 20), value=0.15)
    true = RigidMotion.from_euler((0, 0, 10), translation_mm=(6, -4, 0))
    estimated = RigidMotion.from_euler((0, 0, 8), translation_mm=(5, -3, 1))
    schedule = alternating((RigidMotion.identity(), true), n_views=8)
    schedule = states_from(MotionSet(frames=[MotionRecord(motion=estimated)]), schedule, source=Path("motion.json"))
    system = MotionModelledSystem(SpectProjector(g, mu_map_cm=mu), schedule, interp="gaussian")
    affine = g.image_affine()
    w = interpolation_matrix(
        input_shape=mu.shape,
        output_shape=mu.shape,
        interp="gaussian",
        vmap=voxel_map(reference_affine=affine, moving_affine=affine, motion=estimated.inverse()),
    )
    mu_state = system._projectors[1].mu_map_cm
    assert mu_state is not None
    assert np.allclose(mu_state, (w @ mu.ravel()).reshape(mu.shape), atol=1e-6)
    # The same pose as the trilinear move reconstruct --mu-motion makes, up to the kernel's blur.
    trilinear = move_image(mu, affine=affine, motion=estimated)
    assert np.linalg.norm(mu_state - trilinear) < 0.15 * np.linalg.norm(trilinear)
    assert np.linalg.norm(mu_state - mu) > 0.3 * np.linalg.norm(mu)
    assert np.array_equal(system._projectors[0].mu_map_cm, mu)


@pytest.mark.slow
def test_realign_handles_several_moving_acquisitions_in_order(pair, capsys, tmp_path):
    """Two moving acquisitions (the moved pose and the reference's own projections): one frame
    each, in order; the second stays near the identity; --recon-dir names clash-free files."""
    d = pair
    out = tmp_path / "m.json"
    inputs = [d / "p1.nii.gz", d / "p2.nii.gz", d / "p1.nii.gz"]
    args = ["realign", *inputs, "--mu", d / "config1/mu.nii.gz", "-o", out, "--recon-dir", tmp_path / "rec"]
    code, _, err = _run(capsys, [*args, "--method", "pa", "--no-refine", "--rounds", 1, "--iterations", 1, "-q"])
    assert code == 0, err
    ms = read_motion_file(out)
    assert [f.index for f in ms.frames] == [0, 1]
    assert ms.frames[0].motion.rotation_angle_deg > 10.0
    assert ms.frames[1].motion.rotation_angle_deg < 1.0
    assert ms.frames[1].moving == str(tmp_path / "rec" / "2_p1.nii.gz")
    assert len(json.loads(out.read_text())["realign"]["rounds"][1]["frames"]) == 2
