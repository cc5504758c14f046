"""Stage 2, reconstruct: OSEM with attenuation, collimator blur and scatter correction, and the
motion-modelled system that reconstructs one image from views taken in several poses
(:mod:`gcomreg.recon.osem`), over the system model of :mod:`gcomreg.system`.

The names below are the stage's front doors, re-exported.
"""

from __future__ import annotations

from gcomreg.recon.osem import OsemResult, OsemSettings, Reconstruction, reconstruct, reconstruct_motion

__all__ = ["OsemResult", "OsemSettings", "Reconstruction", "reconstruct", "reconstruct_motion"]
