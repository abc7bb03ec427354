"""The Examples sections of the top-level calls run as written (doctest)."""

import doctest
import importlib

import pytest

pytest.importorskip("pymeshlab")

#: Modules whose docstrings hold Examples of public calls.
MODULES = ["meshlab_spectral.core.segmentation", "meshlab_spectral.meshlab.filter"]


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
