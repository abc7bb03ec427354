"""The numerical core: triangle arrays in, face labels out (numpy and scipy only).

Stages in the order data flows: :mod:`.shape_index` (principal curvatures ->
shape index, curvedness, flatness), :mod:`.dual_graph` (face adjacency and links),
:mod:`.weights` (similarity weights), :mod:`.spectral` (the generalised eigenproblem
``L u = lambda D u``), :mod:`.cheeger` (the normalized Cheeger sweep),
:mod:`.bisection` (the best 2-way cut of a part), :mod:`.hierarchy` (the tree of
cuts as data), :mod:`.recursive` (recursive 2-way cuts), helped by
:mod:`.coarsen`, :mod:`.consensus` (the medoid of several coarsenings) and
:mod:`.refine`; the fixed-scale signals are :mod:`.surface_scale` (curvature) on
:mod:`.heat` (diffusion for a fixed time), and :func:`.weights.thickness_factor`; :mod:`.segmentation` chains them
(:func:`segment`), :mod:`.presets` names the parameter sets,
:mod:`.mesh_checks` validates arrays (analytic test meshes are in
:mod:`meshlab_spectral.testing`). Modules here may import numpy, scipy, the
standard library, each other and :mod:`meshlab_spectral.errors`; never pymeshlab
or another room of the package (a test enforces it).
"""
