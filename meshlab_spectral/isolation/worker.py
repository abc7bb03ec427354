"""The worker process of :mod:`.pool` (started with the parent's ``sys.path``, then :func:`main`).

A plain interpreter (not a multiprocessing child, so the parent's
``__main__`` is never re-executed) that reads ``(key, func, args, kwargs)``
messages from file descriptor RFD and sends ``(key, ok, value, error,
seconds)`` back on WFD. Its first message is the parent's ``sys.path`` and
the memory limit. Errors are sent as plain strings: an exception object of
pymeshlab's own types can abort the process that unpickles it.
"""

from __future__ import annotations

import os
import pickle
import sys
import time
import traceback
from multiprocessing.connection import Connection


def _describe(exc):
    detail = f"{type(exc).__name__}: {exc}"
    if not str(type(exc).__module__).startswith("meshlab_spectral"):
        detail += "\n" + traceback.format_exc(limit=3)
    return detail


def serve(conn_in, conn_out):
    """Run tasks until the parent sends None or goes away."""
    try:
        path, memory_limit_mb = conn_in.recv()
    except (EOFError, OSError):
        return
    sys.path[:] = path
    if memory_limit_mb:
        import resource

        limit = int(memory_limit_mb * 1024 * 1024)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    while True:
        try:
            msg = conn_in.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        key, func, args, kwargs = msg
        t = time.perf_counter()
        reply: tuple
        try:
            reply = (key, True, func(*args, **kwargs), None, time.perf_counter() - t)
        except MemoryError:
            reply = (key, False, None, f"out of memory (limit {memory_limit_mb} MiB)",
                     time.perf_counter() - t)
        except Exception as exc:  # reported, never raised: one bad mesh must not stop the rest
            reply = (key, False, None, _describe(exc), time.perf_counter() - t)
        try:
            try:
                conn_out.send(reply)
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                conn_out.send((key, False, None, f"result cannot be sent back: {exc}", reply[4]))
        except (BrokenPipeError, EOFError, OSError):
            return  # the parent is gone: nobody to report to


def main(argv=None):
    from .heap import keep_freed_memory

    keep_freed_memory()  # a worker process is the pool's own
    argv = sys.argv[1:] if argv is None else argv
    conn_in = Connection(int(argv[0]), writable=False)
    conn_out = Connection(int(argv[1]), readable=False)
    try:
        serve(conn_in, conn_out)
    except KeyboardInterrupt:
        pass
    conn_out.close()
    # Every result is sent and nothing else is owed: skip the interpreter's teardown
    # (unloading pymeshlab's plugins took a tenth of a second the parent waited for).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
