"""Settings shared by the fuzz tests: a fixed number of derandomised examples (the same inputs in
every run, in CI too), no deadline and no example database."""

from __future__ import annotations

from collections.abc import Sequence

from hypothesis import HealthCheck, settings


def fuzz_settings(
    n: int, *, suppress: Sequence[HealthCheck] = (HealthCheck.too_slow, HealthCheck.data_too_large)
) -> settings:
    """``n`` derandomised examples; the health checks in ``suppress`` are off."""
    return settings(
        max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=list(suppress)
    )
