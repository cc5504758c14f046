"""Shared fixtures: small seeded analytic phantoms (see tests/phantoms_for_tests.py)."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from phantoms_for_tests import blob_phantom

from gcomreg.motion import RigidMotion

#: A motion like the paper's MCAT study: 15 degrees about the vertical y axis plus a translation.
TRUE_MOTION = RigidMotion.from_euler((2.0, 15.0, -3.0), translation_mm=(7.0, -5.0, 6.0))


def require_tool(name: str) -> str:
    """Path of an external tool; skip if missing, unless GCOMREG_REQUIRE_TOOLS is set (CI)."""
    path = shutil.which(name)
    if path is None:
        if os.environ.get("GCOMREG_REQUIRE_TOOLS"):
            pytest.fail(f"{name} is required (GCOMREG_REQUIRE_TOOLS is set) but not installed")
        pytest.skip(f"{name} not installed (scripts/install-system-tools.sh installs it)")
    return path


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
