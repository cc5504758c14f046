"""The COUNTS option type of `gcomreg simulate` (1e6, 1M, 0.5M, 100k)."""

import click
import pytest

from gcomreg.cli.simulate import Counts


@pytest.mark.parametrize(("text", "value"), [("1e6", 1e6), ("1M", 1e6), ("0.5M", 5e5), ("100k", 1e5), (250, 250.0)])
def test_counts_values(text, value):
    assert Counts().convert(text, None, None) == value


@pytest.mark.parametrize("text", ["0", "-1M", "M", "1Q", "abc"])
def test_counts_refused(text):
    with pytest.raises(click.BadParameter):
        Counts().convert(text, None, None)
