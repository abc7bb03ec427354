"""Running many meshes: :mod:`.pool` (a crash-tolerant process pool with time and
memory limits) and :mod:`.batch` (resumable batch segmentation of folders,
locally or on a Dask cluster). Modules here may import the core, the host
layer (:mod:`meshlab_spectral.meshlab`) and the standard library; nothing
imports them except the CLI and the evaluation runner.
"""
