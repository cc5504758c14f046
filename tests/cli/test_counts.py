"""The COUNTS option type of `gcomreg simulate` (1e6, 1M, 0.5M, 100k)."""

import click
import pytest

from gcomreg.cli.options import Counts


@pytest.mark.parametrize(("text", "value"), [("1e6", 1e6), ("1M", 1e6), ("0.5M", 5e5), ("100k", 1e5), (250, 250.0)])
def test_counts_values(text, value):
    assert Counts().convert(text, None, None) == value


@pytest.mark.parametrize("text", ["0", "-1M", "M", "1Q", "abc"])
def test_counts_refused(text):
    with pytest.raises(click.BadParameter):
        Counts().convert(text, None, None)


def test_seed_text_is_hashed_reproducibly():
    from gcomreg.cli.options import Seed

    s = Seed()
    assert s.convert("17", None, None) == 17 and s.convert(5, None, None) == 5
    a, b = s.convert("2006-1M-config1", None, None), s.convert("2006-1M-config2", None, None)
    assert a != b and a == s.convert("2006-1M-config1", None, None)
    with pytest.raises(click.BadParameter):
        s.convert(-3, None, None)
