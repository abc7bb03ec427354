"""Evaluation: :mod:`.metrics` (the Princeton Segmentation Benchmark's metrics and
3D-NPRI, numpy/scipy only) and :mod:`.benchmark` (the benchmark runner, which
also loads meshes through the host layer and uses the process pool). The
metrics are re-exported here, so ``from meshlab_spectral.evaluation import
rand_index_error`` works as before.
"""

from .metrics import *  # noqa: F401,F403
from .metrics import __all__  # noqa: F401
