"""What a command writes and says: output paths checked before any work, the progress line, the summary of a segmentation."""

from __future__ import annotations

import os
import sys
import time

from ..errors import ParameterError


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
    from ..meshlab.mlx import pattern_could_write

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
    exponents, threshold = seg.params.get("significance"), "max_score"
    if exponents is not None and root is not None and kind in ("cut", "forced"):
        from ..core.recursive import significance_of

        threshold = "max_significance"
        share = min(root.areas) / seg.hierarchy.nodes[0].area
        value = significance_of(root.score, root.crease, share, exponents)
        why = (f"the best cut of the whole mesh has significance {value:.3g} (score "
               f"{score:.3g}, crease {root.crease:.2g}, smaller side {100 * share:.2g} % of the "
               f"area), above max_significance={seg.params['max_significance']:g}")
    elif kind == "cut":
        why = (f"the best cut of the whole mesh scored {score:.3g}, above "
               f"max_score={seg.params['max_score']:g}")
    elif kind == "small side":
        why = "every cut of the whole mesh leaves a side below min_fraction"
    else:
        why = "the mesh has no cut to make"
    return ("1 part: " + why + ". For a CAD model (flat faces between sharp creases) try "
            f"--preset cad; to get parts anyway, ask for a count (-k 8) or raise -o {threshold}")
