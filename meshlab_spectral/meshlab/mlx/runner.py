"""Running a checked script: native filters through pymeshlab's own script machinery one at a time, the package's filters through :func:`~meshlab_spectral.meshlab.filter.apply`."""

from __future__ import annotations

import logging
import os
import re
import tempfile
from typing import TYPE_CHECKING

from ...errors import ParameterError, ScriptError
from ...core.presets import OPTION_DOCS

if TYPE_CHECKING:
    import pymeshlab

    from ..._types import PathLike, Progress


from .checks import WriteRules, _value, load_script
from .names import _quiet_stdout
from .patterns import fill_pattern
from .script import FilterScript, PACKAGE_FILTERS, SEGMENT_FILTER


def run_script(script: FilterScript, ms: pymeshlab.MeshSet, base_dir: PathLike | None = None,
               progress: Progress | None = None, overwrite: bool | None = None,
               threads: int | None = 1, hard_signals: bool = False) -> list:
    """Execute a validated script on ``ms``.

    Parameters
    ----------
    script : FilterScript (from :func:`load_script`) or a path.
    ms : pymeshlab.MeshSet, must hold at least one mesh.
    base_dir : str, folder for relative output names and the only place the
        script may write (default: the script's ``base_dir``).
    progress : callable(done, total), optional.
    overwrite : bool, let save steps replace files (default: as validated).
    threads : int or None, BLAS threads during segmentation steps.
    hard_signals : bool, let SIGTERM and SIGINT end the process at once while a native
        filter runs (pymeshlab does not return to Python until the filter is done, so a
        Python handler would wait for it: a 2e9-step smoothing ignored SIGTERM). For
        command lines; the caller's handlers are restored after each filter.

    Returns
    -------
    list of what each step returned (ApplyResult for segmentations, paths for saves).

    Raises
    ------
    ScriptError naming the line of a filter that failed while running;
    MeshError when the mesh cannot be segmented (the script itself is fine).
    """
    from ...errors import MeshError
    from .. import fileio
    from ..filter import apply
    from ..io import save_meshset

    if not isinstance(script, FilterScript):
        script = load_script(script, base_dir, bool(overwrite))
    base_dir = os.path.abspath(base_dir or script.base_dir)
    overwrite = script.overwrite if overwrite is None else overwrite
    if base_dir != script.base_dir or overwrite != script.overwrite:
        script = load_script(script.path, base_dir, overwrite)  # the write rules of this run
    if ms.mesh_number() == 0:
        raise ScriptError(f"{script.path}: the MeshSet is empty; load a mesh before running a "
                          "script (pymeshlab's apply_filter_script would crash)")
    rules = WriteRules(base_dir, overwrite)
    outputs: list = []
    last = None
    for i, step in enumerate(script.steps):
        where = f"{script.path} line {step.line}: filter {step.name!r}"
        try:
            if step.native is not None:
                with _default_signals(hard_signals):
                    _run_native(ms, step)
                outputs.append(None)
            elif step.name == SEGMENT_FILTER:
                last = apply(ms, **_segment_arguments(step), threads=threads)
                outputs.append(last)
            elif step.name == "Save Segmentation Labels":
                if last is None:
                    raise ScriptError("no segmentation before it in the script")
                out = rules.check(step.params["FileName"]["value"], f"line {step.line}")
                fileio.write_seg(last.segmentation.labels, out, overwrite=overwrite)
                outputs.append(out)
            elif step.name == "Save Current Mesh":
                out = rules.check(step.params["FileName"]["value"], f"line {step.line}")
                save_meshset(ms, out, overwrite=overwrite)
                outputs.append(out)
            elif step.name == "Save Segment Layers":
                if last is None or not last.layer_ids:
                    raise ScriptError("needs a segmentation with SplitLayers=true before it")
                pattern = step.params.get("Pattern", {}).get("value", "{stem}_part{i}.ply")
                current = ms.current_mesh_id()
                stem = os.path.splitext(ms.current_mesh().label() or "mesh")[0]
                names = [rules.check(fill_pattern(pattern, k, stem), f"line {step.line}")
                         for k in range(len(last.layer_ids))]
                # Every layer goes into the folder checked above, even if that folder's path is
                # replaced (by a link elsewhere) while the layers are written: each is written
                # relative to one handle of the folder, opened once.
                with _folder_handle(os.path.dirname(names[0])) as folder:
                    try:
                        for layer, out in zip(last.layer_ids, names):
                            ms.set_current_mesh(layer)
                            save_meshset(ms, os.path.join(folder, os.path.basename(out)),
                                         overwrite=overwrite)
                    finally:
                        ms.set_current_mesh(current)
                outputs.append(names)
        except ScriptError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except FileExistsError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except MeshError as exc:
            raise MeshError(f"{where}: {exc}") from None
        except ParameterError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except Exception as exc:  # pymeshlab's exceptions do not share a base class
            msg = str(exc).strip().replace("\n", " ")
            raise ScriptError(f"{where} failed: {msg}") from None
        if progress is not None:
            progress(i + 1, len(script.steps))
    return outputs


class _folder_handle:
    """A path that names one folder for as long as the block runs, whatever its name comes to.

    On Linux, ``/proc/self/fd/N`` of a descriptor of the folder: paths below it resolve through
    the descriptor, not through the folder's name. Elsewhere the folder's own path (checked
    once, so a swap during the block is not caught there).
    """

    def __init__(self, folder):
        self.folder = folder
        self.fd = None

    def __enter__(self):
        self.fd = os.open(self.folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        anchor = f"/proc/self/fd/{self.fd}"
        try:
            same = os.path.samefile(anchor, self.folder)
        except OSError:
            same = False
        return anchor if same else self.folder

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)
        return False


class _default_signals:
    """SIGTERM and SIGINT at their default action (end the process) for a block, when
    ``enabled`` and in the main thread; the previous handlers come back after it."""

    SIGNALS = ("SIGTERM", "SIGINT")

    def __init__(self, enabled):
        import threading

        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.saved = {}

    def __enter__(self):
        import signal

        if self.enabled:
            for name in self.SIGNALS:
                num = getattr(signal, name)
                self.saved[num] = signal.signal(num, signal.SIG_DFL)
        return self

    def __exit__(self, *exc):
        import signal

        for num, handler in self.saved.items():
            signal.signal(num, handler)
        return False


def _run_native(ms, step):
    """One native filter through pymeshlab's own script machinery (MeshLab's XML syntax)."""
    fd, tmp = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        with open(tmp, "w") as fh:
            fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n" + step.xml + "\n</FilterScript>\n")
        with _quiet_stdout() as printed:  # pymeshlab prints each filter it reads
            ms.clear_filter_script()
            ms.load_filter_script(tmp)
            ms.apply_filter_script()
        chatter = re.compile(r"^(FilterScript|Reading filter with name .*)$")
        for line in printed.text.splitlines():
            if line.strip() and not chatter.match(line.strip()):
                logging.getLogger("meshlab_spectral").info("pymeshlab: %s", line.strip())
        ignored = re.findall(r"parameter (\S+) not required by filter", printed.text)
        if ignored:
            # pymeshlab ran the filter without these values (a name in another case than
            # MeshLab's, say): the result is not what the script asked for.
            raise ScriptError(f"pymeshlab ignored parameter(s) {', '.join(ignored)}: the "
                              "filter ran with its defaults for them; write each name exactly "
                              "as MeshLab does (case matters, e.g. stepSmoothNum)")
    finally:
        os.remove(tmp)


def _segment_arguments(step):
    """Keyword arguments of :func:`~.filter.apply` for a segmentation step."""
    from ..curvature import resolve_curvature_method

    spec = PACKAGE_FILTERS[SEGMENT_FILTER]
    p = {k: _value(a, spec[k][0]) for k, a in step.params.items()}
    kw = {k: p.pop(k) for k in list(p) if k in OPTION_DOCS}
    if p.get("Preset"):
        kw["preset"] = p["Preset"]
    if p.get("CurvatureMethod"):
        kw["curvature_method"] = resolve_curvature_method(p["CurvatureMethod"])
    return dict(n_segments=p.get("Segments", 0) or None, attribute=p.get("Attribute", "segment"),
                split_layers=p.get("SplitLayers", False), color=p.get("Color", True),
                quality=p.get("Quality", True), repair=p.get("Repair", True),
                seed=p.get("Seed", 0), **kw)
