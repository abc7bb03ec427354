"""``python -m meshlab_spectral`` = the ``meshlab-spectral`` command."""

import sys

from .cli import main

sys.exit(main())
