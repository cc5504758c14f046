"""gcomreg: rigid-body motion in emission tomography.

Generalized centre-of-mass points (Feng et al., IEEE TNS 53(5), 2006), principal
axes, intensity refinement, SPECT simulation, OSEM and motion compensation.
The numerical cores (``motion``, ``volume``, ``resample``, ``metrics``,
``estimate``) are pure numpy/scipy; files live in ``gcomreg.io``; the command
line in ``gcomreg.cli``.

``__version__`` is read from the installed package's metadata on first use (importing
:mod:`importlib.metadata` costs a command's start-up tens of milliseconds).
"""

from __future__ import annotations

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("gcomreg")
        except PackageNotFoundError:  # running from a source tree that is not installed
            v = "0.0.0+unknown"
        globals()["__version__"] = v
        return v
    raise AttributeError(f"module 'gcomreg' has no attribute {name!r}")
