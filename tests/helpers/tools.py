"""External tools the tests run (dciodvfy, transformix, bids-validator, ...)."""

from __future__ import annotations

import os
import shutil

import pytest


def require_tool(name: str) -> str:
    """Path of an external tool; skip if missing, unless GCOMREG_REQUIRE_TOOLS is set (CI)."""
    path = shutil.which(name)
    if path is None:
        if os.environ.get("GCOMREG_REQUIRE_TOOLS"):
            pytest.fail(f"{name} is required (GCOMREG_REQUIRE_TOOLS is set) but not installed")
        pytest.skip(f"{name} not installed (scripts/install-system-tools.sh installs it)")
    return path
