"""The simulation policies that moved out of cli/simulate.py into the cores, so that the CLI, the
workflow steps and a Python user get the same: seeds, the tracker's stream, the paper's defaults,
the forward model, the tracker algebra (through gcomreg.motion)."""

from __future__ import annotations

import pytest

from gcomreg.errors import InputError
from gcomreg.motion import RigidMotion
from gcomreg.simulate.acquisition import (
    RAY_PROJECTOR,
    SPECT_PROJECTOR,
    TRACKER_STREAM,
    forward_model,
    phantom_geometry,
    seed_from_text,
    tracker_motions,
    tracker_seed,
    unique_state_names,
)
from gcomreg.simulate.phantoms import PAPER_ORBITS, PAPER_SCHEDULES


def test_text_seeds_are_hashed_and_digits_are_the_number():
    assert seed_from_text(12) == seed_from_text("12") == 12
    assert seed_from_text("2006-r0") == seed_from_text("2006-r0") != seed_from_text("2006-r1")
    assert 0 <= seed_from_text("x") < 2**64
    for bad in (-1, "", True):
        with pytest.raises(InputError):
            seed_from_text(bad)


def test_the_tracker_has_its_own_stream_of_the_noise_seed():
    assert tracker_seed(7) == [7, TRACKER_STREAM] and TRACKER_STREAM != 0
    a, b = tracker_seed(None), tracker_seed(None)
    assert a[1] == b[1] == TRACKER_STREAM and a[0] != b[0]  # fresh base seeds


def test_phantom_geometry_takes_the_papers_orbit_for_what_is_not_given():
    g = phantom_geometry("anthropomorphic", size=32)
    paper = PAPER_ORBITS["anthropomorphic"]
    assert g.n_u == g.n_v == 32 and g.bin_mm == pytest.approx(400.0 / 32)
    assert g.n_views == paper["n_views"] * paper["heads"] and g.angles_deg[0] == pytest.approx(paper["start_deg"])
    g2 = phantom_geometry("mcat", size=16, voxel_mm=5.0, n_views=8, heads=2)
    assert g2.bin_mm == 5.0 and g2.n_views == 16
    assert PAPER_SCHEDULES["anthropomorphic"] == "periodic" and PAPER_SCHEDULES["mcat"] == "alternating"


def test_duplicate_state_names_are_replaced_by_numbers():
    m = RigidMotion.identity()
    assert [n for n, _ in unique_state_names([("a", m), ("b", m)])] == ["a", "b"]
    assert [n for n, _ in unique_state_names([("a", m), ("a", m)])] == ["state0", "state1"]


def test_forward_model_is_the_reconstructions_projector_or_the_ray_driven_one():
    g = phantom_geometry("mcat", size=8, n_views=2)
    assert forward_model(g)[1] == SPECT_PROJECTOR
    assert forward_model(g, oversample=2)[1] == RAY_PROJECTOR


def test_relative_to_is_the_motion_from_the_base_pose():
    t0 = RigidMotion.from_euler((0, 0, 10), translation_mm=(3, 0, 0))
    tk = RigidMotion.from_euler((5, 0, 0), translation_mm=(0, 2, 1))
    rel = tk.relative_to(t0)
    assert (rel @ t0).allclose(tk)
    exact = tracker_motions([t0, tk], rotation_sd_deg=0.0, translation_sd_mm=0.0)
    assert exact[0].allclose(RigidMotion.identity()) and exact[1].allclose(rel)
