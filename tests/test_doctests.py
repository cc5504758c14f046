"""The examples in the docstrings of the modules that own one idea each run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["gcomreg.motion", "gcomreg.volume", "gcomreg.geometry", "gcomreg.io.lps"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
