"""The command line's grammar: exit codes, argument types (each refusing a bad value with a message), and the parser of every command (built without numpy or pymeshlab)."""

from __future__ import annotations

import argparse
import json
import logging
import os

from .. import __version__
from ..core.presets import DEFAULT_PRESET, OPTION_DOCS, PRESETS
from ..errors import ParameterError


EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_MESH, EXIT_SCRIPT, EXIT_EXISTS = 0, 1, 2, 3, 4, 5


EXIT_INTERRUPTED = 130


log = logging.getLogger("meshlab_spectral")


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
    from ..meshlab.mlx import check_pattern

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
    from ..meshlab.curvature_methods import resolve_curvature_method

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
    from ..meshlab.curvature_methods import CURVATURE_METHODS, DEFAULT_CURVATURE_METHOD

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
    for add in (_add_segment_command, _add_info_command, _add_run_command, _add_render_command,
                _add_view_command, _add_batch_command, _add_benchmark_command):
        add(sub)
    return p, sub


def _add_segment_command(sub):
    """The ``segment`` command's arguments."""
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


def _add_info_command(sub):
    """The ``info`` command's arguments."""
    i = sub.add_parser("info", formatter_class=_Formatter,
                       help="describe a mesh, what segmentation would repair, what blocks it",
                       description="Print faces, vertices, components, boundary and non-manifold "
                                   "edges, zero-area faces, and the repairs the working copy "
                                   "would make; exit 3 if segmentation is impossible.")
    i.add_argument("input", metavar="IN", help="mesh file")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    _add_common(i)


def _add_run_command(sub):
    """The ``run`` command's arguments."""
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


def _add_render_command(sub):
    """The ``render`` command's arguments."""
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


def _add_view_command(sub):
    """The ``view`` command's arguments."""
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


def _add_batch_command(sub):
    """The ``batch`` command's arguments."""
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


def _add_benchmark_command(sub):
    """The ``benchmark`` command's arguments."""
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


def _version_text():
    from importlib import metadata

    parts = []
    for dist in ("pymeshlab", "numpy", "scipy"):
        try:
            parts.append(f"{dist} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{dist} missing")
    return f"meshlab-spectral {__version__} ({', '.join(parts)})"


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
