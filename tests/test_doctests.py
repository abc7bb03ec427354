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


#: The top-level calls whose docstrings must pass numpydoc's validation.
VALIDATED = ["meshlab_spectral.core.segmentation.segment",
             "meshlab_spectral.core.segmentation.Segmentation.labels_at",
             "meshlab_spectral.meshlab.filter.segment_meshset",
             "meshlab_spectral.meshlab.filter.apply"]


@pytest.mark.parametrize("name", VALIDATED)
def test_the_top_level_docstrings_are_numpydoc_valid(name):
    validate = pytest.importorskip("numpydoc.validate")
    errors = validate.validate(name)["errors"]
    assert errors == [], errors
