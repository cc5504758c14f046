"""Stage 2: OSEM and the motion-modelled system."""
