"""Small dynamic series for the tests: frames of a blob phantom, their frame times, and a BIDS-PET
sidecar with every REQUIRED key."""

from __future__ import annotations

import numpy as np

from gcomreg.timing import FrameTimes
from gcomreg.volume import Volume
from tests.helpers.phantoms import blob_phantom, grid_affine

SHAPE = (10, 9, 8)

#: A sidecar with every key BIDS-PET makes REQUIRED (values of a plausible FDG brain scan).
BIDS_REQUIRED = {
    "Manufacturer": "Siemens",
    "ManufacturersModelName": "Biograph mCT",
    "Units": "Bq/mL",
    "TracerName": "FDG",
    "TracerRadionuclide": "F18",
    "InjectedRadioactivity": 185.0,
    "InjectedRadioactivityUnits": "MBq",
    "InjectedMass": "n/a",
    "InjectedMassUnits": "n/a",
    "SpecificRadioactivity": "n/a",
    "SpecificRadioactivityUnits": "n/a",
    "ModeOfAdministration": "bolus",
    "TimeZero": "10:15:00",
    "ScanStart": 0.0,
    "InjectionStart": -30.0,
    "AcquisitionMode": "list mode",
    "ImageDecayCorrected": True,
    "ImageDecayCorrectionTime": 0.0,
    "ReconMethodName": "OSEM",
    "ReconMethodParameterLabels": ["subsets", "iterations"],
    "ReconMethodParameterUnits": ["none", "none"],
    "ReconMethodParameterValues": [21, 3],
    "ReconFilterType": "Gaussian",
    "ReconFilterSize": 4.0,
    "AttenuationCorrection": "CT-based",
}


def frames(n: int, *, seed: int = 0) -> list[Volume]:
    rng = np.random.default_rng(seed)
    base = blob_phantom(SHAPE, affine=grid_affine(SHAPE, 2.5, oblique_deg=(5.0, 0.0, 10.0)))
    return [base.with_data(base.data * 100.0 * (k + 1) + rng.uniform(0, 1, SHAPE)) for k in range(n)]


def times(n: int) -> FrameTimes:
    durations = np.array([10.0, 10.0, 30.0, 60.0, 120.0, 300.0, 300.0][:n])
    return FrameTimes(np.concatenate([[0.0], np.cumsum(durations)[:-1]]), durations)
