"""Command line: ``meshlab-spectral {segment,info,run,render,benchmark,batch}``.

Exit codes (stable, for shell scripts):

- 0: success
- 1: some work failed (a batch or benchmark with failed meshes; unexpected error)
- 2: usage error (bad option or value)
- 3: bad input mesh (unreadable, no faces, non-manifold, ...)
- 4: invalid MLX filter script (nothing was run or written)
- 5: refusing to overwrite an existing output (use --overwrite)
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time

from .errors import MeshError, ParameterError, ScriptError
from .core.presets import DEFAULT_PRESET, OPTION_DOCS, PRESETS

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_MESH, EXIT_SCRIPT, EXIT_EXISTS = 0, 1, 2, 3, 4, 5


class Progress:
    """Progress on stderr, shown only once the work has taken more than ``delay`` seconds."""

    def __init__(self, label, delay=1.0, stream=None, enabled=True):
        self.label = label
        self.delay = delay
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.enabled = enabled
        self.shown = False

    def __call__(self, done, total):
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay:
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        if not tty:
            # Logs get one line per 10 % (or per 15 s), not a carriage-return bar.
            step = max(1, total // 10)
            if done < total and done % step and elapsed - getattr(self, "_last", 0.0) < 15:
                return
            self._last = elapsed
        self.shown = True
        width = 30
        frac = min(max(done / max(total, 1), 0.0), 1.0)
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        rate = done / elapsed if elapsed > 0 else 0
        eta = (total - done) / rate if rate > 0 and done < total else 0
        self.stream.write(("\r" if tty else "") + f"{self.label} [{bar}] {done}/{total} "
                          f"{elapsed:5.1f}s" + (f" eta {eta:4.0f}s" if eta else "")
                          + (" " if tty else "\n"))
        self.stream.flush()

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def _segments_arg(text):
    if text == "auto":
        return None
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--segments must be a positive integer or 'auto', got {text!r}")
    if k < 1:
        raise argparse.ArgumentTypeError(f"--segments must be >= 1, got {k}")
    return k


def _option_arg(text):
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--option needs NAME=VALUE, got {text!r}")
    name, value = text.split("=", 1)
    try:
        value = json.loads(value)
    except json.JSONDecodeError:
        pass
    if isinstance(value, list):
        value = tuple(value)
    return name.strip(), value


def add_segment_options(p):
    """Segmentation options shared by segment, run, batch and benchmark."""
    from .meshlab.filter import CURVATURE_METHODS, DEFAULT_CURVATURE_METHOD

    g = p.add_argument_group("segmentation")
    g.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS),
                   help=f"parameter set (default: {DEFAULT_PRESET}); 'paper' is the published method")
    g.add_argument("--curvature", default=DEFAULT_CURVATURE_METHOD, choices=CURVATURE_METHODS,
                   metavar="METHOD",
                   help="pymeshlab curvature method: " + ", ".join(CURVATURE_METHODS)
                   + f" (default: {DEFAULT_CURVATURE_METHOD})")
    g.add_argument("--repair", action="store_true",
                   help="accept non-manifold edges: curvature is computed on a repaired copy")
    g.add_argument("--seed", type=int, default=0, help="seed of the random start vectors (default 0)")
    g.add_argument("--option", "-o", action="append", type=_option_arg, default=[],
                   metavar="NAME=VALUE",
                   help="override one preset option (repeatable; VALUE is JSON). Options: "
                   + "; ".join(f"{k}: {v}" for k, v in OPTION_DOCS.items()))


def _build_parser():
    p = argparse.ArgumentParser(
        prog="meshlab-spectral",
        description="Segment triangle meshes into parts by recursive spectral Cheeger cuts on "
                    "the shape index (Rajaallah et al. 2014), inside pymeshlab workflows.",
        epilog="Exit codes: 0 ok, 1 some work failed, 2 usage error, 3 bad input mesh, "
               "4 invalid filter script, 5 output exists.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("segment", help="segment one mesh and save it (face quality = segment id, "
                                       "face colour)",
                       description="Segment IN and save it to OUT (any format pymeshlab writes). "
                                   "PLY keeps face quality and colour.")
    s.add_argument("input", metavar="IN", help="input mesh (any format pymeshlab reads)")
    s.add_argument("output", metavar="OUT", help="output mesh; its extension selects the format")
    s.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto",
                   help="number of segments, or 'auto' for the stopping rule (default auto)")
    s.add_argument("--seg", metavar="FILE", help="also write labels as a .seg file (one per line)")
    s.add_argument("--json", metavar="FILE", help="also write a JSON summary (sizes, hierarchy, timings)")
    s.add_argument("--overwrite", action="store_true", help="replace existing output files "
                   "(the input is never replaced unless OUT is the input and this is given)")
    s.add_argument("--quiet", "-q", action="store_true", help="no progress or summary on stderr")
    add_segment_options(s)

    i = sub.add_parser("info", help="describe a mesh and what would block segmentation",
                       description="Print faces, vertices, components, boundary and non-manifold "
                                   "edges, zero-area faces; exit 3 if segmentation would fail.")
    i.add_argument("input", metavar="IN")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    r = sub.add_parser("run", help="run an MLX filter script (native + package filters) on a mesh",
                       description="Load IN, validate SCRIPT completely (filter and parameter "
                                   "names, types, files; nothing runs if anything is wrong), run "
                                   "it, save the current mesh to OUT. Relative file names in the "
                                   "script are resolved against OUT's folder.")
    r.add_argument("script", metavar="SCRIPT.mlx")
    r.add_argument("input", metavar="IN")
    r.add_argument("output", metavar="OUT")
    r.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    r.add_argument("--quiet", "-q", action="store_true")

    v = sub.add_parser("render", help="headless PNG of a segmented mesh from a few views",
                       description="Segment IN (or, with --as-is, use its stored face colours) "
                                   "and draw it with per-face colours and simple shading. Needs "
                                   "matplotlib: pip install 'meshlab-spectral[render]'.")
    v.add_argument("input", metavar="IN")
    v.add_argument("output", metavar="OUT.png")
    v.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto")
    v.add_argument("--as-is", action="store_true", help="do not segment; draw the face colours")
    v.add_argument("--title", help="picture title (default: file name and segment count)")
    v.add_argument("--up", default="z", choices=["x", "y", "z"], help="up axis (default z)")
    v.add_argument("--overwrite", action="store_true")
    add_segment_options(v)

    bt = sub.add_parser("batch", help="segment every mesh of a folder or glob (resumable)",
                        description="Segment every mesh (.ply .off .obj .stl) under INPUT into "
                                    "OUTPUT_DIR with a process pool (or a Dask cluster). A "
                                    "manifest makes reruns skip finished meshes and redo "
                                    "interrupted ones; failures are listed in failures.txt and "
                                    "make the exit code 1.")
    bt.add_argument("input", metavar="INPUT_DIR_OR_GLOB")
    bt.add_argument("output", metavar="OUTPUT_DIR")
    bt.add_argument("--segments", "-k", type=_segments_arg, default=None, metavar="K|auto")
    bt.add_argument("--format", default="ply", choices=["ply", "seg", "both"],
                    help="outputs per mesh (default ply)")
    bt.add_argument("--jobs", "-j", type=int, default=None, help="worker processes (default: all cores)")
    bt.add_argument("--timeout", type=float, default=600.0, help="seconds per mesh (default 600)")
    bt.add_argument("--memory-limit", type=float, default=None, metavar="MiB",
                    help="address-space limit per worker (default: none)")
    bt.add_argument("--retry-failed", action="store_true", help="redo meshes that failed before")
    bt.add_argument("--dask", metavar="ADDRESS",
                    help="send tasks to this Dask scheduler (pip install 'meshlab-spectral[dask]')")
    bt.add_argument("--quiet", "-q", action="store_true")
    add_segment_options(bt)

    b = sub.add_parser("benchmark", help="score a preset on the Princeton Segmentation Benchmark",
                       description="Segment every model of the benchmark table at its target k "
                                   "(or --k auto), compare with every human segmentation, write "
                                   "{id}.seg, results.json, results.md and ri_by_category.png "
                                   "into --out. Human, None and Every rows are measured in the "
                                   "same run.")
    b.add_argument("--data", required=True, metavar="DIR_OR_TAR",
                   help="benchmark folder (off/, seg/Benchmark/) or a tar(.xz) of it")
    b.add_argument("--table", metavar="TSV", help="nseg table (default: nseg_*.tsv beside --data)")
    b.add_argument("--k", default="target", choices=["target", "auto"],
                   help="target: the table's k per model; auto: the stopping rule decides")
    b.add_argument("--jobs", "-j", type=int, default=None, help="worker processes (default: all cores)")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder")
    b.add_argument("--ids", metavar="ID,ID,...", help="only these model ids")
    b.add_argument("--no-references", action="store_true",
                   help="skip the Human/None/Every rows (faster)")
    b.add_argument("--timeout", type=float, default=600, help="seconds per model (default 600)")
    add_segment_options(b)
    return p, sub


def _check_outputs(paths, overwrite):
    """Refuse existing outputs unless --overwrite (that includes OUT == IN)."""
    for path in paths:
        if path is not None and os.path.exists(path) and not overwrite:
            raise FileExistsError(f"{path} exists; pass --overwrite to replace it")


def segmentation_summary(seg, path=None):
    """JSON-ready summary of a Segmentation."""
    import numpy as np

    sizes = np.bincount(seg.labels).tolist()
    return {
        "input": path,
        "n_faces": int(seg.labels.size),
        "n_segments": seg.n_segments,
        "preset": seg.preset,
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in seg.params.items()},
        "segment_faces": sizes,
        "splits": [dict(node=s.node, children=list(s.children), ratio=s.ratio, score=s.score,
                        cut=s.cut, sizes=list(s.sizes), areas=list(s.areas), kind=s.kind)
                   for s in seg.hierarchy.splits],
        "timings": seg.timings,
    }


def cmd_segment(args):
    from .meshlab import fileio
    from .meshlab.filter import apply, load_meshset, save_meshset

    _check_outputs([args.output, args.seg, args.json], args.overwrite)
    ms = load_meshset(args.input)
    prog = Progress(f"segmenting {os.path.basename(args.input)}", enabled=not args.quiet)
    t = time.perf_counter()
    res = apply(ms, n_segments=args.segments, preset=args.preset,
                curvature_method=args.curvature, repair=args.repair, seed=args.seed,
                progress=prog, **dict(args.option))
    prog.close()
    save_meshset(ms, args.output)
    seg = res.segmentation
    if args.seg:
        fileio.write_seg(seg.labels, args.seg)
    if args.json:
        summary = segmentation_summary(seg, args.input)
        summary["attributes"] = res.attributes
        fileio.write_text(args.json, json.dumps(summary, indent=1))
    if not args.quiet:
        print(f"{args.input}: {seg.labels.size} faces -> {seg.n_segments} segments "
              f"({time.perf_counter() - t:.2f} s) -> {args.output}", file=sys.stderr)
    return EXIT_OK


def cmd_info(args):
    from .core.mesh_checks import mesh_report
    from .meshlab.filter import load_meshset

    ms = load_meshset(args.input)
    m = ms.current_mesh()
    rep = mesh_report(m.vertex_matrix(), m.face_matrix(), args.input)
    d = {"input": args.input, **rep.as_dict(), "segmentable": not rep.problems}
    if args.json:
        print(json.dumps(d, indent=1))
    else:
        for k, v in d.items():
            print(f"{k:>24}: {v}")
    return EXIT_OK if not rep.problems else EXIT_MESH


def cmd_run(args):
    from .meshlab.filter import load_meshset, save_meshset
    from .meshlab.mlx import load_script, run_script

    base = os.path.dirname(os.path.abspath(args.output))
    script = load_script(args.script, base_dir=base)  # validate before touching anything
    _check_outputs([args.output], args.overwrite)
    ms = load_meshset(args.input)
    prog = Progress(f"running {os.path.basename(args.script)}", enabled=not args.quiet)
    run_script(script, ms, base_dir=base, progress=prog)
    prog.close()
    save_meshset(ms, args.output)
    if not args.quiet:
        print(f"{args.input}: {len(script.steps)} filters -> {args.output}", file=sys.stderr)
    return EXIT_OK


def cmd_render(args):
    from .meshlab.filter import load_meshset, palette, segment_meshset
    from .views.render import render_views

    _check_outputs([args.output], args.overwrite)
    ms = load_meshset(args.input)
    m = ms.current_mesh()
    v, f = m.vertex_matrix(), m.face_matrix()
    if args.as_is:
        if not m.has_face_color():
            raise MeshError(f"mesh {args.input}: has no face colours to draw (drop --as-is)")
        colors = m.face_color_matrix()[:, :3]
        title = args.title or os.path.basename(args.input)
    else:
        seg = segment_meshset(ms, args.segments, args.preset, curvature_method=args.curvature,
                              repair=args.repair, seed=args.seed, **dict(args.option))
        colors = palette(seg.n_segments)[seg.labels]
        title = args.title or f"{os.path.basename(args.input)}: {seg.n_segments} segments ({seg.preset})"
    try:
        render_views(v, f, colors, args.output, title=title, vertical=args.up)
    except ImportError:
        raise ParameterError("render needs matplotlib: pip install 'meshlab-spectral[render]'") from None
    return EXIT_OK


def cmd_batch(args):
    from .runs.batch import run_batch
    from .presets import resolve_options

    params = {"n_segments": args.segments, "preset": args.preset,
              "curvature_method": args.curvature, "repair": args.repair, "seed": args.seed,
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
                            dask_client=client, retry_failed=args.retry_failed, progress=prog)
    finally:
        prog.close()
        if client is not None:
            client.close()
    print(f"batch: {summary.done} done, {summary.skipped} skipped, {summary.failed} failed, "
          f"{summary.total} total, {summary.seconds:.1f} s", file=sys.stderr)
    for f in summary.failures:
        print(f"FAILED {f['input']}: {(f['error'] or '').splitlines()[0]}", file=sys.stderr)
    return EXIT_OK if summary.ok else EXIT_FAILED


def cmd_benchmark(args):
    from .evaluation.benchmark import run_benchmark

    opts = {**dict(args.option), "curvature_method": args.curvature, "repair": args.repair}
    prog = Progress("benchmark", delay=0.0)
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
    print(f"results in {args.out}/results.md", file=sys.stderr)
    return EXIT_FAILED if failures else EXIT_OK


COMMANDS = {"segment": cmd_segment, "info": cmd_info, "run": cmd_run, "render": cmd_render,
            "batch": cmd_batch, "benchmark": cmd_benchmark}


def main(argv=None):
    parser, sub = _build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return COMMANDS[args.command](args)
    except FileExistsError as exc:
        print(f"meshlab-spectral: error: {exc}", file=sys.stderr)
        return EXIT_EXISTS
    except MeshError as exc:
        print(f"meshlab-spectral: bad input: {exc}", file=sys.stderr)
        return EXIT_MESH
    except ScriptError as exc:
        print(f"meshlab-spectral: invalid script: {exc}", file=sys.stderr)
        return EXIT_SCRIPT
    except (ParameterError, ValueError) as exc:
        print(f"meshlab-spectral: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("meshlab-spectral: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
