"""The cores' names and defaults that the commands' ``--help`` shows, without importing the cores.

``gcomreg CMD --help`` must not import numpy or scipy (a batch script or a shell completion pays
the start-up on every call; docs/architecture.md, "Start-up"). The click options need these
values when a command module is imported, and the cores that own them import numpy, so they are
repeated here; ``tests/cli/test_startup.py`` checks that each one equals its owner's, so a change in
a core that is not made here fails the suite.
"""

from __future__ import annotations

__all__ = [
    "DEFAULT_ROUNDS",
    "DEFAULT_START",
    "DEFAULT_TOL_DEG",
    "DEFAULT_TOL_MM",
    "DEW_K_DEFAULT",
    "GAUSSIAN_SIGMA_VOX",
    "PHANTOM_NAMES",
    "SCATTER_METHODS",
    "STARTS",
]

#: :data:`gcomreg.simulate.phantoms.PHANTOM_NAMES`
PHANTOM_NAMES = ("mcat", "anthropomorphic", "gated")
#: :data:`gcomreg.resample.GAUSSIAN_SIGMA_VOX` (FWHM = 1 voxel), voxels
GAUSSIAN_SIGMA_VOX = 0.42466090014400953
#: :data:`gcomreg.recon.osem.SCATTER_METHODS` and :data:`gcomreg.recon.osem.DEW_K_DEFAULT`
SCATTER_METHODS = ("none", "dew", "tew")
DEW_K_DEFAULT = 0.5
#: :data:`gcomreg.estimate.realign.STARTS`, ``DEFAULT_ROUNDS``, ``DEFAULT_START``, ``DEFAULT_TOL_DEG`` (deg),
#: ``DEFAULT_TOL_MM`` (mm)
STARTS = ("identity", "nac")
DEFAULT_ROUNDS = 4
DEFAULT_START = "nac"
DEFAULT_TOL_DEG = 0.05
DEFAULT_TOL_MM = 0.05
