"""The fuzz tests' common decorator: a fixed number of derandomised examples (the same inputs in
every run, in CI too), no deadline, no example database, and the ``slow`` mark (``make test`` runs
them, ``make test-fast`` does not); and their files' last test, which prints the counts."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import TypeVar

import pytest
from hypothesis import HealthCheck, settings

F = TypeVar("F", bound=Callable[..., object])


def fuzz_test(
    n: int, *, suppress: Sequence[HealthCheck] = (HealthCheck.too_slow, HealthCheck.data_too_large)
) -> Callable[[F], F]:
    """Mark a Hypothesis test slow and give it ``n`` derandomised examples; the health checks in
    ``suppress`` are off. Put it above ``@given``."""
    s = settings(max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=list(suppress))

    def decorate(test: F) -> F:
        return pytest.mark.slow(s(test))

    return decorate


def print_the_record(capsys: pytest.CaptureFixture[str], runs: Counter[str], what: str, lines: Iterable[str]) -> None:
    """A fuzz file's last test: skipped unless ``what`` (its fuzz tests) ran in this process and
    counted in ``runs``; prints ``lines`` for the record (``pytest -s``), each on a line of its own."""
    if not runs:
        pytest.skip(f"run together with {what} of this file")
    with capsys.disabled():
        for line in lines:
            print(f"\n{line}")
