"""The SPECT system model: projector, sparse products, the system-matrix cache."""
