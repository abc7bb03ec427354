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
"""

from __future__ import annotations

import argparse
import errno
import json
import logging
import os
import shlex
import signal
import sys
import time

from . import __version__
from .core.presets import DEFAULT_PRESET, OPTION_DOCS, PRESETS
from .errors import InputNotFoundError, MeshError, ParameterError, ScriptError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_MESH, EXIT_SCRIPT, EXIT_EXISTS = 0, 1, 2, 3, 4, 5
EXIT_INTERRUPTED = 130

log = logging.getLogger("meshlab_spectral")


class Progress:
    """Progress on stderr, shown only once the work has taken more than ``delay`` seconds.

    ``total=None`` (the automatic mode, where the number of parts is not known
    in advance) shows a count instead of a bar.
    """

    def __init__(self, label, delay=1.0, stream=None, enabled=True):
        self.label = label
        self.delay = delay
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.enabled = enabled
        self.shown = False
        self._last = 0.0

    def __call__(self, done, total):
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay:
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        if not tty:
            # Logs get one line per 10 % (or per 15 s), not a carriage-return bar.
            step = max(1, (total or 10) // 10)
            if (total is None or done < total) and done % step and elapsed - self._last < 15:
                return
            self._last = elapsed
        self.shown = True
        if total is None:
            text = f"{self.label}: {done} parts so far {elapsed:5.1f}s"
        else:
            width = 30
            frac = min(max(done / max(total, 1), 0.0), 1.0)
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            rate = done / elapsed if elapsed > 0 else 0
            eta = (total - done) / rate if rate > 0 and done < total else 0
            text = (f"{self.label} [{bar}] {done}/{total} {elapsed:5.1f}s"
                    + (f" eta {eta:4.0f}s" if eta else ""))
        self.stream.write(("\r" if tty else "") + text + (" " if tty else "\n"))
        self.stream.flush()

    def close(self):
        if self.shown and getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\n")
            self.stream.flush()


def _segments_arg(text):
    if text == "auto":
        return None
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer or 'auto', got {text!r}")
    if k < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 or 'auto', got {k}")
    return k


def _positive_or_none(what):
    def parse(text):
        if text.lower() in ("none", "off"):
            return None
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a positive number of {what} or 'none', "
                                             f"got {text!r}")
        if not (x > 0 and x != float("inf")):
            # 0 is refused, not read as "no limit": a limit of 0 is what a user types by
            # mistake, and running without one is only ever asked for by name.
            raise argparse.ArgumentTypeError(f"must be a positive number of {what}, or 'none' "
                                             f"for no limit, got {text!r}")
        return x
    return parse


def _int_arg(low, high=None, high_text=None):
    """An argparse type: an integer in ``low..high`` (``high`` None: no upper bound)."""
    def parse(text):
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if n < low or (high is not None and n > high):
            bound = f"between {low} and {high_text or high}" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {n}")
        return n
    return parse


_jobs_arg = _int_arg(1)
_seed_arg = _int_arg(0, 2 ** 32 - 1, "2**32 - 1")


def _threads_arg(text):
    """Threads: at least 1 and at most the machine's cores (more only oversubscribes)."""
    n = _jobs_arg(text)
    cores = os.cpu_count() or 1
    if n > cores:
        raise argparse.ArgumentTypeError(f"must be at most the number of cores ({cores}), "
                                         f"got {n}")
    return n


def _levels_arg(text):
    """``all``, ``A..B`` or ``A,B,C``: which levels of the hierarchy to write."""
    text = text.strip()
    if text == "all":
        return ("all",)
    try:
        if ".." in text:
            lo, hi = (int(x) for x in text.split("..", 1))
            if not 1 <= lo <= hi:
                raise ValueError
            return ("range", lo, hi)
        ks = sorted({int(x) for x in text.split(",")})
        if not ks or ks[0] < 1:
            raise ValueError
        return ("list",) + tuple(ks)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 'all', 'A..B' or 'A,B,...' with counts >= 1, "
                                         f"got {text!r}") from None


def _resolve_levels(spec, n_levels):
    """(the levels of ``spec`` the hierarchy has, a note on those it does not, or '')."""
    if spec[0] == "all":
        return list(range(1, n_levels + 1)), ""
    if spec[0] == "range":
        asked = list(range(spec[1], spec[2] + 1))
    else:
        asked = list(spec[1:])
    beyond = [k for k in asked if k > n_levels]
    note = ""
    if beyond:
        what = f"{beyond[0]}..{beyond[-1]}" if spec[0] == "range" else \
            ", ".join(map(str, beyond))
        note = (f"--levels {what}: the hierarchy has levels 1..{n_levels} only (parts too small "
                "or too flat to cut further), so these were not written")
    return [k for k in asked if k <= n_levels], note


def _pattern_arg(text):
    from .meshlab.mlx import check_pattern

    try:
        base = os.path.basename(text)
        check_pattern(base)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _option_arg(text):
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"needs NAME=VALUE, got {text!r}")
    name, value = text.split("=", 1)
    try:
        value = json.loads(value)
    except json.JSONDecodeError:
        pass
    if isinstance(value, list):
        value = tuple(value)
    return name.strip(), value


def _curvature_arg(text):
    from .meshlab.curvature_methods import resolve_curvature_method

    try:
        return resolve_curvature_method(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help with defaults shown and descriptions kept as written."""

    def _get_help_string(self, action):
        # Not "(default: None)" / "(default: False)", nor a second default where
        # the help already says what happens without the option.
        text = action.help or ""
        if action.default is None or action.default is False or "default" in text.lower():
            return text
        return super()._get_help_string(action)


def add_segment_options(p):
    """Segmentation options shared by segment, run, render, batch and benchmark."""
    from .meshlab.curvature_methods import CURVATURE_METHODS, DEFAULT_CURVATURE_METHOD

    g = p.add_argument_group("segmentation")
    g.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS),
                   help="parameter set; 'paper' is the published method")
    g.add_argument("--curvature", default=DEFAULT_CURVATURE_METHOD, type=_curvature_arg,
                   metavar="METHOD",
                   help="pymeshlab curvature method, any case, or a short name (quadric, sdqf, "
                        "taubin, cycles, pca, discrete): " + ", ".join(CURVATURE_METHODS))
    g.add_argument("--strict", action="store_true",
                   help="refuse a mesh with defects (duplicate vertices, unwelded seams, zero-area "
                        "or duplicate faces, flipped faces, non-manifold edges) instead of "
                        "segmenting it on a repaired working copy")
    g.add_argument("--repair", action="store_true", help=argparse.SUPPRESS)  # the default now
    g.add_argument("--seed", type=_seed_arg, default=0,
                   help="seed of the random start vectors (0 to 2**32 - 1)")
    g.add_argument("--threads", type=_threads_arg, default=1, metavar="N",
                   help="BLAS/OpenMP threads inside the segmentation (1 is fastest for its "
                        "small and sparse solves, and stays fast on a busy machine)")
    g.add_argument("--option", "-o", action="append", type=_option_arg, default=[],
                   metavar="NAME=VALUE",
                   help="override one preset option (repeatable; VALUE is JSON). Options: "
                   + "; ".join(f"{k}: {v}" for k, v in OPTION_DOCS.items()))


def _add_common(p):
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress, summary or pymeshlab chatter on stderr (errors still shown)")
    p.add_argument("--verbose", "-v", action="count", default=0,
                   help="log what is checked, repaired and computed (-vv: more)")


class _VersionAction(argparse.Action):
    """``--version``, with the dependencies' versions looked up only when asked for
    (reading package metadata cost every command a third of a second)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the version of the package and its dependencies and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(_version_text())
        parser.exit()


def _build_parser():
    p = argparse.ArgumentParser(
        prog="meshlab-spectral", formatter_class=_Formatter,
        description="Segment triangle meshes into parts by recursive spectral Cheeger cuts on "
                    "the shape index (Rajaallah et al. 2014), inside pymeshlab workflows.",
        epilog="Exit codes: 0 ok, 1 some work failed or internal error, 2 usage error, 3 bad "
               "input mesh, 4 invalid filter script, 5 output exists, 130 interrupted.")
    p.add_argument("--version", action=_VersionAction)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("segment", formatter_class=_Formatter,
                       help="segment one mesh and save it (face quality = segment id, face colour)",
                       description="Segment IN and save it to OUT (any format pymeshlab writes). "
                                   "PLY keeps face quality and colour.")
    s.add_argument("input", metavar="IN", help="input mesh (any format pymeshlab reads)")
    s.add_argument("output", metavar="OUT", help="output mesh; its extension selects the format")
    s.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto",
                   help="number of segments, or 'auto' for the stopping rule (default: auto)")
    s.add_argument("--seg", metavar="FILE",
                   help="also write the labels as a .seg file, one line per input face")
    s.add_argument("--json", metavar="FILE",
                   help="also write a JSON summary (sizes, hierarchy, timings)")
    s.add_argument("--ascii", action="store_true",
                   help="write PLY as text (readers such as meshio cannot read pymeshlab's binary "
                        "PLY with face properties)")
    s.add_argument("--levels", type=_levels_arg, metavar="all|A..B|A,B,...",
                   help="also write these levels of the hierarchy: a face attribute "
                        "{attribute}_k{K} per level (PLY face properties) and, with --seg, one "
                        "column per level. The hierarchy holds the levels 1..K of a run with -k K, and "
                        "a few levels finer than its result for an automatic run; others are skipped")
    s.add_argument("--parts", type=_pattern_arg, metavar="PATTERN",
                   help="also write one mesh per part, e.g. 'parts/{stem}_{i}.ply' ({i}: the "
                        "segment id, {stem}: the input's name; nothing else in braces)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace existing output files (OUT may then be the input itself)")
    _add_common(s)
    add_segment_options(s)

    i = sub.add_parser("info", formatter_class=_Formatter,
                       help="describe a mesh, what segmentation would repair, what blocks it",
                       description="Print faces, vertices, components, boundary and non-manifold "
                                   "edges, zero-area faces, and the repairs the working copy "
                                   "would make; exit 3 if segmentation is impossible.")
    i.add_argument("input", metavar="IN", help="mesh file")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    _add_common(i)

    r = sub.add_parser("run", formatter_class=_Formatter,
                       help="run an MLX filter script (native + package filters) on a mesh",
                       description="Load IN, validate SCRIPT completely (filter and parameter "
                                   "names, types, values, files, where it writes; nothing runs "
                                   "if anything is wrong), run it, save the current mesh to OUT. "
                                   "Relative file names in the script are resolved against OUT's "
                                   "folder, and the script may write only inside that folder.")
    r.add_argument("script", metavar="SCRIPT.mlx", help="MLX filter script")
    r.add_argument("input", metavar="IN", help="input mesh")
    r.add_argument("output", metavar="OUT", help="where the final mesh is saved")
    r.add_argument("--overwrite", action="store_true",
                   help="replace OUT and any file the script's save steps name")
    r.add_argument("--ascii", action="store_true", help="write PLY as text")
    r.add_argument("--threads", type=_threads_arg, default=1, metavar="N",
                   help="BLAS/OpenMP threads inside the segmentation steps")
    r.add_argument("--timeout", type=_positive_or_none("seconds"), default=None,
                   help="stop the run after this many seconds (also inside a native filter), "
                        "or 'none'")
    _add_common(r)

    v = sub.add_parser("render", formatter_class=_Formatter,
                       help="headless PNG of a segmented mesh from a few views",
                       description="Draw IN with the face colours stored in it, or, with "
                                   "--segment, segment it first. Needs matplotlib: pip install "
                                   "'meshlab-spectral[render]'.")
    v.add_argument("input", metavar="IN", help="mesh file (a segmented PLY keeps face colours)")
    v.add_argument("output", metavar="OUT.png", help="picture to write")
    v.add_argument("--segment", action="store_true",
                   help="segment IN first instead of drawing its stored colours")
    v.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto",
                   help="with --segment: number of segments (default: auto)")
    v.add_argument("--title", help="picture title (default: file name and segment count)")
    v.add_argument("--up", default="auto", choices=["auto", "x", "y", "z"],
                   help="up axis; auto: y for OBJ, glTF, COLLADA and X3D/VRML files (their "
                        "convention), z for PLY, OFF, STL (the Princeton benchmark's meshes)")
    v.add_argument("--overwrite", action="store_true", help="replace an existing picture")
    _add_common(v)
    add_segment_options(v)

    vw = sub.add_parser("view", formatter_class=_Formatter,
                        help="choose the number of parts by looking: an HTML page or a desktop viewer",
                        description="Segment IN and open its hierarchy in a viewer with a slider "
                                    "over the number of parts and a button that saves the chosen "
                                    "level as a .seg file: a self-contained HTML page (plotly, works "
                                    "offline; OUT.html#parts=K opens at K parts) or, with "
                                    "--desktop, polyscope's window. Needs the views extra: pip "
                                    "install 'meshlab-spectral[views]'.")
    vw.add_argument("input", metavar="IN", help="mesh file")
    vw.add_argument("output", metavar="OUT.html", nargs="?",
                    help="the HTML page to write (not with --desktop)")
    vw.add_argument("--desktop", action="store_true",
                    help="open polyscope's window instead of writing a page")
    vw.add_argument("--save", metavar="FILE.seg", default=None,
                    help="with --desktop: where the save button writes (default: IN's name + .seg)")
    vw.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto",
                    help="the starting number of segments (default: auto)")
    vw.add_argument("--up", default="auto", choices=["auto", "x", "y", "z"],
                    help="up axis (auto: y for OBJ-family formats, z otherwise)")
    vw.add_argument("--overwrite", action="store_true", help="replace an existing page")
    _add_common(vw)
    add_segment_options(vw)

    bt = sub.add_parser("batch", formatter_class=_Formatter,
                        help="segment every mesh of a folder or glob (resumable)",
                        description="Segment every mesh (.ply .off .obj .stl) under INPUT into "
                                    "OUTPUT_DIR with a process pool (or a Dask cluster). A "
                                    "manifest makes reruns skip finished meshes and redo "
                                    "interrupted or changed ones; failures are listed in "
                                    "failures.txt and make the exit code 1. OUTPUT_DIR is locked "
                                    "while a batch writes into it; outputs never replace inputs.")
    bt.add_argument("input", metavar="INPUT_DIR_OR_GLOB", help="folder (searched recursively) "
                    "or a quoted glob pattern")
    bt.add_argument("output", metavar="OUTPUT_DIR", help="folder for outputs and the manifest")
    bt.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto",
                    help="number of segments per mesh, or 'auto' (default: auto)")
    bt.add_argument("--format", default="ply", choices=["ply", "seg", "both"],
                    help="outputs per mesh")
    bt.add_argument("--jobs", "-j", type=_jobs_arg, default=None,
                    help="worker processes (default: all cores)")
    bt.add_argument("--timeout", type=_positive_or_none("seconds"), default=600.0,
                    help="seconds per mesh, or 'none'")
    bt.add_argument("--memory-limit", type=_positive_or_none("MiB"), default=None, metavar="MiB",
                    help="address-space limit per worker, or 'none'")
    bt.add_argument("--retry-failed", action="store_true", help="redo meshes that failed before")
    bt.add_argument("--dask", metavar="ADDRESS",
                    help="send tasks to this Dask scheduler (pip install 'meshlab-spectral[dask]')")
    _add_common(bt)
    add_segment_options(bt)

    b = sub.add_parser("benchmark", formatter_class=_Formatter,
                       help="score a preset on the Princeton Segmentation Benchmark",
                       description="Segment every model of the benchmark table at its target k "
                                   "(or --k auto), compare with every human segmentation, write "
                                   "{id}.seg, results.json, results.md and ri_by_category.png "
                                   "into --out. Human, None and Every rows are measured in the "
                                   "same run. The data is the Princeton Segmentation Benchmark "
                                   "(https://segeval.cs.princeton.edu/): a folder with off/ and "
                                   "seg/Benchmark/, or a tar(.xz) of one, with an nseg_*.tsv "
                                   "table (id, category, k) beside it.")
    b.add_argument("--data", required=True, metavar="DIR_OR_TAR",
                   help="benchmark folder (off/, seg/Benchmark/) or a tar(.xz) of it")
    b.add_argument("--table", metavar="TSV", help="nseg table (default: nseg_*.tsv beside --data)")
    b.add_argument("--k", default="target", choices=["target", "auto"],
                   help="target: the table's k per model; auto: the stopping rule decides")
    b.add_argument("--jobs", "-j", type=_jobs_arg, default=None,
                   help="worker processes (default: all cores)")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder")
    b.add_argument("--ids", metavar="ID,ID,...", help="only these model ids")
    b.add_argument("--no-references", action="store_true",
                   help="skip the Human/None/Every rows (faster)")
    b.add_argument("--timeout", type=_positive_or_none("seconds"), default=600.0,
                   help="seconds per model, or 'none'")
    _add_common(b)
    add_segment_options(b)
    return p, sub


def _version_text():
    from importlib import metadata

    parts = []
    for dist in ("pymeshlab", "numpy", "scipy"):
        try:
            parts.append(f"{dist} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{dist} missing")
    return f"meshlab-spectral {__version__} ({', '.join(parts)})"


_FORMATS: dict = {}


def _format_keeps(ext):
    """What pymeshlab's writer for this extension keeps, probed once per process on a
    tetrahedron with face colours, written and read back: None if it cannot write
    it, else a dict with ``faces`` and ``colors`` (bool each)."""
    import tempfile

    import pymeshlab

    if ext in _FORMATS:
        return _FORMATS[ext]
    ms = pymeshlab.MeshSet()
    ms.create_tetrahedron()
    ms.compute_color_random_per_face()
    keeps = None
    with tempfile.TemporaryDirectory() as d:
        probe = os.path.join(d, "probe" + ext)
        try:
            ms.save_current_mesh(probe)
        except Exception:  # pymeshlab's exception types do not share a base class
            pass
        else:
            keeps = {"faces": True, "colors": False}
            try:
                back = pymeshlab.MeshSet()
                back.load_new_mesh(probe)
                m = back.current_mesh()
                keeps = {"faces": m.face_number() > 0, "colors": bool(m.has_face_color())}
            except Exception:  # written but not readable back: assume faces, no colours
                pass
    _FORMATS[ext] = keeps
    return keeps


def _writable_format(ext):
    """Whether pymeshlab can write files with this extension (probed on a tetrahedron)."""
    return _format_keeps(ext) is not None


def check_labelled_output(path, seg_path):
    """A segmented mesh output must hold faces; warn when the labels would survive only
    as colours (every format but PLY) or not at all, and there is no --seg file."""
    ext = os.path.splitext(path)[1].lower()
    keeps = _format_keeps(ext)
    if keeps is not None and not keeps["faces"]:
        raise ParameterError(f"cannot write {path}: {ext} files hold points only, so the faces "
                             "and their segments would be lost; use .ply (or .obj, .off)")
    if ext != ".ply" and seg_path is None:
        kept = "as face colours only" if keeps and keeps["colors"] else "at all (not even colours)"
        print(f"warning: {path}: {ext} files do not keep the segment ids {kept}; use .ply, or "
              "add --seg FILE for the labels", file=sys.stderr)


def check_outputs(outputs, inputs=(), overwrite=False, mesh_outputs=()):
    """Refuse unusable output paths before any work (see the module doc).

    Parameters
    ----------
    outputs : list of str or None (None entries are ignored).
    inputs : paths the outputs must differ from unless ``overwrite``.
    overwrite : bool
    mesh_outputs : the outputs whose extension pymeshlab must be able to write.

    Returns
    -------
    list of absolute paths (None kept).
    """
    resolved = [os.path.abspath(o) if o is not None else None for o in outputs]
    real = [os.path.realpath(o) for o in resolved if o is not None]
    if len(set(real)) < len(real):
        dup = next(o for o in real if real.count(o) > 1)
        raise ParameterError(f"two outputs are the same file ({dup}): give each output its own name")
    in_real = {os.path.realpath(os.path.abspath(i)) for i in inputs}
    for path in resolved:
        if path is None:
            continue
        if os.path.isdir(path) or path.endswith(os.sep):
            raise ParameterError(f"{path} is a folder; give a file name")
        parent = os.path.dirname(path)
        probe = parent
        while not os.path.exists(probe):
            probe = os.path.dirname(probe)
        if not os.path.isdir(probe):
            raise ParameterError(f"cannot write {path}: {probe} is not a folder")
        if not os.access(probe, os.W_OK | os.X_OK):
            raise ParameterError(f"cannot write {path}: {probe} is not writable")
        if os.path.exists(path) and not overwrite:
            what = "is the input" if os.path.realpath(path) in in_real else "exists"
            raise FileExistsError(f"{path} {what}; pass --overwrite to replace it")
    for path in mesh_outputs:
        ext = os.path.splitext(path)[1].lower()
        if not ext or not _writable_format(ext):
            raise ParameterError(f"cannot write {path}: pymeshlab does not write {ext or 'files'} "
                                 "without an extension; use .ply, .obj, .off, .stl, ...")
    return resolved


def _save_options(path, args):
    return {"binary": False} if getattr(args, "ascii", False) and path.lower().endswith(".ply") \
        else {}


class _quiet_fds:
    """Silence C-level stdout and stderr (pymeshlab's chatter) for a block, with -q."""

    def __init__(self, enabled):
        self.enabled = enabled

    def __enter__(self):
        if self.enabled:
            sys.stdout.flush()
            sys.stderr.flush()
            self.saved = [os.dup(1), os.dup(2)]
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            os.close(null)
        return self

    def __exit__(self, *exc):
        if self.enabled:
            os.dup2(self.saved[0], 1)
            os.dup2(self.saved[1], 2)
            for fd in self.saved:
                os.close(fd)
        return False


def segmentation_summary(seg, path=None, input_labels=None):
    """JSON-ready summary of a Segmentation.

    ``input_labels`` (``LoadedMesh.input_labels``) maps labels per triangle to labels per
    face of the input file: counts are of the input's faces (a polygon counts once), like
    the ``.seg`` file; ``n_triangles`` and ``segment_triangles`` count the triangles.
    """
    import numpy as np

    per_face = seg.labels if input_labels is None else input_labels(seg.labels)
    return {
        "input": path,
        "n_faces": int(per_face.size),
        "n_triangles": int(seg.labels.size),
        "n_segments": seg.n_segments,
        "preset": seg.preset,
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in seg.params.items()},
        "segment_faces": np.bincount(per_face, minlength=seg.n_segments).tolist(),
        "segment_triangles": np.bincount(seg.labels, minlength=seg.n_segments).tolist(),
        "splits": [dict(node=s.node, children=list(s.children), ratio=s.ratio, score=s.score,
                        cut=s.cut, sizes=list(s.sizes), areas=list(s.areas), kind=s.kind)
                   for s in seg.hierarchy.splits],
        "timings": seg.timings,
        "whole_cut": list(seg.hierarchy.whole_cut) if seg.hierarchy.whole_cut else None,
    }


def _check_parts_pattern(pattern, input_path, outputs):
    """Refuse, before any work, a --parts pattern that would write over the input or another output.

    The number of parts is not known yet, so the test is whether the pattern could produce the
    path for any segment number.
    """
    from .meshlab.mlx import pattern_could_write

    stem = os.path.splitext(os.path.basename(input_path))[0]
    folder, name = os.path.split(os.path.abspath(pattern))
    for what, path in [("the input", input_path)] + [("another output", o) for o in outputs if o]:
        real = os.path.realpath(os.path.abspath(path))
        if os.path.dirname(real) == os.path.realpath(folder) and \
                pattern_could_write(name, stem, os.path.basename(real)):
            raise ParameterError(f"--parts {pattern!r} would write {path}, which is {what}; "
                                 "give the part files their own names")


def one_part_hint(seg):
    """What to try when the automatic mode kept the mesh whole ('' otherwise)."""
    if seg.n_segments > 1:
        return ""
    # The whole mesh's best cut: the first recorded split when finer levels were explored,
    # else what the recursion recorded on not making it.
    root = next((s for s in seg.hierarchy.splits if s.node == 0), None)
    kind, score = (root.kind, root.score) if root is not None else \
        (seg.hierarchy.whole_cut or ("none", float("inf")))
    if kind == "cut":
        why = (f"the best cut of the whole mesh scored {score:.3g}, above "
               f"max_score={seg.params['max_score']:g}")
    elif kind == "small side":
        why = "every cut of the whole mesh leaves a side below min_fraction"
    else:
        why = "the mesh has no cut to make"
    return ("1 part: " + why + ". For a CAD model (flat faces between sharp creases) try "
            "--preset cad; to get parts anyway, ask for a count (-k 8) or raise -o max_score")


def _segment_kwargs(args):
    return dict(preset=args.preset, curvature_method=args.curvature, repair=not args.strict,
                seed=args.seed, threads=args.threads, **dict(args.option))


def cmd_segment(args):
    import numpy as np

    from .core.presets import resolve_options
    from .meshlab import fileio
    from .meshlab.filter import apply
    from .meshlab.io import load_mesh_file, save_meshset
    from .meshlab.meshfile import up_axis_for
    from .meshlab.mlx import fill_pattern

    resolve_options(args.preset, dict(args.option))  # bad options before any work
    out, seg_path, json_path = check_outputs([args.output, args.seg, args.json], [args.input],
                                             args.overwrite, mesh_outputs=[args.output])
    check_labelled_output(out, seg_path)
    if args.parts:
        check_outputs([], [], args.overwrite, mesh_outputs=[args.parts])
        _check_parts_pattern(args.parts, args.input, [out, seg_path, json_path])
    lm = load_mesh_file(args.input)
    for note in lm.notes:
        log.info("%s: %s", args.input, note)
    prog = Progress(f"segmenting {os.path.basename(args.input)}", enabled=not args.quiet)
    t = time.perf_counter()
    with _quiet_fds(args.quiet):
        res = apply(lm.meshset, n_segments=args.segments, progress=prog,
                    face_groups=lm.face_of_triangle, name=args.input,
                    split_layers=bool(args.parts), **_segment_kwargs(args))
    prog.close()
    seg = res.segmentation
    ms = lm.meshset
    # Every file this run writes is known now: refuse any that exists before writing one.
    part_paths = []
    if args.parts:
        stem = os.path.splitext(os.path.basename(args.input))[0]
        part_paths = [os.path.abspath(fill_pattern(args.parts, i, stem))
                      for i in range(len(res.layer_ids))]
        check_outputs(part_paths + [o for o in (out, seg_path, json_path) if o], [args.input],
                      args.overwrite)
    levels, levels_note = _resolve_levels(args.levels, seg.n_levels) if args.levels else ([], "")
    if levels_note:
        print(f"{args.input}: warning: {levels_note}", file=sys.stderr)
    columns = [lm.input_labels(seg.labels_at(k)) for k in levels]
    save = _save_options(out, args)
    if levels:
        m = ms.current_mesh()
        names = [res.attributes["label"]]
        for k in levels:
            name = f"{res.attributes['label']}_k{k}"
            m.add_face_custom_scalar_attribute(seg.labels_at(k).astype(np.float64), name)
            names.append(name)
        if out.lower().endswith(".ply"):
            save.update({f"__ca_fs__{n}": True for n in names})
    up = up_axis_for(args.input)  # kept with the result: a y-up OBJ's PLY is drawn y up
    for layer, path in zip(res.layer_ids, part_paths):
        ms.set_current_mesh(layer)
        save_meshset(ms, path, up=up, **_save_options(path, args))
    if res.layer_ids:
        ms.set_current_mesh(res.mesh_id)
    save_meshset(ms, out, up=up, **save)
    if seg_path:
        if levels:
            text = (f"# levels {' '.join(map(str, levels))} (one column per level, one line per "
                    "face)\n" + "\n".join(" ".join(map(str, row))
                                           for row in np.stack(columns, axis=1).tolist()) + "\n")
            fileio.write_text(seg_path, text)
        else:
            fileio.write_seg(lm.input_labels(seg.labels), seg_path)
    if json_path:
        summary = segmentation_summary(seg, args.input, lm.input_labels)
        summary["curvature_method"] = args.curvature
        summary["seed"] = args.seed
        summary["attributes"] = res.attributes
        summary["notes"] = lm.notes + seg.notes
        summary["tree"] = seg.tree()
        summary["levels_written"] = levels
        if levels_note:
            summary["notes"] = summary["notes"] + [levels_note]
        summary["parts_written"] = part_paths
        if args.segments is None:
            summary["hint"] = one_part_hint(seg)
        fileio.write_text(json_path, json.dumps(summary, indent=1))
    hint = one_part_hint(seg) if args.segments is None else ""
    if hint:
        print(f"{args.input}: {hint}", file=sys.stderr)
    if not args.quiet:
        for note in seg.notes:
            print(f"{args.input}: repaired: {note}", file=sys.stderr)
        print(f"{args.input}: {lm.n_input_faces} faces -> {seg.n_segments} segments "
              f"({time.perf_counter() - t:.2f} s) -> {out}", file=sys.stderr)
    return EXIT_OK


def cmd_info(args):
    from .core.mesh_report import mesh_report
    from .meshlab.io import load_mesh_file

    lm = load_mesh_file(args.input)
    m = lm.meshset.current_mesh()
    rep = mesh_report(m.vertex_matrix(), m.face_matrix(), args.input)
    d = {"input": args.input, **rep.as_dict(), "notes": lm.notes, "segmentable": not rep.problems}
    if rep.repairs and not args.json:
        print(f"{args.input}: segmentation works on a repaired copy: " + "; ".join(rep.repairs),
              file=sys.stderr)
    if args.json:
        print(json.dumps(d, indent=1))
    else:
        for k, v in d.items():
            print(f"{k:>24}: {v}")
    return EXIT_OK if not rep.problems else EXIT_MESH


def cmd_run(args):
    from .meshlab.io import load_mesh_file, save_meshset
    from .meshlab.meshfile import up_axis_for
    from .meshlab.mlx import load_script, run_script

    out, = check_outputs([args.output], [args.input], args.overwrite, mesh_outputs=[args.output])
    base = os.path.dirname(out)
    # The whole script, including where it writes, is validated before anything runs.
    script = load_script(args.script, base_dir=base, overwrite=args.overwrite)
    watchdog = _Watchdog(args.timeout, f"run {args.script}") if args.timeout else None
    try:
        lm = load_mesh_file(args.input)
        prog = Progress(f"running {os.path.basename(args.script)}", enabled=not args.quiet)
        with _quiet_fds(args.quiet):
            run_script(script, lm.meshset, base_dir=base, progress=prog,
                       overwrite=args.overwrite, threads=args.threads, hard_signals=True)
        prog.close()
    finally:
        if watchdog is not None:
            watchdog.stop()
    save_meshset(lm.meshset, out, overwrite=True, up=up_axis_for(args.input),
                 **_save_options(out, args))
    if not args.quiet:
        print(f"{args.input}: {len(script.steps)} filters -> {out}", file=sys.stderr)
    return EXIT_OK


def cmd_render(args):
    from .meshlab.filter import palette, segment_meshset
    from .meshlab.io import load_mesh_file
    from .views.figure import check_picture_path
    from .views.render import render_views, up_axis_for

    out, = check_outputs([args.output], [args.input], args.overwrite)
    check_picture_path(out)
    lm = load_mesh_file(args.input)
    m = lm.meshset.current_mesh()
    v, f = m.vertex_matrix(), m.face_matrix()
    if args.segment:
        with _quiet_fds(args.quiet):
            seg = segment_meshset(lm.meshset, args.segments, face_groups=lm.face_of_triangle,
                                  **_segment_kwargs(args))
        colors = palette(seg.n_segments)[seg.labels]
        title = args.title or f"{os.path.basename(args.input)}: {seg.n_segments} segments ({seg.preset})"
    else:
        if not m.has_face_color():
            raise MeshError(f"mesh {args.input}: has no face colours to draw; segment it first "
                            "(meshlab-spectral segment) or pass --segment")
        colors = m.face_color_matrix()[:, :3]
        n = len({tuple(c) for c in (colors * 255).round().astype(int).tolist()})
        title = args.title or f"{os.path.basename(args.input)}: {n} colours"
    up = up_axis_for(args.input) if args.up == "auto" else args.up
    log.info("%s: drawing with %s up", args.input, up)
    try:
        with _quiet_fds(args.quiet):
            how = render_views(v, f, colors, out, title=title, vertical=up)
    except ImportError:
        raise ParameterError("render needs matplotlib (pip install 'meshlab-spectral[render]'), "
                             "or polyscope for large meshes ('meshlab-spectral[views]')") from None
    log.info("%s: drawn with %s", args.input, how)
    return EXIT_OK


def _check_display():
    """Refuse ``view --desktop`` before any work where no window can open."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise ParameterError("view --desktop needs a display (neither DISPLAY nor "
                             "WAYLAND_DISPLAY is set); write a page instead: "
                             "meshlab-spectral view IN OUT.html")


def cmd_view(args):
    from .meshlab.filter import segment_meshset
    from .meshlab.io import load_mesh_file
    from .views.render import up_axis_for

    if not args.desktop and not args.output:
        raise ParameterError("view needs OUT.html (or --desktop)")
    if args.desktop:
        _check_display()
    out = None
    if args.output:
        out, = check_outputs([args.output], [args.input], args.overwrite)
    lm = load_mesh_file(args.input)
    m = lm.meshset.current_mesh()
    with _quiet_fds(args.quiet):
        seg = segment_meshset(lm.meshset, args.segments, face_groups=lm.face_of_triangle,
                              **_segment_kwargs(args))
    up = up_axis_for(args.input) if args.up == "auto" else args.up
    stem = os.path.splitext(os.path.basename(args.input))[0]
    try:
        if args.desktop:
            from .views.polyscope_view import show

            level = show(m.vertex_matrix(), m.face_matrix(), seg,
                         save_path=args.save or f"{stem}.seg", input_labels=lm.input_labels)
            print(f"{args.input}: last level shown {level} parts", file=sys.stderr)
        else:
            from .views.html import write_html

            write_html(m.vertex_matrix(), m.face_matrix(), seg, out,
                       title=os.path.basename(args.input), up=up,
                       stem=stem, face_of_triangle=lm.face_of_triangle)
            if not args.quiet:
                print(f"{args.input}: {seg.n_segments} parts, levels 1..{seg.n_levels} -> {out}",
                      file=sys.stderr)
    except ImportError:
        raise ParameterError("view needs the views extra: pip install 'meshlab-spectral[views]'") \
            from None
    return EXIT_OK


def cmd_batch(args):
    from .core.presets import resolve_options
    from .runs.batch import run_batch

    params = {"n_segments": args.segments, "preset": args.preset,
              "curvature_method": args.curvature, "repair": not args.strict, "seed": args.seed,
              "options": dict(args.option)}
    resolve_options(args.preset, params["options"])  # reject bad options before starting
    client = None
    if args.dask:
        try:
            from distributed import Client
        except ImportError:
            raise ParameterError("--dask needs dask: pip install 'meshlab-spectral[dask]'") from None
        client = Client(args.dask)
    prog = Progress("batch", delay=0.0, enabled=not args.quiet)
    try:
        summary = run_batch(args.input, args.output, params, jobs=args.jobs, fmt=args.format,
                            timeout=args.timeout, memory_limit_mb=args.memory_limit,
                            dask_client=client, retry_failed=args.retry_failed, progress=prog,
                            threads=args.threads)
    finally:
        prog.close()
        if client is not None:
            client.close()
    for problem in summary.problems:
        print(f"warning: {problem}", file=sys.stderr)
    before = (f", {summary.failed_before} failed before (not retried; --retry-failed)"
              if summary.failed_before else "")
    if not args.quiet or not summary.ok:  # -q: silent when everything went well
        print(f"batch: {summary.done} done, {summary.skipped} up to date, {summary.failed} "
              f"failed{before}, {summary.total} total, {summary.seconds:.1f} s", file=sys.stderr)
    for f in summary.failures:
        print(f"FAILED {f['input']}: {(f['error'] or '').splitlines()[0]}", file=sys.stderr)
    return EXIT_OK if summary.ok else EXIT_FAILED


def cmd_benchmark(args):
    from .evaluation.benchmark import run_benchmark

    opts = {**dict(args.option), "curvature_method": args.curvature, "repair": not args.strict}
    prog = Progress("benchmark", delay=0.0, enabled=not args.quiet)
    ids = args.ids.split(",") if args.ids else None
    command = "meshlab-spectral " + " ".join(shlex.quote(a) for a in args.argv)
    summary, failures = run_benchmark(
        args.data, args.out, args.preset, auto=args.k == "auto", jobs=args.jobs,
        options=opts, table=args.table, ids=ids,
        references=not args.no_references, progress=prog, timeout=args.timeout,
        command=command)
    prog.close()
    o = summary["overall"]
    print(f"{summary['method']}: " + ", ".join(f"{k}={o[k]:.3f}" for k in o), file=sys.stderr)
    for f in failures:
        print(f"FAILED {f['id']}: {f['error'].splitlines()[0]}", file=sys.stderr)
    print(f"results in {os.path.join(args.out, 'results.md')}", file=sys.stderr)
    return EXIT_FAILED if failures else EXIT_OK


COMMANDS = {"segment": cmd_segment, "info": cmd_info, "run": cmd_run, "render": cmd_render,
            "view": cmd_view, "batch": cmd_batch, "benchmark": cmd_benchmark}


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


_WATCHDOG = r"""
import os, signal, sys, time
pid, seconds, what = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
deadline = time.monotonic() + seconds
while time.monotonic() < deadline:
    time.sleep(min(0.5, max(deadline - time.monotonic(), 0.01)))
    if os.getppid() != pid:  # the run ended (this process was handed to init)
        sys.exit(0)
sys.stderr.write(f"meshlab-spectral: {what}: time limit of {seconds:g} s reached, stopping "
                 "(OUT is not written)\n")
sys.stderr.flush()
os.kill(pid, signal.SIGTERM)
"""


class _Watchdog:
    """A child process that sends SIGTERM to this one after ``seconds``.

    A timer inside this process would wait for pymeshlab: a native filter does not return
    to Python (nor let another Python thread run) until it is done.
    """

    def __init__(self, seconds, what):
        import subprocess

        self.proc = subprocess.Popen([sys.executable, "-c", _WATCHDOG, str(os.getpid()),
                                      repr(float(seconds)), what], stdin=subprocess.DEVNULL)

    def stop(self):
        self.proc.kill()
        self.proc.wait()


def _terminate(signum, frame):
    # SIGTERM unwinds like Ctrl-C, so atomic writes remove their temporary files. Further
    # signals are ignored from here on: a second one during that clean-up (a repeated
    # Ctrl-C) ended in a bare KeyboardInterrupt and could leave a temporary file.
    # (A no-op handler, not SIG_IGN: a signal already on its way to a handler set to
    # SIG_IGN surfaces as "OSError: Signal 15 ignored due to race condition".)
    for num in (signal.SIGTERM, signal.SIGINT):
        signal.signal(num, _ignore)
    raise KeyboardInterrupt


def _ignore(signum, frame):
    pass


#: OSError numbers that describe the machine (reported as such, exit 1), not a bug.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO}


def _parse_with_suggestions(parser, sub, argv):
    """``parser.parse_args``, with "did you mean" for a mistyped option of the command."""
    import difflib

    args, extras = parser.parse_known_args(argv)
    if not extras:
        return args
    command = sub.choices[args.command]
    known = [o for action in command._actions for o in action.option_strings]
    hints = []
    for extra in extras:
        name = extra.split("=", 1)[0]
        if name.startswith("-"):
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
            if close:
                hints.append(f"did you mean {close[0]} for {name}?")
    command.error(f"unrecognized arguments: {' '.join(extras)}"
                  + (f" ({'; '.join(hints)})" if hints else ""))


#: True when this process is the command (``entry``): nothing runs after the command, so
#: the signal handlers it set are not handed back (a third Ctrl-C would then kill the
#: process on its way out with a bare KeyboardInterrupt).
_CONSOLE = False


def entry():
    """The console script: ``sys.exit(main())``, the process being the command."""
    global _CONSOLE
    _CONSOLE = True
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


if __name__ == "__main__":  # pragma: no cover
    entry()
