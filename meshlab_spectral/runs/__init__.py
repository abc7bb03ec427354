"""Running many meshes: :mod:`.batch` (resumable batch segmentation of folders, locally
in the crash-tolerant pool of :mod:`meshlab_spectral.isolation` or on a Dask cluster).
Modules here may import the core, the host layer (:mod:`meshlab_spectral.meshlab`),
:mod:`meshlab_spectral.isolation` and the standard library; nothing imports them except
the CLI.
"""
