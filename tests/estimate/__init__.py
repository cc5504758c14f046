"""Stage 3: GCOM, principal axes, refinement, frames, realign, motion from the projections."""
