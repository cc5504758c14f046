"""gcomreg: rigid-body motion in emission tomography.

Generalized centre-of-mass points (Feng et al., IEEE TNS 53(5), 2006), principal
axes, intensity refinement, SPECT simulation, OSEM and motion compensation.
The numerical cores (``motion``, ``volume``, ``resample``, ``metrics``,
``estimate``) are pure numpy/scipy; files live in ``gcomreg.io``; the command
line in ``gcomreg.cli``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("gcomreg")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
