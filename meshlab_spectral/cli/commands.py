"""One function per command (``segment``, ``info``, ``run``, ``render``, ``view``, ``batch``, ``benchmark``): arguments in, exit code out."""

from __future__ import annotations

import json
import os
import shlex
import sys
import time

from ..errors import MeshError, ParameterError
from .arguments import EXIT_FAILED, EXIT_MESH, EXIT_OK, _resolve_levels, log
from .limits import _Watchdog
from .outputs import Progress, _check_parts_pattern, _quiet_fds, _save_options, check_labelled_output, check_outputs, one_part_hint, segmentation_summary


def _segment_kwargs(args):
    return dict(preset=args.preset, curvature_method=args.curvature, repair=not args.strict,
                seed=args.seed, threads=args.threads, **dict(args.option))


def cmd_segment(args):
    import numpy as np

    from ..core.presets import resolve_options
    from ..meshlab import fileio
    from ..meshlab.filter import apply
    from ..meshlab.io import load_mesh_file, save_meshset
    from ..meshlab.meshfile import up_axis_for
    from ..meshlab.mlx import fill_pattern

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
    kwargs = _segment_kwargs(args)
    if not args.levels and not json_path:
        # Only the chosen labels are written: levels past the automatic count would be
        # computed for nothing (an explicit -o explore is kept). The same files either way.
        kwargs.setdefault("explore", 1.0)
    with _quiet_fds(args.quiet):
        res = apply(lm.meshset, n_segments=args.segments, progress=prog,
                    face_groups=lm.face_of_triangle, name=args.input,
                    split_layers=bool(args.parts), **kwargs)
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
    from ..core.mesh_report import mesh_report
    from ..meshlab.io import load_mesh_file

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
    from ..meshlab.io import load_mesh_file, save_meshset
    from ..meshlab.meshfile import up_axis_for
    from ..meshlab.mlx import load_script, run_script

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
    from ..meshlab.filter import palette, segment_meshset
    from ..meshlab.io import load_mesh_file
    from ..views.figure import check_picture_path
    from ..views.render import render_views, up_axis_for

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
    from ..meshlab.filter import segment_meshset
    from ..meshlab.io import load_mesh_file
    from ..views.render import up_axis_for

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
            from ..views.polyscope_view import show

            level = show(m.vertex_matrix(), m.face_matrix(), seg,
                         save_path=args.save or f"{stem}.seg", input_labels=lm.input_labels)
            print(f"{args.input}: last level shown {level} parts", file=sys.stderr)
        else:
            from ..views.html import write_html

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
    from ..core.presets import resolve_options
    from ..runs.batch import run_batch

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
    from ..evaluation.benchmark import run_benchmark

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
