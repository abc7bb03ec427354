"""Every option earns its place: one that no preset changes is documented with its reason."""

import os
import re

import numpy as np
import pytest

import meshlab_spectral as ms
from meshlab_spectral import ParameterError
from meshlab_spectral.core.presets import OPTION_DOCS, PRESETS, resolve_options
from meshlab_spectral.testing import synthetic

METHOD_DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "method.md")


def _documented_alike():
    text = open(METHOD_DOC, encoding="utf-8").read()
    section = text.split("### Options every preset sets alike", 1)[1].split("\n#", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    return {name for row in rows for name in re.findall(r"`(\w+)`", row.split("|")[1])}


def test_every_option_with_one_value_in_every_preset_has_its_reason_in_the_docs():
    same = {name for name in OPTION_DOCS
            if len({repr(values[name]) for values in PRESETS.values()}) == 1}
    documented = _documented_alike()
    assert same, "the presets should share some of the paper's values"
    assert same <= documented, f"undocumented same-valued options: {sorted(same - documented)}"
    # And the table lists no option that a preset does change (it would be stale).
    assert documented <= same, f"options the presets do vary: {sorted(documented - same)}"


@pytest.mark.parametrize("name", ["curvature_smoothing", "convexity", "components", "min_faces",
                                  "warm_start"])
def test_a_removed_option_is_refused_by_name(name):
    assert name not in OPTION_DOCS
    with pytest.raises(ParameterError, match=name):
        resolve_options("default", {name: 1})
    v, f = synthetic.uv_sphere(1.0, 6, 8)
    ones = np.ones(len(v))  # a unit sphere: k1 = k2 = 1
    with pytest.raises(ParameterError, match=name):
        ms.segment(v, f, ones, ones, n_segments=2, **{name: 1})
