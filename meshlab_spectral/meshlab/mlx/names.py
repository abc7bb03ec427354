"""pymeshlab's names of MeshLab's filters: the GUI name a script uses, the Python function it runs, and probes of the installed pymeshlab (each in a child process)."""

from __future__ import annotations

import difflib
import functools
import keyword
import os
import re
import tempfile


def _python_name(gui_name):
    """MeshLab GUI filter name -> pymeshlab's old-style function name (its own rule:
    lower case, space / slash / dash -> ``_``, ``().,'":+`` dropped, a Python
    keyword gets a trailing ``_``)."""
    name = re.sub(r"[ /-]", "_", gui_name.lower())
    name = re.sub(r"[().,'\":+]+", "", name)
    return name + "_" if keyword.iskeyword(name) else name


_NATIVE: dict = {}


def _native_tables():
    """(old->new name map, set of pymeshlab filter names, introspection MeshSet)."""
    if not _NATIVE:
        import pymeshlab

        keys_path = os.path.join(os.path.dirname(pymeshlab.__file__), "keys.txt")
        mapping = {}
        if os.path.exists(keys_path):
            with open(keys_path) as fh:
                for line in fh:
                    parts = line.split()
                    if len(parts) == 2:
                        mapping[parts[0]] = parts[1]
        probe = pymeshlab.MeshSet()
        probe.create_tetrahedron()
        _NATIVE.update(mapping=mapping, names=set(pymeshlab.filter_list()), probe=probe,
                       params={})
    return _NATIVE


def _native_defaults(name):
    """pymeshlab's parameter names and default values of a native filter ({} if unknown)."""
    t = _native_tables()
    if name not in t["params"]:
        try:
            with _quiet_stdout():  # some filters print while listing their parameters
                t["params"][name] = dict(t["probe"].filter_parameter_values(name))
        except Exception:  # some filters need several meshes or rasters to list parameters
            t["params"][name] = None
    return t["params"][name] or {}


def _native_params(name):
    """Set of pymeshlab parameter names of a native filter, or None if it cannot be listed."""
    _native_defaults(name)
    params = _native_tables()["params"][name]
    return None if params is None else set(params)


def _resolve_native(gui_name):
    """(pymeshlab function name or None, whether pymeshlab must confirm the GUI name).

    pymeshlab finds a script's filters by their MeshLab GUI names; its table of
    old-style names (``keys.txt``) maps most of them to today's function names.
    MeshLab renamed a few GUI names after that table was written (a typo fixed:
    "Re-Orient all faces coherently", old name ``..._coherentely``), and newer
    filters are not in it: those are matched to the closest old name for
    parameter checking, and confirmed by :func:`_pymeshlab_knows`.
    """
    t = _native_tables()
    old = _python_name(gui_name)
    new = t["mapping"].get(old, old)
    if new in t["names"]:
        return new, False
    close = difflib.get_close_matches(old, list(t["mapping"]), n=1, cutoff=0.93)
    if close and t["mapping"][close[0]] in t["names"]:
        return t["mapping"][close[0]], True
    return None, True


_PROBE = r"""
import os, sys, tempfile
from xml.sax.saxutils import quoteattr
import pymeshlab
ms = pymeshlab.MeshSet()
ms.create_tetrahedron()
fd, path = tempfile.mkstemp(suffix=".mlx")
with os.fdopen(fd, "w", encoding="utf-8") as fh:
    fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name=" + quoteattr(sys.argv[1])
             + "/>\n</FilterScript>\n")
ms.load_filter_script(path)
os.remove(path)
try:
    ms.apply_filter_script()
except Exception as exc:
    if "Something really bad happened" in str(exc):
        sys.exit(17)
"""


#: Run in a child: each named pymeshlab filter once on a sphere, and print the MeshLab name
#: pymeshlab's own recording gives it (one JSON line per filter that ran).
_GUI_NAME_PROBE = r"""
import json, os, re, sys, tempfile
import pymeshlab
with tempfile.TemporaryDirectory() as work:
    os.chdir(work)  # a filter that writes files writes them here, and they go with it
    for name in sys.argv[1:]:
        ms = pymeshlab.MeshSet()
        ms.create_sphere(subdiv=2)
        try:
            ms.apply_filter(name)
            ms.save_filter_script("rec.mlx")
        except Exception:
            continue
        found = re.findall(r'<filter name="([^"]+)"', open("rec.mlx", encoding="utf-8").read())
        if len(found) >= 2:
            print(json.dumps([name, found[-1]]), flush=True)
    os.chdir(os.path.dirname(work))
"""


def _gui_names(python_names, timeout=30.0):
    """{pymeshlab function name: MeshLab's name of the filter} for those that run on a sphere
    with their defaults (asked in a child process; the others are left out)."""
    import json
    import subprocess
    import sys

    if not python_names:
        return {}
    try:
        out = subprocess.run([sys.executable, "-c", _GUI_NAME_PROBE, *python_names],
                             capture_output=True, text=True, timeout=timeout,
                             stdin=subprocess.DEVNULL).stdout
    except subprocess.TimeoutExpired as exc:  # keep what was found before the slow one
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    names = {}
    for line in out.splitlines():
        try:
            py, gui = json.loads(line)
        except ValueError:
            continue
        names[py] = gui
    return names


def _python_function_name(name):
    """The pymeshlab function ``name`` is, if it is one's Python name (today's or the old
    one), else None: a script must name a filter as MeshLab does."""
    t = _native_tables()
    if not re.fullmatch(r"[a-z0-9_]+", name):
        return None
    new = t["mapping"].get(name, name)
    return new if new in t["names"] else None


@functools.lru_cache(maxsize=None)
def _pymeshlab_knows(gui_name, timeout=30.0):
    """Whether pymeshlab's script runner finds a filter of this GUI name.

    Asked once per name and process (a property of the installed pymeshlab): a
    script using the same filter twice, or loaded again, costs no second probe.

    Asked in a fresh interpreter: the filter is run once with its defaults on
    a tetrahedron there (an unknown name fails before anything runs, with
    pymeshlab's "Something really bad happened"). A filter that errors on the
    tetrahedron, is slow or aborts that process was found, so it counts as known.
    """
    import subprocess
    import sys

    try:
        res = subprocess.run([sys.executable, "-c", _PROBE, gui_name], capture_output=True,
                             timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return True
    return res.returncode != 17


def _flush_c_stdout():
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not on Linux/macOS)
        pass


class _quiet_stdout:
    """Keep C-level stdout and stderr (file descriptors 1 and 2) of a block off the
    terminal; what was printed is ``.text`` afterwards (pymeshlab writes its chatter and
    its warnings there)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = [os.dup(1), os.dup(2)]
        self.sink = tempfile.TemporaryFile()
        os.dup2(self.sink.fileno(), 1)
        os.dup2(self.sink.fileno(), 2)
        self.text = ""
        return self

    def __exit__(self, *exc):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        _flush_c_stdout()  # what the buffers hold belongs to the block
        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)
        self.sink.seek(0)
        self.text = self.sink.read(1 << 20).decode("utf-8", "replace")
        self.sink.close()
        return False
