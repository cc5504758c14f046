"""Stage 1: phantoms, acquisitions, the ray tracer, the front doors."""
