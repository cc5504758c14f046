"""Stage 1, simulate: phantoms, SPECT acquisitions with noise and scatter, a tracker's poses.

Modules (pure numpy/scipy; no file I/O):

* :mod:`gcomreg.simulate.phantoms` — the MCAT-like torso, Jaszczak, anthropomorphic phantoms, and the paper's
  motion states (Feng et al. 2006, sec. II.D).
* :mod:`gcomreg.simulate.brain_phantom` — the dynamic brain phantom of the PET frames study (image domain).
* :mod:`gcomreg.simulate.acquisition` — projections of states through the system model
  (:mod:`gcomreg.system`), Poisson noise, scatter windows, schedules.
* :mod:`gcomreg.simulate.raytrace` — the exact ray tracer of an oversampled acquisition.
* :mod:`gcomreg.simulate.acquire` — the front doors ``gcomreg simulate acquisition|project`` call.

The names below are the stage's front doors, re-exported.
"""

from __future__ import annotations

from gcomreg.simulate.acquire import CountSettings, Orbit, PhantomAcquisitionResult, acquire_images, acquire_phantom
from gcomreg.simulate.acquisition import SimulatedAcquisition, add_poisson_noise, simulate_acquisition
from gcomreg.simulate.phantoms import make_phantom, paper_states

__all__ = [
    "CountSettings",
    "Orbit",
    "PhantomAcquisitionResult",
    "SimulatedAcquisition",
    "acquire_images",
    "acquire_phantom",
    "add_poisson_noise",
    "make_phantom",
    "paper_states",
    "simulate_acquisition",
]
