"""The process around a command: logging, signals (Ctrl-C, SIGTERM, a watchdog for ``--timeout``), errors mapped to exit codes, and the console entry point."""

from __future__ import annotations

import errno
import logging
import os
import signal
import sys

from ..errors import InputNotFoundError, MeshError, ParameterError, ScriptError
from .arguments import EXIT_EXISTS, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_MESH, EXIT_SCRIPT, EXIT_USAGE, _build_parser, _parse_with_suggestions, log
from .commands import COMMANDS


def _configure_logging(verbose, quiet):
    """Add a stderr handler for -v; returns (handler, the logger's level before) or None."""
    if quiet or not verbose:
        return None
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("meshlab-spectral: %(message)s"))
    log.addHandler(handler)
    before = log.level
    log.setLevel(logging.INFO if verbose == 1 else logging.DEBUG)
    return handler, before


#: Set when a signal has begun unwinding the command (reset by each command).
_signalled = False


def _terminate(signum, frame):
    # SIGTERM unwinds like Ctrl-C, so atomic writes remove their temporary files. Further
    # signals are ignored from here on: a second one during that clean-up (a repeated
    # Ctrl-C) ended in a bare KeyboardInterrupt and could leave a temporary file.
    # (A no-op handler, not SIG_IGN: a signal already on its way to a handler set to
    # SIG_IGN surfaces as "OSError: Signal 15 ignored due to race condition".)
    global _signalled
    _signalled = True
    for num in (signal.SIGTERM, signal.SIGINT):
        signal.signal(num, _ignore)
    raise KeyboardInterrupt


def _ignore(signum, frame):
    pass


#: OSError numbers that describe the machine (reported as such, exit 1), not a bug.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO}


#: True when this process is the command (``entry``): nothing runs after the command, so
#: the signal handlers it set are not handed back (a third Ctrl-C would then kill the
#: process on its way out with a bare KeyboardInterrupt).
_CONSOLE = False


def entry():
    """The console script: ``sys.exit(main())``, the process being the command."""
    global _CONSOLE
    _CONSOLE = True
    from ..isolation.heap import keep_freed_memory

    keep_freed_memory()  # this process is the command's own
    code = main()
    # The interpreter's shutdown puts the default handlers back: a signal arriving then (the
    # second of two quick ones, delivered to any thread) killed the process by SIGINT after
    # it had said "interrupted". Nothing is left to do: leave without that shutdown.
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    logging.shutdown()
    os._exit(code)


def main(argv=None):
    """The ``meshlab-spectral`` command; returns its exit code."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # one that came outside the command's own handling
        try:
            print("meshlab-spectral: interrupted", file=sys.stderr)
        except KeyboardInterrupt:
            pass
        return EXIT_INTERRUPTED


def _main(argv):
    global _signalled
    _signalled = False
    parser, sub = _build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parse_with_suggestions(parser, sub, argv)
    args.argv = argv
    handler = _configure_logging(args.verbose, args.quiet)
    previous = {num: signal.signal(num, _terminate) for num in (signal.SIGTERM, signal.SIGINT)} \
        if threading_is_main() else {}
    try:
        return COMMANDS[args.command](args)
    except FileExistsError as exc:
        print(f"meshlab-spectral: error: {exc}", file=sys.stderr)
        return EXIT_EXISTS
    except InputNotFoundError as exc:
        print(f"meshlab-spectral: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MeshError as exc:
        print(f"meshlab-spectral: bad input: {exc}", file=sys.stderr)
        return EXIT_MESH
    except ScriptError as exc:
        print(f"meshlab-spectral: invalid script: {exc}", file=sys.stderr)
        return EXIT_SCRIPT
    except (ParameterError, FileNotFoundError, NotADirectoryError, PermissionError) as exc:
        print(f"meshlab-spectral: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("meshlab-spectral: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print(f"meshlab-spectral: error: out of memory running {args.command} (no output was "
              "replaced); a machine with more memory, or a smaller mesh, is needed",
              file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:
        if _signalled:
            # The interrupt, seen through what it cut short: a signal during the import of
            # a compiled module surfaces as "ImportError: initialization failed".
            print("meshlab-spectral: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        if isinstance(exc, OSError) and exc.errno in _ENVIRONMENT_ERRNOS:
            # The machine, not the input or a bug: a full disk, a read-only file system.
            where = f": {exc.filename}" if exc.filename else ""
            print(f"meshlab-spectral: error: {exc.strerror}{where} (no output was replaced)",
                  file=sys.stderr)
            return EXIT_FAILED
        # A bug, not a usage error: say so.
        if args.verbose:
            import traceback

            traceback.print_exc()
        print(f"meshlab-spectral: internal error: {type(exc).__name__}: {exc} (a bug; please "
              "report it with the command; -v shows the traceback)", file=sys.stderr)
        return EXIT_FAILED
    finally:
        for num, handler_before in previous.items():
            if not _CONSOLE:  # a caller's process goes on: its handlers come back
                signal.signal(num, handler_before)
        if handler is not None:  # the caller's logging as it was (main may run in-process)
            log.removeHandler(handler[0])
            log.setLevel(handler[1])


def threading_is_main():
    import threading

    return threading.current_thread() is threading.main_thread()
