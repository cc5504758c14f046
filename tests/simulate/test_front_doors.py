"""gcomreg.simulate.acquire: the front doors that ``simulate acquisition|project|phantom`` call.

The front door is the orchestration the command used to hold (states, schedule, counts default,
tracker); these tests pin it to the cores it composes, so that the command (parse → this call →
write) and a script get the same data.
"""

from __future__ import annotations

import dataclasses
import doctest

import numpy as np
import pytest

import gcomreg.simulate.acquire
from gcomreg.errors import InputError
from gcomreg.motion import RigidMotion
from gcomreg.simulate.acquire import (
    CountSettings,
    Orbit,
    acquire_images,
    acquire_phantom,
    check_step_views,
    phantom_at_pose,
)
from gcomreg.simulate.acquisition import (
    DEFAULT_COUNTS_HEART,
    phantom_geometry,
    simulate_phantom_acquisition,
    spect_projector_factory,
)
from gcomreg.simulate.phantoms import paper_states
from gcomreg.volume import center_of_mass_mm

SMALL = {"size": 16, "supersample": 1, "orbit": Orbit(n_views=6)}


def test_the_module_example_runs():
    result = doctest.testmod(gcomreg.simulate.acquire, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_the_front_door_is_the_paper_acquisition_of_the_core():
    acq = acquire_phantom("mcat", **SMALL, counts=CountSettings(seed=5))
    geometry = phantom_geometry("mcat", size=16, n_views=6)
    core = simulate_phantom_acquisition(
        "mcat",
        list(paper_states("mcat")),
        geometry,
        projector_for=spect_projector_factory(geometry),
        schedule_kind="alternating",
        supersample=1,
        counts_heart=DEFAULT_COUNTS_HEART,  # the front door's default when no counts are given
        seed=5,
    )
    np.testing.assert_array_equal(acq.simulated.projections.photopeak, core.simulated.projections.photopeak)
    assert acq.schedule.names == core.schedule.names == ("config1", "config2")
    assert acq.schedule_kind == "alternating" and acq.simulated.heart_counts == pytest.approx(1e6)
    assert acq.simulated.projections.metadata["states"] == ["config1", "config2"]
    assert acq.projector == acq.simulated.projections.metadata["projector"]


def test_an_exact_tracker_reports_the_true_motions_relative_to_state_0():
    moved = RigidMotion.from_euler((0.0, 0.0, 5.0), translation_mm=(3.0, 0.0, 0.0))
    states = [("a", RigidMotion.from_euler((0.0, 2.0, 0.0))), ("b", moved)]
    acq = acquire_phantom(
        "mcat", states=states, schedule_kind="step", step_at=(3,), **SMALL, counts=CountSettings(noise=False)
    )
    assert acq.tracker.names == ("a", "b") and acq.simulated.seed is None
    for got, truth in zip(acq.tracker.measured, acq.tracker.truth, strict=True):
        np.testing.assert_allclose(got.matrix, truth.matrix, atol=1e-12)
    np.testing.assert_allclose(acq.tracker.truth[1].matrix, moved.relative_to(states[0][1]).matrix, atol=1e-12)
    np.testing.assert_allclose(acq.tracker.truth[0].matrix, np.eye(4), atol=1e-12)


def test_a_jittered_tracker_is_seeded_by_the_noise_and_differs_from_the_truth():
    jitter = {"tracker_rotation_sd_deg": 0.5, "tracker_translation_sd_mm": 0.5}
    a = acquire_phantom("mcat", **SMALL, counts=CountSettings(seed=3), **jitter)
    b = acquire_phantom("mcat", **SMALL, counts=CountSettings(seed=3), **jitter)
    assert a.tracker.seed == b.tracker.seed == [3, 1]
    np.testing.assert_array_equal(a.tracker.measured[1].matrix, b.tracker.measured[1].matrix)
    assert not np.allclose(a.tracker.measured[1].matrix, a.tracker.truth[1].matrix, atol=1e-6)


def test_states_with_one_name_are_named_by_their_order():
    same = [("x", RigidMotion.identity()), ("x", RigidMotion.from_euler((0.0, 0.0, 3.0)))]
    acq = acquire_phantom("mcat", states=same, **SMALL, counts=CountSettings(noise=False))
    assert acq.tracker.names == ("state0", "state1") == acq.schedule.names


@pytest.mark.parametrize(
    ("kind", "step_at", "message"),
    [("step", (), "needs the time steps"), ("periodic", (3,), "for a step schedule"), ("zigzag", (), "one of")],
)
def test_schedule_checks(kind, step_at, message):
    with pytest.raises(InputError, match=message):
        check_step_views(kind, step_at)
    with pytest.raises(InputError, match=message):
        acquire_phantom("mcat", schedule_kind=kind, step_at=step_at, **SMALL)


def test_no_states_is_an_input_error():
    with pytest.raises(InputError, match="at least one motion state"):
        acquire_phantom("mcat", states=[], **SMALL)


def test_phantom_at_pose_gives_the_centre_that_its_motion_moves():
    motion = RigidMotion.from_euler((0.0, 10.0, 0.0), translation_mm=(5.0, -4.0, 2.0))
    at = phantom_at_pose("mcat", motion=motion, size=16, supersample=1)
    np.testing.assert_allclose(motion.apply(np.array(at.reference_center_mm)), center_of_mass_mm(at.images.activity))
    heart_in_labels = at.images.activity_of(organs=("heart",)).data
    np.testing.assert_array_equal(at.heart.data, heart_in_labels)
    cut = phantom_at_pose("mcat", size=16, supersample=1, measured=(16, 8))
    assert cut.images.activity.shape == (16, 16, 8) and cut.images.activity.fov is not None


def test_images_acquire_like_the_phantom_at_one_pose():
    at = phantom_at_pose("mcat", size=16, supersample=1)
    counts = CountSettings(counts_heart=1e5, noise=False)
    sim = acquire_images(at.images.activity, at.images.mu_map_cm, heart=at.heart, orbit=Orbit(n_views=6), counts=counts)
    assert sim.heart_counts == pytest.approx(1e5) and sim.projections.photopeak.shape == (6, 16, 16)
    assert sim.projections.metadata["projector"] == "gcomreg.system.projector.SpectProjector"
    with pytest.raises(InputError, match="give the counts"):
        acquire_images(at.images.activity, at.images.mu_map_cm)
    with pytest.raises(InputError, match="needs the heart"):
        acquire_images(at.images.activity, at.images.mu_map_cm, counts=CountSettings(counts_heart=1e5))


def test_count_settings_are_frozen_documented_keywords_of_the_core():
    s = CountSettings(counts_total=2e5, noise=False, seed=4)
    assert s.kwargs() == {"counts_heart": None, "counts_total": 2e5, "scatter": None, "noise": False, "seed": 4}
    assert hash(s) == hash(CountSettings(counts_total=2e5, noise=False, seed=4))
    assert all(f"{name} : " in (CountSettings.__doc__ or "") for name in s.kwargs())
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.__setattr__("seed", 5)
    with pytest.raises(InputError, match="not both"):
        CountSettings(counts_heart=1e5, counts_total=1e5)
