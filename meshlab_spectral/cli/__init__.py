"""Command line: ``meshlab-spectral {segment,info,run,render,view,batch,benchmark}``.

Exit codes (stable, for shell scripts):

- 0: success
- 1: some work failed (a batch or benchmark with failed meshes), or an
  internal error (a bug: the message says so; ``-v`` shows the traceback)
- 2: usage error (bad option or value, unusable output path)
- 3: bad input mesh (unreadable, no faces, ...)
- 4: invalid MLX filter script (nothing was run or written)
- 5: refusing to overwrite an existing output (use --overwrite)
- 130: interrupted (Ctrl-C or SIGTERM); no half-written output is left

Every output path is checked before any computation: distinct from the
other outputs and from the input, not a folder, in a writable place, a
format pymeshlab can write, and absent unless ``--overwrite``.

Layout: :mod:`.arguments` (exit codes, argument types, the parser), :mod:`.outputs`
(output checks, progress, summaries), :mod:`.limits` (``--timeout``),
:mod:`.commands` (one function per command), :mod:`.process` (logging, signals,
exit codes, the console entry). Each imports only the ones before it.
"""

from .arguments import (EXIT_EXISTS, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_MESH, EXIT_OK,
                        EXIT_SCRIPT, EXIT_USAGE, _build_parser, _option_arg, add_segment_options)
from .commands import COMMANDS
from .process import entry, main

__all__ = ["main", "entry", "COMMANDS", "add_segment_options", "EXIT_OK", "EXIT_FAILED",
           "EXIT_USAGE", "EXIT_MESH", "EXIT_SCRIPT", "EXIT_EXISTS", "EXIT_INTERRUPTED",
           "_build_parser", "_option_arg"]
