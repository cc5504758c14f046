"""``provenance.json``: what ran, with which code, environment, variables and seeds.

Schema ``gcomreg-provenance/1``: the workflow file (path and SHA-256), gcomreg's version
and code fingerprint, Python and the versions of numpy, scipy, nibabel, pydicom (and the
other libraries the steps use), the platform, the executor, the profile, the resolved
variables and overrides, every step's parameters (command line or params), status,
reason, exit code, worker, timings (wall-clock, ISO 8601 UTC) and the seeds found in the
parameters, and the run's start and end.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from gcomreg.io.atomic import atomic_write_text
from gcomreg.workflow.hashing import code_fingerprint, file_sha256

__all__ = ["PROVENANCE_SCHEMA", "environment", "iso_time", "workflow_file_digest", "write_json"]

PROVENANCE_SCHEMA = "gcomreg-provenance/1"
_PACKAGES = (
    "numpy",
    "scipy",
    "nibabel",
    "pydicom",
    "click",
    "rich",
    "PyYAML",
    "matplotlib",
    "dask",
    "distributed",
)


def iso_time(epoch_s: float | None) -> str | None:
    """Seconds since the epoch → ``2026-05-01T12:00:00.123456+00:00`` (UTC); None stays None."""
    if epoch_s is None:
        return None
    return _dt.datetime.fromtimestamp(epoch_s, tz=_dt.timezone.utc).isoformat()


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def environment() -> dict[str, Any]:
    """gcomreg version and code digest, Python, library versions and the platform."""
    code = code_fingerprint()
    return {
        "gcomreg": {"version": code.version, "code_sha256": code.source_sha256, "code": code.text},
        "python": {
            "version": platform.python_version(),
            "implementation": platform.python_implementation(),
            "executable": sys.executable,
        },
        "packages": {name: _version(name) for name in _PACKAGES},
        "platform": {
            "system": platform.system(),
            "release": platform.release(),
            "machine": platform.machine(),
            "platform": platform.platform(),
            "node": platform.node(),
        },
    }


def workflow_file_digest(path: Path) -> str | None:
    """SHA-256 of a file recorded in the provenance (the workflow, the CSV); None if unreadable."""
    try:
        return file_sha256(path)
    except OSError:
        return None


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(data, indent=2, default=str) + "\n")
