"""The C heap of a process the package owns (the console command, a batch worker).

glibc gives every large block (above its mmap threshold) its own mapping and
unmaps it when freed, so each of a big mesh's per-face temporaries arrives as
fresh pages that the kernel zeroes: on a 2.4M-face mesh a quarter of the wall
time was system time, most of it those page faults. :func:`keep_freed_memory`
makes malloc serve large blocks from its heap and keep what is freed for the
next one (2.4M faces: 22.7 -> 19.5 s, peak memory +3 %;
``python benchmarks/scaling.py``). It changes the whole process's allocator,
so only the package's own processes call it, never a library call.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_MAX = -4
#: Free memory at the top of the heap above this goes back to the kernel (2 GiB - 1,
#: the largest value mallopt takes).
_TRIM_BYTES = 2**31 - 1


def keep_freed_memory() -> bool:
    """Have glibc's malloc reuse freed large blocks instead of unmapping them.

    Does nothing off glibc, or when ``MESHLAB_SPECTRAL_MALLOC=system`` is set.

    Returns
    -------
    bool, whether the allocator was changed.
    """
    if not sys.platform.startswith("linux") or os.environ.get("MESHLAB_SPECTRAL_MALLOC") == "system":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES))
