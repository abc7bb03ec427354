"""The MeshLab host layer: the only code that talks to pymeshlab.

:mod:`.io` loads and saves meshes with the checks pymeshlab does not make,
:mod:`.curvature` runs pymeshlab's curvature filters on a private copy,
:mod:`.filter` segments the current mesh of a ``MeshSet`` and writes the
result back (face quality, colour, custom attributes, layers), :mod:`.mlx`
validates and runs MLX filter scripts, and :mod:`.fileio` holds file formats
and atomic writes. Modules here may import pymeshlab, :mod:`meshlab_spectral.core`
and :mod:`meshlab_spectral.errors`; pymeshlab itself is imported only inside
the functions that need it, so importing this package stays cheap.
"""
