"""How far the heat step on cells is from the exact one, by the cells' size, on large meshes.

Above :data:`meshlab_spectral.core.heat.EXACT_MAX_VERTICES` vertices the fixed-scale
fields (the curvature, the bend, the thickness) solve their heat step on cells of
:data:`~meshlab_spectral.core.heat.CELL_FRACTION` of the averaging radius instead of the
mesh. No development model is that large, so the benchmark's numbers never see the
cells, and on a small mesh the cells are finer than its triangles (one vertex each).
Here development models are subdivided in place (pymeshlab's midpoint subdivision: the
same surface, 4x the faces per round) until they have at least ``--faces`` faces, and
each is segmented with the exact step (one sparse LU per field, a minute and several GB
at 2.4M faces) and with the cells forced on at each fraction (``EXACT_MAX_VERTICES = 0``
and ``CELL_FRACTION`` set in the worker for that call). Reported per model: 1-RI of each
fraction's labels against the exact ones, and the seconds of each run.

Usage::

    python benchmarks/cell_accuracy.py --psb PSB_DIR --ids 1,21,101,181,241,381 \\
        --faces 1000000 --out benchmarks/results/cell_accuracy [--fractions 0.25,0.5]

``PSB_DIR`` is the unpacked development half (``off/``, ``nseg_dev.tsv`` beside it or
``--tsv``); the target k of each model is the benchmark's.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from meshlab_spectral.evaluation.benchmark import read_table  # noqa: E402
from meshlab_spectral.evaluation.metrics import rand_index_error  # noqa: E402
from meshlab_spectral.isolation.pool import run_tasks  # noqa: E402


def subdivided(path, faces):
    """The mesh at ``path`` subdivided in place until it has at least ``faces`` faces."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    while ms.current_mesh().face_number() < faces:
        ms.meshing_surface_subdivision_midpoint(iterations=1,
                                                threshold=pymeshlab.PercentageValue(0))
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)


def segment_model(path, faces, k, preset, fraction):
    """Labels of one subdivided model, exact (``fraction`` None) or on cells (worker)."""
    from meshlab_spectral.core import heat
    from meshlab_spectral.core.segmentation import segment

    v, f = subdivided(path, faces)
    saved = heat.EXACT_MAX_VERTICES, heat.CELL_FRACTION
    # For this call only (workers are reused): exact at any size, or cells at any size.
    heat.EXACT_MAX_VERTICES = np.iinfo(np.int64).max if fraction is None else 0
    if fraction is not None:
        heat.CELL_FRACTION = float(fraction)
    try:
        t = time.perf_counter()
        zeros = np.zeros(len(v))  # the fixed-scale presets measure curvature themselves
        seg = segment(v, f, zeros, zeros, k, preset)
        seconds = time.perf_counter() - t
    finally:
        heat.EXACT_MAX_VERTICES, heat.CELL_FRACTION = saved
    return {"labels": np.asarray(seg.labels, np.int32).tolist(), "n_faces": int(len(f)),
            "seconds": seconds}


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--psb", required=True, help="unpacked development half (off/)")
    ap.add_argument("--tsv", help="segment counts (default: PSB/nseg_dev.tsv, else "
                    "../shared/psb/nseg_dev.tsv)")
    ap.add_argument("--ids", required=True, help="comma-separated model ids")
    ap.add_argument("--faces", type=int, default=1_000_000,
                    help="subdivide each model until it has at least this many faces")
    ap.add_argument("--fractions", default="0.25,0.5",
                    help="cell sides as fractions of the averaging radius")
    ap.add_argument("--preset", default="surface")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    psb, out = os.path.abspath(a.psb), os.path.abspath(a.out)
    tsv = a.tsv or next((p for p in (os.path.join(psb, "nseg_dev.tsv"),
                                     os.path.join(ROOT, "..", "shared", "psb", "nseg_dev.tsv"))
                         if os.path.exists(p)), None)
    if tsv is None or not os.path.exists(tsv):
        raise SystemExit("no segment-count table: pass --tsv")
    k_of = {mid: int(k) for mid, _, k in read_table(os.path.abspath(tsv))}
    ids = [x for x in a.ids.split(",") if x]
    for mid in ids:
        if mid not in k_of or not os.path.exists(os.path.join(psb, "off", f"{mid}.off")):
            raise SystemExit(f"model {mid}: not in {tsv} or no {psb}/off/{mid}.off")
    fractions = [float(x) for x in a.fractions.split(",") if x]
    tasks = [((mid, fr), (os.path.join(psb, "off", f"{mid}.off"), a.faces, k_of[mid], a.preset,
                          fr), {}) for mid in ids for fr in [None] + fractions]
    t0 = time.perf_counter()
    res = {}
    for r in run_tasks(segment_model, tasks, a.jobs):
        if r.ok:
            res[r.key] = r.value
        else:
            print(f"{r.key}: {r.error}", file=sys.stderr)
    wall = time.perf_counter() - t0
    models = {}
    for mid in ids:
        if (mid, None) not in res:
            continue
        exact = np.asarray(res[mid, None]["labels"])
        entry = {"n_faces": res[mid, None]["n_faces"], "k": k_of[mid],
                 "exact_seconds": res[mid, None]["seconds"]}
        for fr in fractions:
            if (mid, fr) in res:
                entry[str(fr)] = {
                    "vs_exact": float(rand_index_error(np.asarray(res[mid, fr]["labels"]), exact)),
                    "seconds": res[mid, fr]["seconds"]}
        models[mid] = entry
    command = "python benchmarks/cell_accuracy.py " + " ".join(sys.argv[1:])
    lines = [f"Command: `{command}` ({wall / 60:.0f} min on this machine; preset {a.preset}, "
             "target k)", "",
             "| model | faces | k | exact s | " + " | ".join(
                 f"cells {fr:g}: 1-RI vs exact | s" for fr in fractions) + " |",
             "|---|---|---|---|" + "---|---|" * len(fractions)]
    for mid, e in models.items():
        cells = " | ".join(f"{e[str(fr)]['vs_exact']:.3f} | {e[str(fr)]['seconds']:.1f}"
                           if str(fr) in e else " | " for fr in fractions)
        lines.append(f"| {mid} | {e['n_faces']} | {e['k']} | {e['exact_seconds']:.1f} | {cells} |")
    summary = []
    for fr in fractions:
        d = [e[str(fr)]["vs_exact"] for e in models.values() if str(fr) in e]
        summary.append(f"{np.mean(d):.3f} (max {np.max(d):.3f}; {sum(x == 0 for x in d)} of "
                       f"{len(d)} identical) | " if d else " | ")
    lines.append("| mean | | | | " + " | ".join(summary) + " |")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "cell_accuracy.json"), "w") as fh:
        json.dump({"command": command, "wall_seconds": wall, "models": models}, fh)
    with open(os.path.join(out, "cell_accuracy.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
