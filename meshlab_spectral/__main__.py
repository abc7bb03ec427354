"""``python -m meshlab_spectral`` = the ``meshlab-spectral`` command."""

from .cli import entry

entry()
