"""Shared fixtures: small seeded analytic phantoms (see tests/helpers/phantoms.py)."""

from __future__ import annotations

import pytest

from gcomreg.motion import RigidMotion
from tests.helpers.phantoms import blob_phantom

#: A motion like the paper's MCAT study: 15 degrees about the vertical y axis plus a translation.
TRUE_MOTION = RigidMotion.from_euler((2.0, 15.0, -3.0), translation_mm=(7.0, -5.0, 6.0))


@pytest.fixture(scope="session")
def true_motion() -> RigidMotion:
    return TRUE_MOTION


@pytest.fixture(scope="session")
def smooth_pair():
    """Noise-free 48³ pair (4 mm voxels): reference and the object moved by TRUE_MOTION."""
    return blob_phantom((48, 48, 48)), blob_phantom((48, 48, 48), motion=TRUE_MOTION)


@pytest.fixture(scope="module")
def dask_scheduler():
    """Address of a local two-worker Dask cluster (processes), one per test module; skip without dask."""
    distributed = pytest.importorskip("distributed")  # the test extra installs it; CI has it
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
