"""Exceptions raised by meshlab-spectral.

Every problem with the input is reported as a :class:`MeshError` (a
``ValueError``) whose message names the mesh (file or "input"), the counts
involved and what is wrong, so callers never see a traceback from deep
inside scipy or pymeshlab.
"""


class MeshError(ValueError):
    """The input mesh cannot be segmented as given (bad geometry or topology)."""


class InputNotFoundError(MeshError):
    """The input mesh file does not exist or is a folder (the CLI's usage error, exit 2)."""


class ParameterError(ValueError):
    """A segmentation parameter is out of range or unknown."""


class ScriptError(ValueError):
    """An MLX filter script is invalid; the message names the line."""
