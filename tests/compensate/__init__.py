"""Stage 4: summation, and the comparisons of compensated images."""
