"""The SPECT system model both the simulator and the reconstruction use (below both stages, so
that neither imports the other): the rotating-grid projector with attenuation and depth-dependent
collimator blur and its exact adjoint (:mod:`gcomreg.system.projector`), its sparse products
(:mod:`gcomreg.system.sparse_products`) and the cache of its system matrices
(:mod:`gcomreg.system.cache`).
"""
