"""The package's own processes reuse freed heap memory (a big mesh's temporaries)."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc only")

PROBE = """
import resource, sys
import numpy as np
from meshlab_spectral.isolation.heap import keep_freed_memory
changed = keep_freed_memory() if sys.argv[1] == "keep" else False
np.ones(40 << 20, np.uint8)  # the first block faults in either case
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    np.ones(40 << 20, np.uint8)  # 40 MiB: above the 32 MiB cap of glibc's mmap threshold
print(changed, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode, **env):
    # Without numpy's huge-page advice a fresh 40 MiB mapping faults in page by page; with
    # it (or with transparent huge pages always on) in 2 MiB pages, and how many of those
    # the kernel has depends on its memory at the time: so the checks below are ratios
    # and "at least one fault per fresh mapping", never absolute counts.
    env = {**os.environ, "NUMPY_MADVISE_HUGEPAGE": "0", **env}
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True,
                         env=env, check=True).stdout.split()
    return out[0] == "True", int(out[1])


def test_freed_blocks_are_reused_instead_of_faulted_in_again():
    changed, kept = _faults("keep")
    _, system = _faults("system")
    assert changed
    # Oracle: 20 fresh 40 MiB mappings fault their pages in again each time; reused heap
    # blocks do not.
    assert system >= 20 and kept <= system / 10


def test_the_allocator_is_left_alone_when_asked():
    changed, faults = _faults("keep", MESHLAB_SPECTRAL_MALLOC="system")
    _, kept = _faults("keep")
    assert not changed and faults >= 20 and kept <= faults / 10


def _fault_count():
    """Page faults of 20 allocations of 40 MiB, in whatever process runs it."""
    import resource

    import numpy as np

    np.ones(40 << 20, np.uint8)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        np.ones(40 << 20, np.uint8)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def _calls(func, name):
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    return any(isinstance(n, ast.Call) and getattr(n.func, "id", None) == name
               for n in ast.walk(tree))


def test_only_the_packages_own_processes_change_the_allocator():
    # A batch worker reuses freed blocks (measured inside it); the console entry point
    # calls it; cli.main, which Python callers use in their own process, does not.
    import meshlab_spectral.cli.process as process
    from meshlab_spectral.isolation.pool import run_tasks

    (result,) = run_tasks(_fault_count, [("probe", (), {})], jobs=1)
    _, system = _faults("system")
    assert result.ok and result.value <= system / 10, (result, system)
    assert _calls(process.entry, "keep_freed_memory")
    assert not _calls(process.main, "keep_freed_memory")
    assert not _calls(process._main, "keep_freed_memory")
