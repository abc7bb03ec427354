"""Classic test models as users find them: segment each automatically and at 8
parts, draw it, and list what the package found and did.

Usage::

    python benchmarks/wild.py --data ../shared/wild/wild-dev.tar.xz --out benchmarks/results/wild
    python benchmarks/wild.py --data ../shared/wild/wild-dev.tar.xz --preset surface \
        --out benchmarks/results/wild_surface

``--data`` is a folder of meshes or a tar(.xz) of one (unpacked into
``OUT/.data``). There is no ground truth: the table gives counts, times and
the defects handled; the pictures are for judging by eye. The fandisk (a CAD
part) and the cow (a coarse organic mesh) are also run with ``--preset cad``; with
``--preset P`` every mesh is run with P only. The meshes are not committed.
"""

import argparse
import glob
import json
import os
import sys
import tarfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshlab_spectral.cli import _option_arg  # noqa: E402
from meshlab_spectral.meshlab.filter import apply, palette  # noqa: E402
from meshlab_spectral.meshlab.io import load_mesh_file  # noqa: E402
from meshlab_spectral.views.render import render_views, up_axis_for  # noqa: E402

MESH_EXT = (".obj", ".ply", ".off", ".stl")


def mesh_files(data, cache):
    """Absolute paths of the meshes in a folder or an archive (unpacked once)."""
    data = os.path.abspath(data)
    if os.path.isfile(data):
        target = os.path.join(cache, os.path.basename(data).split(".tar")[0])
        if not os.path.isdir(target):
            os.makedirs(target + ".part", exist_ok=True)
            with tarfile.open(data) as tf:
                tf.extractall(target + ".part", filter="data")
            os.replace(target + ".part", target)
        data = target
    return sorted(p for p in glob.glob(os.path.join(data, "**", "*"), recursive=True)
                  if p.lower().endswith(MESH_EXT))


def runs_for(stem, preset=None):
    if preset is not None:
        return [("auto", preset, None), ("k8", preset, 8)]
    out = [("auto", "default", None), ("k8", "default", 8)]
    # The cad preset where it helps (a CAD part) and where it hurts (a coarse organic mesh).
    if stem in ("fandisk", "cow"):
        out += [("auto_cad", "cad", None), ("k8_cad", "cad", 8)]
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="folder of meshes or a tar(.xz) of one")
    p.add_argument("--out", required=True)
    p.add_argument("--preset", help="run every mesh with this preset only (default: the "
                   "default preset, and cad on the fandisk and the cow)")
    p.add_argument("-o", "--option", action="append", type=_option_arg, default=[],
                   help="NAME=VALUE, an option of every run (e.g. -o thickness=6)")
    a = p.parse_args()
    options = dict(a.option)
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    rows = []
    for path in mesh_files(a.data, os.path.join(out, ".data")):
        stem = os.path.splitext(os.path.basename(path))[0]
        for tag, preset, k in runs_for(stem, a.preset):
            lm = load_mesh_file(path)
            t0 = time.perf_counter()
            res = apply(lm.meshset, n_segments=k, preset=preset, name=os.path.basename(path),
                        face_groups=lm.face_of_triangle, **options)
            seconds = time.perf_counter() - t0
            seg = res.segmentation
            m = lm.meshset.current_mesh()
            picture = f"{stem}_{tag}.png"
            title = (f"{stem}: {seg.n_segments} parts ({preset}"
                     + "".join(f", {n}={v}" for n, v in options.items()) + ", "
                     f"{'automatic' if k is None else f'k={k}'})")
            render_views(m.vertex_matrix(), m.face_matrix(), palette(seg.n_segments)[seg.labels],
                         os.path.join(out, picture), size=3.0, title=title,
                         vertical=up_axis_for(path))
            sizes = sorted((int(c) for c in np.bincount(seg.labels)), reverse=True)
            rows.append({"mesh": os.path.basename(path), "faces": lm.n_input_faces, "triangles": int(seg.labels.size),
                         "preset": preset, "k": k, "parts": seg.n_segments,
                         "largest_parts": sizes[:5], "seconds": round(seconds, 2),
                         "notes": lm.notes + seg.notes, "picture": picture})
            print(json.dumps(rows[-1]), flush=True)
    cmd = "python benchmarks/wild.py " + " ".join(sys.argv[1:])
    with open(os.path.join(out, "wild.json"), "w") as fh:
        json.dump({"command": cmd, "rows": rows}, fh, indent=1)
    lines = [f"Command: `{cmd}` (segmentation time in process, without loading and drawing)", "",
             "| mesh | faces | preset | k | parts | largest parts (faces) | s | defects handled |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        notes = "; ".join(r["notes"]) or "none"
        lines.append(f"| {r['mesh']} | {r['faces']} | {r['preset']} | {r['k'] or 'auto'} | "
                     f"{r['parts']} | {', '.join(map(str, r['largest_parts']))} | {r['seconds']} | "
                     f"{notes} |")
    lines += [""] + [f"![{r['picture']}]({r['picture']})" for r in rows]
    with open(os.path.join(out, "wild.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
